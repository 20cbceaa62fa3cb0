"""Which code a run was made with: ``run_info.json`` in the run directory.

Every start of a run (the first one and every ``resume=true``) appends one record
``{"started", "start_episode", "commit", "dirty", "versions", "settings", "command"}``: the git
commit of the source tree the package was imported from (``None`` when it is not a git checkout),
whether tracked files had uncommitted changes, the versions of the packages that decide the
numbers, the run's settings (the config groups that decide what is trained) and, in a Hydra job,
its command-line overrides. A run whose records name different commits was resumed with other
code; :func:`first_difference` compares two runs' settings.

Only starts the training loop accepted are recorded. Hydra writes the job's ``.hydra/`` files
before the loop can refuse a start (a directory another process holds, a resume with other
settings), so after a refused start they hold the refused settings: :func:`run_config` and
:func:`run_command` read a run's settings and command from its records.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import fcntl
import json
import os
import socket
import subprocess
from importlib import metadata
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from nullspace_rl.training.files import replace_text

INFO_FILE = "run_info.json"
RUN_SETTINGS = ("seed", "env", "safety", "algo", "train", "episode")  # what decides the numbers a run makes
#: Settings ``conf/`` gained after runs were recorded without them, at the value such runs had:
#: ``(group, algo.name or None for every algorithm, key) -> value``.
ADDED_SETTINGS = {
    ("train", None, "parallel_episodes"): 1,
    ("episode", None, "hold_reward"): "last",
    ("safety", None, "qp"): {"equality_band": 1e-5, "inequality_band": 1e-6, "eps_abs": 1e-11, "eps_rel": 1e-11,
                             "max_iter": 100},
    ("algo", "naf", "store_violating"): True,  # runs before it stored every transition
    ("algo", "ddpg", "store_violating"): True,
    ("algo", "naf", "num_hidden_layers"): 2,
    ("algo", "naf", "output_init_scale"): 0.1,
    ("algo", "naf", "diag_offset"): 1e-3,
    ("algo", "ddpg", "output_init_scale"): 0.1,
    ("algo", "reinforce", "min_variance"): 0.0,
}
_PACKAGES = ("nullspace_rl", "torch", "torchrl", "tensordict", "mujoco", "dm_control", "piqp", "daqp", "pytorch_kinematics")
_SOURCE = Path(__file__).resolve().parent


def _git(source: Path, *args: str) -> str | None:
    try:
        proc = subprocess.run(["git", *args], cwd=source, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def code_info(source: Path = _SOURCE) -> dict:
    """``{"commit", "dirty", "versions"}`` of the code running now, the commit and dirty flag those of
    the git checkout holding ``source`` (default: this package's source; both None outside git)."""
    commit = _git(source, "rev-parse", "HEAD")
    status = _git(source, "status", "--porcelain", "--untracked-files=no") if commit else None
    return {
        "commit": commit,
        "dirty": None if status is None else bool(status),
        "versions": {name: _version(name) for name in _PACKAGES},
    }


def override_keys(overrides) -> list[str]:
    """The keys of Hydra command-line overrides (``"+algo.lr=1e-3"`` → ``"algo.lr"``)."""
    return [o.split("=", 1)[0].lstrip("+~") for o in overrides]


LOCK_FILE = ".lock"


class RunDirectoryInUse(RuntimeError):
    """Another process trains in the run directory (it holds its lock file)."""


@contextlib.contextmanager
def run_lock(run_dir: Path):
    """Hold an exclusive lock on ``run_dir/.lock`` (``fcntl.flock``) for the block; the file names
    the holder (host and process). :class:`RunDirectoryInUse` names the holder when another process
    holds it. The operating system releases the lock when its process ends, however it ends (a
    killed job, a node that went down: on a network filesystem, once its server sees the client
    gone), so nothing left behind blocks a later start; the file itself stays, emptied on release.
    ``OSError`` naming the file on a filesystem that cannot lock."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_FILE
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            host, _, pid = path.read_text().strip().partition(" ")
            raise RunDirectoryInUse(
                f"{run_dir} is in use by process {pid or '?'} on {host or '?'} (another run in the same directory, "
                f"e.g. a sweep whose run directories omit a swept setting)") from None
        except OSError as exc:
            raise OSError(exc.errno, f"{path}: the run directory's filesystem cannot lock files ({exc.strerror})") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{socket.gethostname()} {os.getpid()}".encode())
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # releases the lock


def hydra_command() -> dict | None:
    """``{"mode", "task", "hydra"}`` of the Hydra job running now: ``RUN`` or ``MULTIRUN``, the task's
    command-line overrides and Hydra's own; ``None`` outside a Hydra job."""
    if not HydraConfig.initialized():
        return None
    hydra_cfg = HydraConfig.get()
    return {"mode": str(hydra_cfg.mode.name), "task": list(hydra_cfg.overrides.task),
            "hydra": list(hydra_cfg.overrides.hydra)}


def record_start(run_dir: Path, start_episode: int, settings: dict | None = None) -> list[dict]:
    """Append this start's record to ``run_dir/run_info.json`` (written atomically), with the Hydra
    job's command when there is one; returns all records."""
    path = Path(run_dir) / INFO_FILE
    records = read_run_info(run_dir)
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    records.append({"started": started, "start_episode": int(start_episode), **code_info(), "settings": settings,
                    "command": hydra_command()})
    replace_text(path, json.dumps(records, indent=1) + "\n")
    return records


def read_run_info(run_dir: Path) -> list[dict]:
    """The start records of a run, oldest first (empty for a run made before they were written)."""
    path = Path(run_dir) / INFO_FILE
    if not path.is_file():
        return []
    try:
        records = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a run_info file ({exc}); move it aside to go on") from None
    if not isinstance(records, list):
        raise ValueError(f"{path}: expected a list of start records, got {type(records).__name__}")
    for i, record in enumerate(records):
        if not isinstance(record, dict):
            raise ValueError(f"{path}: start record {i} is a {type(record).__name__}, not an object; "
                             "move it aside to go on")
        settings = record.get("settings")
        groups = settings if isinstance(settings, dict) else {}
        if settings is not None and (not isinstance(settings, dict)
                                     or any(not isinstance(v, dict) for k, v in groups.items() if k != "seed")):
            raise ValueError(f"{path}: start record {i}'s settings are not an object of the run's settings groups "
                             f"({', '.join(RUN_SETTINGS)}), got {json.dumps(settings)[:200]}; move it aside to go on")
    return records


def recorded_settings(records: list[dict]) -> dict | None:
    """The settings of the latest start that recorded them (a start that failed before its first
    checkpoint and was started afresh left a record of its own settings before it); ``None`` for
    runs made before starts recorded them."""
    return next((r["settings"] for r in reversed(records) if r.get("settings")), None)


def with_added_settings(settings: dict) -> dict:
    """``settings`` (a run's :data:`RUN_SETTINGS` as plain values) with the ones it lacks of
    :data:`ADDED_SETTINGS` at the values runs had before they were added; a new dict."""
    settings = {k: dict(v) if isinstance(v, dict) else v for k, v in settings.items()}
    for (group, algo, key), value in ADDED_SETTINGS.items():
        values = settings.get(group)
        if isinstance(values, dict) and (algo is None or settings.get("algo", {}).get("name") == algo):
            values.setdefault(key, copy.deepcopy(value))
    return settings


def run_config(run_dir: Path) -> DictConfig:
    """The configuration of the run in ``run_dir``: Hydra's ``.hydra/config.yaml`` with the settings
    that decide what the run trains (:data:`RUN_SETTINGS`) as its latest start recorded them (see
    the module docstring); Hydra's file alone for runs made before starts recorded them. Settings
    added since the run was made have their earlier values (:func:`with_added_settings`).
    ``FileNotFoundError`` when the directory holds no Hydra config."""
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: not a training run directory (no .hydra/config.yaml)")
    cfg = OmegaConf.load(path)
    for key, value in (recorded_settings(read_run_info(run_dir)) or {}).items():
        cfg[key] = value  # the whole group, not merged into the one Hydra wrote
    run = OmegaConf.to_container(cfg, resolve=False)
    for key, value in with_added_settings({k: run[k] for k in RUN_SETTINGS if k in run}).items():
        cfg[key] = value
    return cfg


def run_setup(run_dir: Path, overrides, owned) -> tuple[DictConfig, Path]:
    """The configuration of the finished run in ``run_dir`` (:func:`run_config`) and its
    ``policy.pt``, for a script that evaluates or renders it on the run's own settings: ``ValueError``
    naming the command-line ``overrides`` of the settings ``owned`` (top-level keys such as ``env``,
    ``safety``) that the run decides; ``FileNotFoundError`` for a run without a policy or a config,
    or one that has not finished (no ``summary.json``)."""
    run_dir = Path(run_dir)
    given = [o for o, key in zip(overrides, override_keys(overrides)) if key.split(".")[0] in owned]
    if given:
        raise ValueError(f"run={run_dir}: its {', '.join(owned)} settings are the run's own; drop {given}")
    policy = run_dir / "policy.pt"
    if not policy.is_file():
        raise FileNotFoundError(f"run={run_dir}: no policy.pt (a run writes it when it finishes)")
    if not (run_dir / "summary.json").is_file():  # a resume removes it until the run finishes again
        raise FileNotFoundError(f"run={run_dir}: not finished (no summary.json: stopped, or resumed and not yet done); "
                                "its policy.pt is of an earlier finish and its settings of the latest start; "
                                "finish it with resume=true")
    return run_config(run_dir), policy


def run_path(run) -> Path:
    """The run directory a script was given as ``run=``, as a path: Hydra hands ``run=7`` over as an int."""
    return Path(str(run))


def output_subdir(run: str | None, env: str, safety: str | None = None) -> str:
    """``<env>/<safety>`` (``<env>`` when ``safety`` is None) naming a script's output directory: the
    env and safety mode of the run in ``run`` (:func:`run_config`) when it is given, else ``env`` and
    ``safety``; ``"run"`` when ``run`` has no readable configuration (the script then says why)."""
    if run is not None:
        try:
            cfg = run_config(run_path(run))
            env, safety = cfg.env.name, None if safety is None else cfg.safety.mode
        except (OSError, AttributeError, ValueError):  # ValueError: a damaged run_info.json
            return "run"
    return env if safety is None else f"{env}/{safety}"


def save_hydra_record(directory: Path, cfg: DictConfig) -> None:
    """Hydra's record of the running job, ``directory/.hydra/{config,hydra,overrides}.yaml``, as Hydra
    writes it itself when ``hydra.output_subdir`` is set: for a script that turns that off so as to
    write the record only once it knows the directory is its own."""
    hydra_cfg = HydraConfig.get()
    target = Path(directory) / ".hydra"
    target.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, target / "config.yaml")
    OmegaConf.save(OmegaConf.create({"hydra": hydra_cfg}), target / "hydra.yaml")
    OmegaConf.save(hydra_cfg.overrides.task, target / "overrides.yaml")


def run_command(run_dir: Path) -> dict | None:
    """The command (:func:`hydra_command`) of the run's latest start from its first episode: the one
    that made it (a resume repeats it with ``resume=true``; an earlier start from the first episode
    failed before its first checkpoint, and the run was started afresh); ``None`` when no such start
    recorded one."""
    records = read_run_info(run_dir)
    made = _making_start(records)
    return None if made is None else records[made]["command"]


def _making_start(records: list[dict]) -> int | None:
    """The index of :func:`run_command`'s start among the run's start ``records``, or None."""
    return next((i for i in reversed(range(len(records)))
                 if records[i].get("command") and records[i].get("start_episode") == 0), None)


def training_commands(run_dir: Path) -> list[dict]:
    """The commands of the starts that trained the run: :func:`run_command`'s, then that of each
    later start from a later episode that had episodes left to train (a resume after an interruption,
    or one that raised ``train.episodes``; a resume that found the run finished trained nothing and is
    left out); ``[]`` when no start from the first episode recorded its command."""
    records = read_run_info(run_dir)
    made = _making_start(records)
    if made is None:
        return []
    later = [r for r in records[made + 1:] if r.get("command") and r.get("start_episode", 0) > 0
             and ((r.get("settings") or {}).get("train") or {}).get("episodes", 0) > r["start_episode"]]
    return [records[made]["command"], *(r["command"] for r in later)]


def run_settings(cfg, keys=RUN_SETTINGS) -> dict:
    """``keys`` of the run's composed config as plain values (default: every part that decides what
    the run trains, not ``resume``, logging or threads)."""
    return {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
            for k in keys}


def first_difference(a, b, path: str = "") -> str | None:
    """The dotted key of the first value that differs between two nested dicts, with both values
    (``a``'s first), else ``None``; a ``name`` entry is compared first (another algorithm or env
    is the difference to report, not the settings only one of them has)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=lambda k: (k != "name", str(k))):
            sub = f"{path}.{key}" if path else str(key)
            if key not in a or key not in b:
                return f"{sub} (set in one run only)"
            diff = first_difference(a[key], b[key], sub)
            if diff is not None:
                return diff
        return None
    return None if a == b else f"{path} ({a!r} vs {b!r})"
