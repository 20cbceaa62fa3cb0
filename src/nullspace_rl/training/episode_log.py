"""Per-episode metrics: ``episodes.jsonl`` in the run directory and a TorchRL logger (CSV or TensorBoard).

Each line of ``episodes.jsonl`` is one episode: return, success, violated, largest error per
constraint, phase switches, steps, wall time and the update's losses. Each line is on disk
(``fsync``) before the checkpoint that covers its episode is written. Resuming after ``k`` episodes
first drops anything logged for episodes ``≥ k`` (from the JSONL file and the CSV scalars, each
rewritten atomically), and a last JSONL line cut short by a stopped process, so an interrupted run
never logs an episode twice there; a log that does not then hold exactly episodes ``0 … k − 1``
(lost or damaged after the checkpoint) is refused, as the run's summary would miscount it.
TensorBoard event files are append-only and are not truncated: with ``logger=tensorboard`` a
resumed run's events may repeat the episodes after its last checkpoint (``episodes.jsonl`` stays
exact).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from torchrl.record.loggers import CSVLogger

from nullspace_rl.training.files import append_line, replace_text

LOGGERS = ("csv", "tensorboard")


def _lines(path: Path, cut_short_ok: bool = True) -> list[tuple[str, dict]]:
    """Each line of ``path`` with its record; a last line cut short (the process stopped while writing
    it, before that episode's checkpoint) is left out if ``cut_short_ok``, any other line that does not
    parse is refused (``ValueError`` naming the file and line)."""
    lines = [ln for ln in Path(path).read_text(errors="replace").splitlines() if ln.strip()]
    parsed = []
    for i, line in enumerate(lines):
        try:
            parsed.append((line, json.loads(line)))
        except json.JSONDecodeError as exc:
            if cut_short_ok and i == len(lines) - 1:
                break
            raise ValueError(f"{path}, line {i + 1}: not a JSON record ({exc}); the log is damaged") from None
    return parsed


def _truncate_jsonl(path: Path, keep: int) -> list[dict]:
    """Keeps the records of episodes ``0 … keep − 1`` and returns them; ``ValueError`` naming the file
    unless it holds exactly those, in order."""
    later = lambda record: isinstance(record.get("episode"), int) and record["episode"] >= keep  # noqa: E731
    kept = [(line, record) for line, record in _lines(path) if not later(record)] if path.is_file() else []
    numbers = [record.get("episode") for _, record in kept]
    if numbers != list(range(keep)):
        missing = sorted(set(range(keep)) - set(numbers))
        twice = sorted({n for n in numbers if numbers.count(n) > 1}, key=str)
        what = (f"{len(missing)} missing, the first {missing[0]}" if missing
                else f"logged twice: {twice}" if twice else "not in order")
        raise ValueError(f"{path}: the checkpoint is after {keep} episodes, but the log's records of them are "
                         f"not episodes 0-{keep - 1} ({what}); resumed, the run's summary would miscount them: "
                         "start the run afresh in another directory")
    if path.is_file():
        replace_text(path, "".join(line + "\n" for line, _ in kept))
    return [record for _, record in kept]


def _scalars(record: Mapping) -> list[tuple[str, float]]:
    """The ``(name, value)`` scalars logged for an episode's ``record``: every number of it
    (``max_error`` is None when no constraint was active), each constraint's largest error as
    ``max_error/<name>``, then the losses."""
    stats = {k: v for k, v in record.items() if k not in ("episode", "losses")}
    out = [(k, float(v)) for k, v in stats.items() if isinstance(v, (bool, int, float))]
    out += [(f"max_error/{name}", float(v)) for name, v in stats.get("constraint_max_error", {}).items()]
    return out + [(name, float(v)) for name, v in record.get("losses", {}).items()]


def _rewrite_csv_scalars(folder: Path, records: list[dict]) -> None:
    """The CSV scalars of ``records`` (the episodes a checkpoint covers, from ``episodes.jsonl``) as
    the CSV logger writes them (``<step>,<value>``); any other CSV of the run is emptied. Rebuilt from
    the checked log, so a row cut short, lost or garbled in a CSV does not outlive a resume."""
    lines: dict[Path, list[str]] = {}
    for record in records:
        for name, value in _scalars(record):
            lines.setdefault(folder / "scalars" / f"{name}.csv", []).append(f"{record['episode']},{value}\n")
    for csv in dict.fromkeys([*folder.glob("**/scalars/**/*.csv"), *lines]):  # with the nested max_error/<name>.csv
        csv.parent.mkdir(parents=True, exist_ok=True)
        replace_text(csv, "".join(lines.get(csv, [])))


def check_logger(logger: str) -> None:
    """``ValueError`` unless ``logger`` is one of :data:`LOGGERS` and can be imported
    (``tensorboard`` needs the package's ``tensorboard`` extra)."""
    if logger not in LOGGERS:
        raise ValueError(f"logger: unknown logger {logger!r}; known: {list(LOGGERS)}")
    if logger == "tensorboard":
        try:
            import torch.utils.tensorboard  # noqa: F401
        except ImportError as exc:
            raise ValueError(f"logger=tensorboard needs the tensorboard package (pip install "
                             f"'nullspace_rl[tensorboard]'): {exc}") from None


class EpisodeLog:
    """Writes one record per episode; ``resume_from`` episodes are already logged and kept."""

    def __init__(self, run_dir: Path, logger: str, *, exp_name: str = "train", resume_from: int = 0):
        check_logger(logger)
        self.path = run_dir / "episodes.jsonl"
        log_dir = run_dir / "logs"
        if resume_from == 0:  # a start afresh: nothing logged before is covered by a checkpoint
            self.path.unlink(missing_ok=True)
            records = []
        else:
            records = _truncate_jsonl(self.path, resume_from)
        if logger == "csv":
            _rewrite_csv_scalars(log_dir / exp_name, records)
            self.logger = CSVLogger(exp_name=exp_name, log_dir=str(log_dir))
        else:
            from torchrl.record.loggers import TensorboardLogger

            self.logger = TensorboardLogger(exp_name=exp_name, log_dir=str(log_dir))

    def write(self, episode: int, stats: Mapping, losses: Mapping[str, float]) -> None:
        record = {"episode": int(episode), **stats, "losses": dict(losses)}
        append_line(self.path, json.dumps(record, allow_nan=False))  # on disk before the checkpoint that covers it
        for name, value in _scalars(record):  # a resume rewrites the CSVs from the records with the same function
            self.logger.log_scalar(name, value, step=episode)


def read_episodes(path: Path) -> list[dict]:
    """The records of an ``episodes.jsonl`` file, in episode order; a line that does not parse is
    refused, naming the file and the line."""
    return [record for _, record in _lines(path, cut_short_ok=False)]
