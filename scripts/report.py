"""Aggregate training multiruns into docs/results.md: Table II, Table III, Fig. 2, pictures, wall times.

    python scripts/report.py multirun/table2 multirun/table3
    python scripts/report.py multirun/quick --out /tmp/results.md --figures /tmp/figures --no-render

The reading of the numbers (where they differ from the paper's and why) is hand-written in
``docs/results_notes.md`` and put on the page as it is when the page is ``docs/results.md`` (it
reads the runs of that page; ``--notes`` puts another file on any page); every number in the
page's tables comes from the runs read or, for the paper's columns, from ``conf/report.yaml``.

Reads every run under the given directories (``summary.json``, ``episodes.jsonl``, the run's
settings and command as its ``run_info.json`` recorded them, else its ``.hydra/`` files, and the
commit each run was made with); writes the page,
its figures, and ``results.json`` beside the page with every number the page shows. The paper's
numbers come from ``conf/report.yaml``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import matplotlib
import numpy as np
import yaml
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import OmegaConf

from nullspace_rl.training.agents import IGNORED_SCHEDULE
from nullspace_rl.training.episode_log import read_episodes
from nullspace_rl.training.provenance import (code_info, first_difference, read_run_info, run_config,
                                              run_settings, training_commands)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("ddpg", "naf", "reinforce")
SETTINGS = ("env", "safety", "algo", "train", "episode")  # what the seeds of one table cell must share
GROUPED_BY = {"safety": ("mode", "threshold")}  # ... but for what the tables group runs by
PANELS = {  # Fig. 2 of the paper
    "a": ("planar_reach", "nullspace", ALGOS, "3-DOF reaching, null space"),
    "b": ("planar_reach", "baseline", ALGOS, "3-DOF reaching, baseline"),
    "c": ("panda_reach", "nullspace", ALGOS, "Panda reaching, null space"),
    "d": ("panda_book", None, ("naf",), "Panda book, NAF null space vs baseline"),
}


REACH_ENVS = ("planar_reach", "panda_reach")  # Table II's


def in_table2(run: dict, threshold: float) -> bool:
    """Whether Table II counts ``run``: a reaching run at Table II's threshold."""
    return run["env"] in REACH_ENVS and run["algo"] in ALGOS and math.isclose(run["threshold"], threshold)


def in_table3(run: dict, thresholds) -> bool:
    """Whether Table III counts ``run``: a NAF book run at one of its thresholds."""
    return run["env"] == "panda_book" and run["algo"] == "naf" and any(math.isclose(run["threshold"], t) for t in thresholds)


def read_json(path: Path):
    """The JSON value in ``path``; a file cut short or overwritten is refused naming it."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SystemExit(f"report: {path}: unreadable ({type(exc).__name__}: {exc}); rerun its run or leave it out") from None


#: The numbers of a run's ``summary.json`` that the report reads.
SUMMARY_NUMBERS = ("episodes", "success_rate_last20", "wall_s")


def read_summary(path: Path) -> dict:
    """A run's ``summary.json``; one that is not an object holding :data:`SUMMARY_NUMBERS` as numbers is
    refused naming the file and the entry."""
    summary = read_json(path)
    if not isinstance(summary, dict):
        raise SystemExit(f"report: {path}: expected a JSON object, got {type(summary).__name__}; "
                         "rerun its run or leave it out")
    for key in SUMMARY_NUMBERS:
        value = summary.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SystemExit(f"report: {path}: {key!r} must be a number, got {value!r}; rerun its run or leave it out")
    return summary


def read_records(path: Path) -> list[dict]:
    """A run's episode records (:func:`~nullspace_rl.training.episode_log.read_episodes`); a missing
    or damaged log is refused naming the file (and line)."""
    try:
        return read_episodes(path)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"report: {exc}; rerun its run or leave it out") from None


def unfinished_runs(dirs: list[Path]) -> list[Path]:
    """The training runs under ``dirs`` that started (``run_info.json`` or ``episodes.jsonl``) and have
    no ``summary.json``: running, stopped or failed; the report leaves them out and says so."""
    started = {p.parent.resolve() for d in dirs for name in ("run_info.json", "episodes.jsonl")
               for p in Path(d).glob(f"**/{name}")}
    return sorted(r for r in started if not (r / "summary.json").is_file())


def single_threshold(run_dir: Path, cfg) -> float:
    """The run's ``safety.threshold``, refused unless one number: the tables count an episode's
    violations at one threshold for every constraint (a run may give one per constraint)."""
    threshold = cfg.safety.threshold
    if OmegaConf.is_config(threshold) or isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
        given = OmegaConf.to_container(threshold) if OmegaConf.is_config(threshold) else threshold
        raise SystemExit(f"report: {run_dir}: safety.threshold is {given!r}, not one number; the tables count "
                         "violations at one threshold for every constraint; leave the run out")
    return float(threshold)


def load_runs(dirs: list[Path]) -> list[dict]:
    """Every finished run under ``dirs`` (a directory with ``summary.json``), each once however
    many of ``dirs`` hold it; a summary that does not count the run's logged episodes is refused."""
    runs, seen = [], set()
    for d in dirs:
        summaries = sorted(Path(d).glob("**/summary.json"))
        if not summaries:  # a mistyped directory would otherwise only leave its table cells empty
            raise SystemExit(f"report: {d}: {'no finished runs (summary.json) in it' if Path(d).is_dir() else 'no such directory'}")
        for summary in summaries:
            run_dir = summary.parent
            if run_dir.resolve() in seen:
                continue
            seen.add(run_dir.resolve())
            try:
                cfg = run_config(run_dir)
                code = code_label(read_run_info(run_dir))
            except (OSError, ValueError) as exc:  # a damaged run_info.json, a missing .hydra/config.yaml
                raise SystemExit(f"report: {exc}") from None
            episodes = read_records(run_dir / "episodes.jsonl")
            finished = read_summary(summary)
            numbers, planned = [e.get("episode") for e in episodes], int(cfg.train.episodes)
            if finished.get("episodes") != len(episodes) or numbers != list(range(planned)):
                raise SystemExit(f"report: {run_dir}: summary.json counts {finished.get('episodes')} episodes, "
                                 f"episodes.jsonl holds {len(episodes)} (numbered {_ranges(numbers)}), the run's "
                                 f"train.episodes is {planned}: a run resumed and not finished, or a log that lost "
                                 "episodes; finish it or leave it out")
            settings = run_settings(cfg, SETTINGS)
            for name, keys in GROUPED_BY.items():
                settings[name] = {k: v for k, v in settings[name].items() if k not in keys}
            ignored = IGNORED_SCHEDULE.get(cfg.algo.name, ())  # e.g. REINFORCE's runs made before a schedule change
            settings["train"] = {k: v for k, v in settings["train"].items() if k not in ignored}
            runs.append({"dir": run_dir, "summary": finished, "episodes": episodes,
                         "env": cfg.env.name, "algo": cfg.algo.name, "safety": cfg.safety.mode, "seed": int(cfg.seed),
                         "threshold": single_threshold(run_dir, cfg), "code": code,
                         "settings": settings})
    return runs


def _is_integer(n) -> bool:
    return isinstance(n, int) and not isinstance(n, bool)


def _ranges(numbers: list) -> str:
    """``[0, 1, 2, 5, 6]`` as ``"0-2, 5-6"``; anything but an integer (a missing number) is a span of its own."""
    spans: list[list] = []
    for n in numbers:
        if spans and _is_integer(n) and _is_integer(spans[-1][1]) and n == spans[-1][1] + 1:
            spans[-1][1] = n
        else:
            spans.append([n, n])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in spans) or "none"


def train_command(mode, task, hydra) -> str:
    """The ``scripts/train.py`` command line of a run or a multirun: ``-m`` for a multirun or one job
    of one (``mode``), the task's overrides, then Hydra's own (output directory, launcher, ...)
    without the ``hydra.mode`` Hydra adds itself; each quoted for the shell where it needs it."""
    own = [o for o in hydra if not o.startswith("hydra.mode=")]
    return " ".join(["python scripts/train.py", *(["-m"] if str(mode) == "MULTIRUN" else []),
                     *(shlex.quote(o) for o in [*task, *own])])


def saved_hydra(path: Path) -> dict:
    """The ``hydra`` node of a Hydra config saved at ``path`` (``multirun.yaml``, ``.hydra/hydra.yaml``),
    unresolved: its interpolations (``${hydra:...}`` in a sweep's subdir) resolve only inside a job."""
    return OmegaConf.to_container(OmegaConf.load(path).hydra, resolve=False)


def saved_command(path: Path) -> dict:
    """``{"mode", "task", "hydra"}`` of the Hydra config saved at ``path``, as a start records its
    command (:func:`~nullspace_rl.training.provenance.hydra_command`)."""
    hydra_cfg = saved_hydra(path)
    return {"mode": hydra_cfg.get("mode"), "task": hydra_cfg["overrides"]["task"], "hydra": hydra_cfg["overrides"]["hydra"]}


def hydra_file_command(path: Path) -> str:
    """:func:`train_command` of the Hydra config saved at ``path``."""
    return train_command(**saved_command(path))


def job_commands(run_dir: Path) -> list[dict]:
    """The commands of the jobs that trained the run, as its starts recorded them
    (:func:`~nullspace_rl.training.provenance.training_commands`: the one that made it, then any
    resume that trained it further), else its ``.hydra/hydra.yaml`` (runs made before starts
    recorded their command); ``[]`` when neither."""
    commands, saved = training_commands(run_dir), run_dir / ".hydra" / "hydra.yaml"
    return commands if commands else ([saved_command(saved)] if saved.is_file() else [])


def sweep_jobs(multirun: dict) -> list[dict] | None:
    """The task overrides of each job a multirun (``multirun``: its saved ``hydra`` node) launches,
    each as ``{key: value}`` (values as YAML reads them), expanded as Hydra's basic sweeper does:
    its sweeper's params (an experiment file's) first, then the command line's overrides, a key
    given in both taking the command line's value; ``None`` when Hydra cannot expand them (another
    sweeper, overrides it does not parse)."""
    sweeper = multirun.get("sweeper") or {}
    if not str(sweeper.get("_target_", "BasicSweeper")).endswith("BasicSweeper"):
        return None
    params = [f"{k}={v}" for k, v in (sweeper.get("params") or {}).items()]
    try:
        overrides = OverridesParser.create().parse_overrides([*params, *multirun["overrides"]["task"]])
        combinations = BasicSweeper.split_arguments(overrides, None)[0]
    except HydraException:
        return None
    return [_as_settings(job) for job in combinations]


def _as_settings(task: list[str]) -> dict:
    return {key: _value(value) for key, _, value in (o.partition("=") for o in task)}


def _own_hydra_overrides(overrides) -> list[tuple[str, str]]:
    return [o.partition("=")[::2] for o in overrides or [] if not o.startswith("hydra.mode=")]


def same_hydra_overrides(job: list[str] | None, multirun: list[str] | None) -> bool:
    """Whether a job's Hydra overrides are its multirun's: the same keys in the same order, each with
    the multirun's value, or any value where that holds an interpolation (a job records
    ``hydra.sweep.subdir=${hydra:runtime.choices.algo}/seed${seed}`` resolved, ``naf/seed1``)."""
    mine, theirs = _own_hydra_overrides(job), _own_hydra_overrides(multirun)
    return len(mine) == len(theirs) and all(
        k == key and (v == value or "${" in value) for (k, v), (key, value) in zip(mine, theirs))


def sweep_covers(multirun: dict, command: dict) -> bool:
    """Whether a job's recorded ``command`` (``{"mode", "task", "hydra"}``) is one the multirun
    launched: the same Hydra overrides (output directory, launcher, ...; :func:`same_hydra_overrides`)
    and task overrides that are exactly one of :func:`sweep_jobs`. A job of a later multirun into
    the same directory, or of one with more or fewer settings, is not covered (Hydra keeps the last
    ``multirun.yaml`` there, even of a multirun that trained nothing)."""
    if not same_hydra_overrides(command.get("hydra"), multirun["overrides"].get("hydra")):
        return False
    jobs = sweep_jobs(multirun)
    return jobs is not None and _as_settings(command["task"]) in jobs


def multirun_files(directory: Path) -> list[Path]:
    """The ``multirun.yaml`` of ``directory`` and of each directory above it, nearest first: the
    multiruns whose sweep directory holds it (an experiment may write its runs below another's
    directory, as ``fig2`` into ``table2`` and ``table3``)."""
    directory = Path(directory).absolute()
    return [d / "multirun.yaml" for d in (directory, *directory.parents) if (d / "multirun.yaml").is_file()]


def run_commands(dirs: list[Path], runs: list[dict]) -> list[str]:
    """The commands that made ``runs``, in an order that remakes them: for each of ``dirs``, the
    command of each multirun saved in or above the directory (its last one there) that covers some
    of its runs' jobs (:func:`sweep_covers`), and the command of each job no such multirun covers;
    the commands that made runs first, then those that resumed them (:func:`job_commands`: a
    command's rank is that of the latest start it covers), each command once."""
    ranked = []  # (rank, command): 0 made a run, k its k-th resume that trained it further
    for d in dirs:
        jobs = [(rank, c) for r in runs if r["dir"].is_relative_to(Path(d)) for rank, c in enumerate(job_commands(r["dir"]))]
        for mr in multirun_files(d):
            multirun = saved_hydra(mr)
            covered = [(rank, c) for rank, c in jobs if sweep_covers(multirun, c)]
            if covered:
                ranked.append((max(rank for rank, _ in covered), hydra_file_command(mr)))
            jobs = [j for j in jobs if j not in covered]
        ranked += [(rank, train_command(**c)) for rank, c in jobs]
    return list(dict.fromkeys(command for _, command in sorted(ranked, key=lambda rc: rc[0])))


def _value(text: str):
    """An override's value as YAML reads it (a job's saved ``False`` is the command line's ``false``)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def code_label(starts: list[dict]) -> str:
    """The short commit(s) a run was made with, ``+`` marking uncommitted changes; ``not recorded``
    for runs without ``run_info.json``."""
    if not starts:
        return "not recorded"
    labels = []
    for r in starts:
        label = (r.get("commit") or "unknown")[:7] + ("+" if r.get("dirty") else "")
        if label not in labels:
            labels.append(label)
    return ", ".join(labels)


def violation_pct(run: dict, threshold: float) -> float:
    """% of the run's episodes whose largest constraint error exceeded ``threshold`` (an episode
    without any active constraint, ``max_error`` null, exceeded none)."""
    eps = run["episodes"]
    return 100.0 * sum(e["max_error"] is not None and e["max_error"] > threshold for e in eps) / len(eps)


def learned_at(run: dict, rate: float, window: int) -> int | None:
    """First episode at which the trailing ``window``-episode success rate reaches ``rate``."""
    s = [float(e["success"]) for e in run["episodes"]]
    for i in range(window - 1, len(s)):
        if sum(s[i - window + 1 : i + 1]) / window >= rate:
            return i + 1
    return None


def paper_learned(cfg: dict, run: dict) -> str:
    """The paper's "learned within about N episodes" for a null-space run's task (Fig. 2 a, c, d), "—"
    for a baseline (the paper gives no such figure for them) and for a task without one in
    ``conf/report.yaml``."""
    within = cfg["paper"].get("learned_within_episodes", {}).get(run["env"])
    return "—" if run["safety"] != "nullspace" or within is None else f"~{within}"


def spread(values: list[float]) -> str:
    """``mean (min–max), k seeds`` of a table cell (``value, 1 seed`` for one run)."""
    if len(values) == 1:
        return f"{values[0]:.1f}, 1 seed"
    return f"{statistics.mean(values):.1f} ({min(values):.1f}–{max(values):.1f}), {len(values)} seeds"


def group(runs, threshold: float):
    """Runs made at ``safety.threshold == threshold``, by (env, algo, safety mode).

    The runs of one group are the seeds of one experiment: a group whose runs differ in a
    setting of ``SETTINGS`` other than those grouped by (e.g. one NAF run with
    ``algo.input_norm=none`` among runs with ``batch``, or a book run with other phases), or in
    which a seed appears twice, is refused, naming the setting and the two runs."""
    out = defaultdict(list)
    for r in runs:
        if math.isclose(r["threshold"], threshold):
            out[(r["env"], r["algo"], r["safety"])].append(r)
    for rs in out.values():
        for r in rs[1:]:
            diff = first_difference(rs[0]["settings"], r["settings"])
            if diff is not None:
                raise SystemExit(f"report: runs {rs[0]['dir']} and {r['dir']} belong to one table cell but differ "
                                 f"in {diff}; give the report the runs of one experiment")
        seeds = {}
        for r in rs:
            if r["seed"] in seeds:
                raise SystemExit(f"report: runs {seeds[r['seed']]} and {r['dir']} belong to one table cell and have "
                                 f"the same seed {r['seed']}; give the report each seed of an experiment once")
            seeds[r["seed"]] = r["dir"]
    return out


def plot_panel(ax, groups, env, safety, algos, title):
    drawn = False
    for algo in algos:
        for mode in ([safety] if safety else ["nullspace", "baseline"]):
            rs = groups.get((env, algo, mode), [])
            if not rs:
                continue
            n = min(len(r["episodes"]) for r in rs)
            returns = np.array([[e["episode_return"] for e in r["episodes"][:n]] for r in rs])
            mean = returns.mean(0)
            std = returns.std(0, ddof=1) if len(rs) > 1 else np.zeros_like(mean)  # the sample standard deviation
            x = np.arange(1, n + 1)
            ax.plot(x, mean, label=f"{algo} {mode}" if safety is None else algo)
            ax.fill_between(x, mean - std, mean + std, alpha=0.2)
            drawn = True
    ax.set_title(title)
    ax.set_xlabel("episode")
    ax.set_ylabel("episode return")
    if drawn:
        ax.legend()
    return drawn


def _quoted_value(path: Path) -> str:
    """A path as a Hydra override's value, quoted (a ``,`` or ``=`` in it would split the override)."""
    return "'" + str(path).replace("\\", "\\\\").replace("'", "\\'") + "'"


def render_pictures(runs, figures: Path) -> list[tuple[str, str]]:
    """Fig. 1/3/4-like pictures of each task, from the policy of the null-space NAF run with the
    highest success rate over its last episodes (among equals the lowest seed, then the lowest
    threshold), where one exists; the caption names its seed and threshold."""
    pictures = []
    for env in sorted({r["env"] for r in runs}):
        candidates = [r for r in runs if r["env"] == env and r["safety"] == "nullspace" and r["algo"] == "naf"
                      and (r["dir"] / "policy.pt").exists()]
        best = min(candidates, key=lambda r: (-r["summary"]["success_rate_last20"], r["seed"], r["threshold"]), default=None)
        label = "random commands" if best is None else f"trained NAF policy (seed {best['seed']}, threshold {best['threshold']:g} m)"
        source = [f"env={env}", "policy=random"] if best is None else [f"run={_quoted_value(best['dir'])}"]  # its own settings
        cmd = [sys.executable, str(ROOT / "scripts" / "render.py"), *source,
               "frames=[0,300]", f"out_dir={_quoted_value(figures)}", f"hydra.run.dir={_quoted_value(figures / '.render' / env)}"]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"report: rendering {env} failed:\n{proc.stderr[-2000:]}")
        files = json.loads(proc.stdout.strip().splitlines()[-1])["files"]
        pictures += [(f"{env}, {label}, {Path(f).stem.split('_')[-1]}", f)
                     for f in files]
    return pictures


def check_report_config(cfg: dict) -> None:
    """``SystemExit`` naming the first setting of ``conf/report.yaml`` out of its range:
    ``parallel_jobs`` and ``learned_window`` integers >= 1, ``learned_success_rate`` in (0, 1],
    ``table2_threshold`` and every one of ``thresholds`` a number > 0, no threshold twice, and the
    paper's Table III number for each threshold and mode."""
    def number(x) -> bool:
        return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)

    for key in ("parallel_jobs", "learned_window"):
        value = cfg.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SystemExit(f"conf/report.yaml: {key} must be an integer >= 1, got {value!r}")
    rate = cfg.get("learned_success_rate")
    if not number(rate) or not 0 < rate <= 1:
        raise SystemExit(f"conf/report.yaml: learned_success_rate must be in (0, 1], got {rate!r}")
    thresholds = cfg.get("thresholds")
    if not isinstance(thresholds, list) or not thresholds:
        raise SystemExit(f"conf/report.yaml: thresholds must be a list of numbers > 0, got {thresholds!r}")
    for key, value in [("table2_threshold", cfg.get("table2_threshold"))] + [(f"thresholds[{i}]", t) for i, t in enumerate(thresholds)]:
        if not number(value) or value <= 0:
            raise SystemExit(f"conf/report.yaml: {key} must be a number > 0, got {value!r}")
    if len(set(thresholds)) != len(thresholds):
        raise SystemExit(f"conf/report.yaml: thresholds has a value twice: {thresholds}")
    paper = (cfg.get("paper") or {}).get("table3", {}).get("naf", {})
    for mode in ("nullspace", "baseline"):  # Table III prints the paper's number beside each of ours
        for t in thresholds:
            if str(t) not in (paper.get(mode) or {}):
                raise SystemExit(f"conf/report.yaml: paper.table3.naf.{mode} has no entry for the threshold {t} "
                                 f"(thresholds); give the paper's number, or leave the threshold out")


def install_figures(staged: Path, figures: Path) -> None:
    """Move the files made in ``staged`` into ``figures`` (made if missing), replacing those of the
    same name: a report that fails before this leaves the figures of the last page as they were."""
    figures.mkdir(parents=True, exist_ok=True)
    for f in sorted(p for p in staged.iterdir() if p.is_file()):
        shutil.move(f, figures / f.name)


def write_report(args, argv, cfg: dict, code: dict, runs: list[dict], figures: Path, staged: Path, notes) -> None:
    """Write the page, its figures (made in ``staged`` first) and ``results.json`` from ``runs``."""
    jobs = cfg["parallel_jobs"]
    left_out = unfinished_runs(args.dirs)
    if left_out:
        print(f"report: {len(left_out)} runs have no summary.json (running, stopped or failed) and are left out: "
              f"{[str(r) for r in left_out]}", file=sys.stderr)
    troubled = [r for r in runs if r["summary"].get("physics_errors") or r["summary"].get("qp_failed_steps")]
    if troubled:
        print(f"report: {len(troubled)} runs had physics errors or failed QP levels: "
              f"{[str(r['dir']) for r in troubled]}", file=sys.stderr)
    th = cfg["table2_threshold"]
    groups = group(runs, th)  # Table II, Fig. 2
    untabled = [r for r in runs if not in_table2(r, th) and not in_table3(r, cfg["thresholds"])]
    if untabled:
        print(f"report: {len(untabled)} runs are in neither table (Table II: {', '.join(REACH_ENVS)} at table2_threshold "
              f"{th} m; Table III: panda_book NAF at thresholds {cfg['thresholds']} m; conf/report.yaml); they are listed "
              f"in the learning table only: {[str(r['dir']) for r in untabled]}", file=sys.stderr)
    numbers: dict = {"table2": {}, "table3": {}, "runs": []}
    lines = ["# Results", "",
             "Generated by `scripts/report.py` from the runs listed at the end; the paper's numbers are from "
             "`conf/report.yaml`. Violation rate: % of episodes in which some constraint's error exceeded the "
             "threshold, measured at every controller step from the simulator's state. Each run is counted at its "
             "own `safety.threshold`, where the monitor also ends its episodes; Table II and Fig. 2 use the runs at "
             f"{th} m, Table III each threshold's runs.", ""]

    lines += ["## Table II: violation rate on the reaching tasks (%)", "",
              f"Threshold {th} m. Ours: mean over seeds (min–max), and the number of seeds; paper in the next column.", "",
              "| method | 3-DOF null space | paper | 3-DOF baseline | paper | Panda null space | paper | Panda baseline | paper |",
              "|---|---|---|---|---|---|---|---|---|"]
    for algo in ALGOS:
        row = [algo.upper() if algo != "reinforce" else "REINFORCE"]
        for env in ("planar_reach", "panda_reach"):
            for mode in ("nullspace", "baseline"):
                rs = groups.get((env, algo, mode), [])
                vals = [violation_pct(r, th) for r in rs]
                numbers["table2"].setdefault(env, {}).setdefault(algo, {})[mode] = vals
                row += [spread(vals) if vals else "not run", f"{cfg['paper']['table2'][env][algo][mode]:.1f}"]
        lines.append("| " + " | ".join(row) + " |")

    lines += ["", "## Table III: violation rate on the book task (%), NAF", "",
              "| threshold | null space | paper | baseline | paper |", "|---|---|---|---|---|"]
    for t in cfg["thresholds"]:
        row = [f"{t} m"]
        for mode in ("nullspace", "baseline"):
            vals = [violation_pct(r, t) for r in group(runs, t).get(("panda_book", "naf", mode), [])]
            numbers["table3"].setdefault(mode, {})[str(t)] = vals
            row += [spread(vals) if vals else "not run", f"{cfg['paper']['table3']['naf'][mode][str(t)]:.1f}"]
        lines.append("| " + " | ".join(row) + " |")

    lines += ["", "## Fig. 2: learning curves", "",
              "Episode return, mean ± sample standard deviation over seeds. "
              f"\"Learned at\" is the first episode (counted from 1) whose trailing {cfg['learned_window']}-episode "
              f"success rate reaches {cfg['learned_success_rate']}.", ""]
    for key, (env, safety, algos, title) in PANELS.items():
        fig, ax = plt.subplots(figsize=(6, 3.5))
        if plot_panel(ax, groups, env, safety, algos, f"({key}) {title}"):
            path = figures / f"fig2{key}.png"
            fig.tight_layout()
            fig.savefig(staged / path.name, dpi=100)
            lines.append(f"![Fig. 2({key})]({path.relative_to(args.out.parent) if path.is_relative_to(args.out.parent) else path})")
            lines.append("")
        plt.close(fig)

    lines += ["## Learning speed and success", "",
              "\"code\": the commit each run was made with (`+`: with uncommitted changes to tracked files; "
              "\"not recorded\": a run made before runs recorded it).", "",
              "\"time in episodes\": the sum of the run's episodes' wall times (acting and updating), without the "
              "process's start-up and the checkpoint written after each episode.", "",
              "| env | algo | safety | threshold (m) | seed | episodes | success rate, last 20 | learned at | paper: learned within | time in episodes (s) | code |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(runs, key=lambda r: (r["env"], r["algo"], r["safety"], r["threshold"], r["seed"])):
        s = r["summary"]
        at = learned_at(r, cfg["learned_success_rate"], cfg["learned_window"])
        numbers["runs"].append({"dir": str(r["dir"]), **s, "threshold": r["threshold"], "learned_at": at, "code": r["code"]})
        lines.append(f"| {r['env']} | {r['algo']} | {r['safety']} | {r['threshold']:g} | {r['seed']} | {s['episodes']} | "
                     f"{s['success_rate_last20']:.2f} | {at if at is not None else 'not yet'} | "
                     f"{paper_learned(cfg, r)} | {s['wall_s']:.1f} | {r['code']} |")

    lines += ["", "## Wall time", "",
              f"The sum of the runs' times in episodes, and the least wall time {jobs} parallel jobs could take for them "
              f"(the sum over {jobs}, or the longest run if that is longer), on the machine and at the load they ran at; "
              "each process's start-up and checkpoints come on top.", "",
              f"| runs | count | total run time (h) | with {jobs} parallel jobs, at least (h) | longest run (s) |",
              "|---|---|---|---|---|"]
    numbers["wall_time"] = {}
    for label, member in (("Table II (planar_reach, panda_reach)", lambda r: in_table2(r, th)),
                          ("Table III (panda_book)", lambda r: in_table3(r, cfg["thresholds"])), ("all", lambda r: True)):
        walls = [r["summary"]["wall_s"] for r in runs if member(r)]
        if not walls:
            continue
        total, longest = sum(walls) / 3600, max(walls)
        least = max(total / jobs, longest / 3600)
        numbers["wall_time"][label] = {"count": len(walls), "total_h": total, "least_h": least, "longest_s": longest}
        lines.append(f"| {label} | {len(walls)} | {total:.2f} | {least:.2f} | {longest:.1f} |")

    if not args.no_render:
        lines += ["", "## The tasks (as Fig. 1, 3, 4)", ""]
        for caption, made in render_pictures(runs, staged):
            path = figures / Path(made).name
            lines += [f"![{caption}]({path.relative_to(args.out.parent) if path.is_relative_to(args.out.parent) else path})", ""]

    if notes is not None:
        lines += ["", notes.read_text().strip(), ""]

    if troubled:
        lines += ["", "## Physics errors and failed QP levels", "",
                  "Counted by each run (`summary.json`); such a step is handled (the physics restored, the QP's "
                  "safe fallback), not a result of the method.", "",
                  "| run | episodes with a physics error | policy steps with a failed QP level |", "|---|---|---|"]
        lines += [f"| `{r['dir']}` | {r['summary'].get('physics_errors', 0)} | {r['summary'].get('qp_failed_steps', 0)} |"
                  for r in troubled]
    lines += ["", "## Provenance", "", f"Generated at commit `{code['commit'] or 'unknown'}`{' (with uncommitted changes)' if code['dirty'] else ''}.", ""]
    if left_out:
        lines += [f"Left out, with no `summary.json` (running, stopped or failed): {', '.join(f'`{r}`' for r in left_out)}.", ""]
    lines += ["Commands:", "", "```bash"]
    lines += run_commands(args.dirs, runs)
    lines += ["python scripts/report.py " + " ".join(shlex.quote(a) for a in argv), "```", ""]
    install_figures(staged, figures)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    (args.out.parent / "results.json").write_text(json.dumps(numbers, indent=1))
    print(json.dumps({"out": str(args.out), "runs": len(runs)}))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", type=Path, help="multirun directories")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    ap.add_argument("--figures", type=Path, default=None, help="default: <out dir>/figures")
    ap.add_argument("--no-render", action="store_true", help="skip the rendered pictures of the tasks")
    ap.add_argument("--notes", type=Path, default=None,
                    help="hand-written reading of the numbers, put on the page as it is (default: "
                         "docs/results_notes.md on docs/results.md, none on another page)")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    code = code_info(ROOT)  # before this report writes its own outputs (tracked files themselves)
    cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "report.yaml"))
    check_report_config(cfg)
    args.out = args.out.resolve()
    notes = args.notes
    if notes is None and args.out == (ROOT / "docs" / "results.md").resolve():
        notes = ROOT / "docs" / "results_notes.md"
    if notes is not None and not notes.is_file():
        raise SystemExit(f"report: --notes {notes}: no such file")
    figures = (args.figures or args.out.parent / "figures").resolve()
    runs = load_runs(args.dirs)
    staged = Path(tempfile.mkdtemp(prefix="report-figures-"))  # moved into `figures` once the page is made
    try:
        write_report(args, argv, cfg, code, runs, figures, staged, notes)
    finally:
        shutil.rmtree(staged, ignore_errors=True)


if __name__ == "__main__":
    main()
