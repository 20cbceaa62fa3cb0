"""The quick profile end to end: a multirun of scripts/train.py, then scripts/report.py on it."""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]


def _run(*cmd):
    env = {**os.environ, "MUJOCO_GL": "osmesa", "HYDRA_FULL_ERROR": "1"}
    proc = subprocess.run([sys.executable, *cmd], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_quick_profile_multirun_to_report(tmp_path):
    sweep = tmp_path / "multirun"
    _run("scripts/train.py", "+experiment=quick", f"hydra.sweep.dir={sweep}")
    # A book baseline run at the other threshold of Table III (its episodes end at 0.05 m).
    book = tmp_path / "book"
    _run("scripts/train.py", "env=panda_book", "algo=naf", "safety=baseline", "safety.threshold=0.05", "train.episodes=1",
         "episode.max_policy_steps=10", "train.batch_size=8", "progress_bar=false", f"hydra.run.dir={book}")
    out = tmp_path / "docs" / "results.md"
    _run("scripts/report.py", str(sweep), str(book), "--out", str(out), "--no-render")
    page = out.read_text()
    numbers = json.loads((out.parent / "results.json").read_text())
    assert f"python scripts/report.py {sweep} {book} --out {out} --no-render" in page  # its own command, whole

    # Each run is counted at its own threshold: the book run in Table III's 0.05 m column only.
    book_episodes = [json.loads(x) for x in (book / "episodes.jsonl").read_text().splitlines()]
    assert numbers["table3"]["baseline"] == {
        "0.02": [], "0.05": [100.0 * sum(e["max_error"] > 0.05 for e in book_episodes) / len(book_episodes)]}
    assert numbers["table3"]["nullspace"] == {"0.02": [], "0.05": []}

    # Every run of the sweep was read, and its numbers are those of its own episodes.
    summaries = sorted(sweep.glob("**/summary.json"))
    assert len(summaries) == 4 and len(numbers["runs"]) == 5
    for summary in summaries:
        episodes = [json.loads(x) for x in (summary.parent / "episodes.jsonl").read_text().splitlines()]
        violated = 100.0 * sum(e["max_error"] > 0.02 for e in episodes) / len(episodes)
        cfg = OmegaConf.load(summary.parent / ".hydra" / "config.yaml")
        assert numbers["table2"]["planar_reach"][cfg.algo.name][cfg.safety.mode] == [violated]
        assert json.loads(summary.read_text())["episodes"] == 2

    # No number on the page that neither the runs nor the paper's table in conf/report.yaml gave.
    paper = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "report.yaml"))["paper"]
    allowed = {f"{v:.1f}" for env in paper["table2"].values() for a in env.values() for v in a.values()}
    allowed |= {f"{v:.1f}" for m in paper["table3"]["naf"].values() for v in m.values()}
    for run in numbers["runs"]:
        allowed |= {f"{run['success_rate_last20']:.2f}", f"{run['wall_s']:.1f}", str(run["episodes"]), str(run["seed"]),
                    str(run["learned_at"])}
        allowed |= set(re.findall(r"~?\d+(?:\.\d+)?", run["code"]))  # the commit it ran, e.g. 1a2b3c4
    for vals in numbers["table2"]["planar_reach"].values():
        allowed |= {f"{v:.1f}" for vs in vals.values() for v in vs} | {str(len(vs)) for vs in vals.values()}
    allowed |= {f"{v:.1f}" for m in numbers["table3"].values() for vs in m.values() for v in vs} | {"0.02", "0.05"}
    allowed |= {str(len(vs)) for m in numbers["table3"].values() for vs in m.values()}  # seeds per cell
    allowed |= {f"~{v}" for v in paper["learned_within_episodes"].values()}
    walls = [run["wall_s"] for run in numbers["runs"]]
    assert numbers["wall_time"]["all"]["count"] == 5
    assert numbers["wall_time"]["all"]["total_h"] == pytest.approx(sum(walls) / 3600)
    assert numbers["wall_time"]["all"]["least_h"] == pytest.approx(max(sum(walls) / 3600 / 2, max(walls) / 3600))
    for t in numbers["wall_time"].values():
        allowed |= {str(t["count"]), f"{t['total_h']:.2f}", f"{t['least_h']:.2f}", f"{t['longest_s']:.1f}"}
    table_rows = [ln for ln in page.splitlines() if ln.startswith("| ") and not ln.startswith("| method")
                  and not ln.startswith("| env") and not ln.startswith("| threshold") and not ln.startswith("| runs")]
    for row in table_rows:
        for cell in row.strip("|").split("|")[1:]:
            for token in re.findall(r"~?\d+(?:\.\d+)?", cell):
                assert token in allowed or cell.strip() in ("not run", "not yet"), (row, token)
    assert "![Fig. 2(a)]" in page and (out.parent / "figures" / "fig2a.png").stat().st_size > 1000
    assert f"python scripts/train.py -m +experiment=quick hydra.sweep.dir={sweep}" in page
    assert "python scripts/train.py env=panda_book algo=naf safety=baseline safety.threshold=0.05" in page
    assert f"hydra.run.dir={book}" in page  # a single run's command names its directory
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    # outside a git checkout (an unpacked archive) a run records no commit
    assert {run["code"].rstrip("+") for run in numbers["runs"]} == {head[:7] or "unknown"}

    # A run of another experiment in the same table cell is refused, naming the setting.
    other = tmp_path / "other"
    _run("scripts/train.py", "algo=naf", "algo.input_norm=none", "train.episodes=2", "episode.max_policy_steps=10",
         "algo.batch_size=8", "algo.updates_per_episode=2", "progress_bar=false", f"hydra.run.dir={other}")
    proc = subprocess.run([sys.executable, "scripts/report.py", str(sweep), str(other), "--out", str(tmp_path / "x.md"),
                           "--no-render"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode != 0 and "algo.input_norm ('batch' vs 'none')" in proc.stderr
    assert not (tmp_path / "x.md").exists()


GOOD_REPORT_CFG = {"parallel_jobs": 2, "learned_window": 10, "learned_success_rate": 0.5, "table2_threshold": 0.02,
                   "thresholds": [0.02, 0.05],
                   "paper": {"table3": {"naf": {m: {"0.02": 1.0, "0.05": 1.0} for m in ("nullspace", "baseline")}}}}


@pytest.mark.parametrize("key, bad, match", [
    *[("parallel_jobs", bad, "parallel_jobs must be an integer >= 1") for bad in (0, -2, 1.5, True, "2", None)],
    ("learned_window", 0, "learned_window must be an integer >= 1"), ("learned_window", 2.5, "learned_window"),
    ("learned_success_rate", 0.0, r"learned_success_rate must be in \(0, 1\]"), ("learned_success_rate", 1.5, "learned_success_rate"),
    ("table2_threshold", -0.02, "table2_threshold must be a number > 0"), ("thresholds", [0.02, "x"], r"thresholds\[1\]"),
    ("thresholds", [], "thresholds must be a list"),
    ("thresholds", [0.02, 0.02], "thresholds has a value twice"),
    ("thresholds", [0.02, 0.03], "paper.table3.naf.nullspace has no entry for the threshold 0.03"),
])
def test_report_refuses_a_bad_setting_of_its_config(report, key, bad, match):
    report.check_report_config(GOOD_REPORT_CFG)
    with pytest.raises(SystemExit, match=f"conf/report.yaml: {match}"):
        report.check_report_config({**GOOD_REPORT_CFG, key: bad})


def _finished_run(run_dir: Path, *overrides: str, episodes: int = 2) -> Path:
    """A run directory as a finished training run leaves it (the files scripts/report.py reads),
    with the composed config of ``overrides`` and ``episodes`` logged episodes."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"train.episodes={episodes}", *overrides])
    (run_dir / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, run_dir / ".hydra" / "config.yaml")
    lines = [{"episode": i, "episode_return": -1.0, "success": False, "max_error": -0.1, "wall_s": 1.0}
             for i in range(episodes)]
    (run_dir / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in lines))
    summary = {"env": cfg.env.name, "algo": cfg.algo.name, "safety": cfg.safety.mode, "seed": cfg.seed,
               "episodes": episodes, "success_rate_last20": 0.0, "violation_rate": 0.0, "wall_s": float(episodes)}
    (run_dir / "summary.json").write_text(json.dumps(summary) + "\n")
    return run_dir


@functools.cache
def _report_script():
    spec = importlib.util.spec_from_file_location("report_script_in_process", ROOT / "scripts" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _report(tmp_path, *dirs):
    """scripts/report.py on ``dirs`` (``--no-render``), run in this process as its command line would
    run it (a ``SystemExit`` message is what the process prints on stderr before exiting with 1):
    the outcome, with ``returncode`` and ``stderr``, and the numbers it wrote when it succeeded."""
    out = tmp_path / "docs" / "results.md"
    stderr, returncode = io.StringIO(), 0
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        try:
            _report_script().main([*map(str, dirs), "--out", str(out), "--no-render"])
        except SystemExit as exc:
            if exc.code not in (None, 0):
                print(exc.code, file=sys.stderr)
                returncode = 1
    done = SimpleNamespace(returncode=returncode, stderr=stderr.getvalue())
    return done, (json.loads((out.parent / "results.json").read_text()) if returncode == 0 else None)


def test_report_reads_each_run_once_and_refuses_mixed_or_unfinished_cells(tmp_path):
    runs = tmp_path / "runs"
    for seed in (0, 1):
        _finished_run(runs / f"seed{seed}", f"seed={seed}")
    proc, numbers = _report(tmp_path, runs, runs / "seed0")  # seed0 given twice: read once
    assert proc.returncode == 0, proc.stderr
    assert sorted(r["seed"] for r in numbers["runs"]) == [0, 1]

    # Another experiment's run in the same cell (no termination on violation): refused by name.
    _finished_run(tmp_path / "other", "seed=2", "safety.terminate=false")
    proc, _ = _report(tmp_path, runs, tmp_path / "other")
    assert proc.returncode != 0 and "safety.terminate (True vs False)" in proc.stderr
    # The same seed twice in one cell.
    _finished_run(tmp_path / "again", "seed=1")
    proc, _ = _report(tmp_path, runs, tmp_path / "again")
    assert proc.returncode != 0 and "same seed 1" in proc.stderr
    # A run at another threshold is another cell, not a mixed one.
    _finished_run(tmp_path / "loose", "seed=0", "safety.threshold=0.05")
    proc, _ = _report(tmp_path, runs, tmp_path / "loose")
    assert proc.returncode == 0, proc.stderr
    # Table III's 0.05 m column is the book's: a planar run at 0.05 m is in neither table, and said so
    assert "1 runs are in neither table" in proc.stderr and str(tmp_path / "loose") in proc.stderr
    page = (tmp_path / "docs" / "results.md").read_text()
    assert "| NAF | 0.0 (0.0–0.0), 2 seeds | 0.0 |" in page  # each cell says how many seeds it averages
    # A run at a threshold of neither table is said to be left out of them.
    _finished_run(tmp_path / "odd", "seed=0", "safety.threshold=0.03")
    proc, numbers = _report(tmp_path, runs, tmp_path / "odd")
    assert proc.returncode == 0 and "1 runs are in neither table" in proc.stderr and str(tmp_path / "odd") in proc.stderr
    assert len(numbers["runs"]) == 3 and numbers["table2"]["planar_reach"]["naf"]["nullspace"] == [0.0, 0.0]

    # A summary that does not count the logged episodes (a run resumed and not finished).
    with open(runs / "seed1" / "episodes.jsonl", "a") as f:
        f.write(json.dumps({"episode": 2, "episode_return": -1.0, "success": False, "max_error": -0.1,
                            "wall_s": 1.0}) + "\n")
    proc, _ = _report(tmp_path, runs)
    assert proc.returncode != 0 and "counts 2 episodes, episodes.jsonl holds 3 (numbered 0-2)" in proc.stderr
    # A log that lost an episode, with a summary that counts what is left.
    log, summary = runs / "seed1" / "episodes.jsonl", runs / "seed1" / "summary.json"
    log.write_text(log.read_text().splitlines(keepends=True)[1])
    summary.write_text(json.dumps({**json.loads(summary.read_text()), "episodes": 1}))
    proc, _ = _report(tmp_path, runs)
    assert proc.returncode != 0 and "holds 1 (numbered 1), the run's train.episodes is 2" in proc.stderr
    # A record without its number, before a numbered one, is named as such.
    kept = json.loads(log.read_text())
    log.write_text(json.dumps({k: v for k, v in kept.items() if k != "episode"}) + "\n" + json.dumps(kept) + "\n")
    summary.write_text(json.dumps({**json.loads(summary.read_text()), "episodes": 2}))
    proc, _ = _report(tmp_path, runs)
    assert proc.returncode != 0 and "holds 2 (numbered None, 1)" in proc.stderr, proc.stderr


def test_seeds_may_differ_in_settings_their_algorithm_does_not_read(tmp_path):
    _finished_run(tmp_path / "a", "algo=reinforce", "seed=0", "+train.updates_per_episode=10")
    _finished_run(tmp_path / "b", "algo=reinforce", "seed=1")
    proc, numbers = _report(tmp_path, tmp_path / "a", tmp_path / "b")
    assert proc.returncode == 0, proc.stderr  # REINFORCE makes one update per episode whatever the setting
    assert numbers["table2"]["planar_reach"]["reinforce"]["nullspace"] == [0.0, 0.0]
    _finished_run(tmp_path / "c", "algo=naf", "seed=0", "+train.updates_per_episode=10")
    _finished_run(tmp_path / "d", "algo=naf", "seed=1")
    proc, _ = _report(tmp_path, tmp_path / "c", tmp_path / "d")
    assert proc.returncode != 0 and "train.updates_per_episode" in proc.stderr


def test_a_multirun_names_the_jobs_it_made_and_its_saved_interpolations_are_kept(tmp_path):
    """A job is one combination of its multirun's overrides (command line or an experiment's sweeper
    params, ``False`` as ``false``), another multirun's job in the same directory is not; a saved
    ``${hydra:...}`` override is printed as given, quoted for the shell, not resolved."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("report_script", ROOT / "scripts" / "report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    multirun = {"overrides": {"task": ["env=panda_reach", "algo=naf,ddpg", "seed=0,1,2", "progress_bar=false"],
                              "hydra": []}, "sweeper": {"params": None}}
    def job(*task):
        return {"mode": "MULTIRUN", "task": list(task), "hydra": []}

    assert report.sweep_covers(multirun, job("env=panda_reach", "algo=ddpg", "seed=2", "progress_bar=False"))
    assert not report.sweep_covers(multirun, job("env=planar_reach", "algo=ddpg", "seed=2", "progress_bar=False"))
    assert not report.sweep_covers(multirun, job("env=panda_reach", "algo=naf", "seed=0", "safety=baseline"))
    experiment = {"overrides": {"task": ["+experiment=quick"], "hydra": []}, "sweeper": {"params": {"algo": "naf,ddpg"}}}
    assert report.sweep_covers(experiment, job("algo=naf", "+experiment=quick"))
    saved = tmp_path / "multirun.yaml"
    subdir = "hydra.sweep.subdir=${hydra:runtime.choices.env}/seed${seed}"
    saved.write_text(OmegaConf.to_yaml({"hydra": {"mode": "MULTIRUN", "overrides": {
        "task": ["seed=0,1"], "hydra": ["hydra.mode=MULTIRUN", subdir]}}}))
    assert report.hydra_file_command(saved) == f"python scripts/train.py -m seed=0,1 '{subdir}'"


def test_damaged_unfinished_and_troubled_runs_are_named(tmp_path, monkeypatch):
    """A damaged summary.json or episodes.jsonl is refused naming the file (and line), before the
    report writes anything; a run without summary.json is left out and listed; runs with physics
    errors or failed QP levels are listed with their counts."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("report_script", ROOT / "scripts" / "report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    runs = tmp_path / "runs"
    for seed in (0, 1):
        _finished_run(runs / f"seed{seed}", f"seed={seed}")
    log = runs / "seed1" / "episodes.jsonl"
    whole = log.read_text()
    log.write_text(whole + '{"episode": 2, "episo\n')
    with pytest.raises(SystemExit, match=r"seed1/episodes.jsonl, line 3: not a JSON record"):
        report.read_records(log)
    log.write_text(whole)
    summary = runs / "seed0" / "summary.json"
    finished = json.loads(summary.read_text())
    for damaged, match in (("null", "expected a JSON object, got NoneType"),
                           (json.dumps({k: v for k, v in finished.items() if k != "wall_s"}), "'wall_s' must be a number")):
        summary.write_text(damaged)
        with pytest.raises(SystemExit, match=f"seed0/summary.json: {match}"):
            report.load_runs([runs])
    summary.write_text(json.dumps(finished))
    info = runs / "seed1" / "run_info.json"  # none: a run made before starts were recorded
    for damaged, match in (("[{", "not a run_info file"), ("[1]", "start record 0 is a int, not an object")):
        info.write_text(damaged)
        with pytest.raises(SystemExit, match=f"seed1/run_info.json: {match}"):
            report.load_runs([runs])
    info.write_text('[{"start_episode": 0}]')  # a record without its commit
    assert report.load_runs([runs])[1]["code"] == "unknown"
    info.unlink()
    summary.write_text('{"env": "planar_reach", "episo')
    proc, _ = _report(tmp_path, runs)
    assert proc.returncode != 0 and "seed0/summary.json: unreadable (JSONDecodeError" in proc.stderr
    assert not (tmp_path / "docs").exists()  # refused before writing anything

    summary.write_text(json.dumps({**finished, "physics_errors": 1, "qp_failed_steps": 3}))
    stopped = runs / "seed2"
    stopped.mkdir()
    (stopped / "episodes.jsonl").write_text(json.dumps({"episode": 0}) + "\n")
    proc, numbers = _report(tmp_path, runs)
    assert proc.returncode == 0, proc.stderr
    assert len(numbers["runs"]) == 2
    assert "1 runs have no summary.json" in proc.stderr and str(stopped) in proc.stderr
    assert "1 runs had physics errors or failed QP levels" in proc.stderr
    page = (tmp_path / "docs" / "results.md").read_text()
    assert f"Left out, with no `summary.json` (running, stopped or failed): `{stopped}`." in page
    assert f"| `{runs / 'seed0'}` | 1 | 3 |" in page

    # A report that fails after drawing leaves the last page's figures as they were, and adds none.
    figures = tmp_path / "docs" / "figures"
    drawn = {p.name: p.stat().st_mtime_ns for p in figures.iterdir()}
    assert "fig2a.png" in drawn
    staged = []

    def render_fails(runs, where):
        staged.append(where)
        (where / "planar_reach_step000.png").write_bytes(b"made, then the rendering failed")
        raise SystemExit("report: rendering planar_reach failed")

    monkeypatch.setattr(report, "render_pictures", render_fails)
    with pytest.raises(SystemExit, match="rendering planar_reach failed"):
        report.main([str(runs), "--out", str(tmp_path / "docs" / "results.md")])
    assert {p.name: p.stat().st_mtime_ns for p in figures.iterdir()} == drawn
    assert (tmp_path / "docs" / "results.md").read_text() == page and not staged[0].exists()

    def render(runs, where):
        (where / "planar_reach_step000.png").write_bytes(b"a picture")
        return [("planar_reach, random commands, step000", str(where / "planar_reach_step000.png"))]

    monkeypatch.setattr(report, "render_pictures", render)
    report.main([str(runs), "--out", str(tmp_path / "docs" / "results.md")])
    assert (figures / "planar_reach_step000.png").read_bytes() == b"a picture"
    assert "![planar_reach, random commands, step000](figures/planar_reach_step000.png)" in (tmp_path / "docs" / "results.md").read_text()


# ------------------------------------------------------------------ the report's arithmetic, by hand
def _episodes(**columns):
    n = len(next(iter(columns.values())))
    return {"episodes": [{k: v[i] for k, v in columns.items()} for i in range(n)]}


def test_violation_rate_counts_the_episodes_strictly_above_the_threshold(report):
    run = _episodes(max_error=[0.01, 0.02, 0.03, None, 0.05])  # None: no active constraint in the episode
    assert report.violation_pct(run, 0.02) == pytest.approx(40.0)  # 0.03 and 0.05 of 5 episodes
    assert report.violation_pct(run, 0.0) == pytest.approx(80.0)


def test_learned_at_is_the_first_episode_from_one_whose_window_reaches_the_rate(report):
    # trailing windows of 4 end at episodes 4, 5, ...: success rates 0.5, 0.75 -> episode 5
    assert report.learned_at(_episodes(success=[0, 1, 1, 0, 1, 1, 1, 0]), 0.75, 4) == 5
    assert report.learned_at(_episodes(success=[1, 1, 1, 0, 0]), 1.0, 3) == 3  # the first full window, exactly
    assert report.learned_at(_episodes(success=[1, 1, 0, 1, 1]), 1.0, 3) is None
    assert report.learned_at(_episodes(success=[1, 1]), 0.5, 3) is None  # fewer episodes than the window


def test_a_cell_is_the_mean_then_the_range_of_its_seeds(report):
    assert report.spread([1.0, 2.0, 6.0]) == "3.0 (1.0–6.0), 3 seeds"
    assert report.spread([4.0]) == "4.0, 1 seed"


def test_a_learning_curve_is_the_mean_with_a_band_of_one_sample_standard_deviation(report):
    runs = [_episodes(episode_return=[0.0, 0.0, 5.0]), _episodes(episode_return=[2.0, 4.0, 5.0])]
    fig, ax = report.plt.subplots()
    try:
        assert report.plot_panel(ax, {("env", "naf", "nullspace"): runs}, "env", "nullspace", ("naf",), "t")
        (line,) = ax.get_lines()
        assert line.get_ydata().tolist() == [1.0, 2.0, 5.0]
        band = ax.collections[0].get_paths()[0].vertices
        for x, top in {1.0: 1.0 + 2**0.5, 2.0: 2.0 + 2 * 2**0.5, 3.0: 5.0}.items():  # std of (0, 2), (0, 4), (5, 5)
            assert band[band[:, 0] == x, 1].max() == pytest.approx(top)
    finally:
        report.plt.close(fig)


def test_the_least_wall_time_is_the_longest_run_when_it_exceeds_each_jobs_share(tmp_path):
    jobs = OmegaConf.load(ROOT / "conf" / "report.yaml").parallel_jobs
    walls = [100.0, 10000.0]
    for seed, wall in enumerate(walls):
        summary = _finished_run(tmp_path / "runs" / f"seed{seed}", f"seed={seed}") / "summary.json"
        summary.write_text(json.dumps({**json.loads(summary.read_text()), "wall_s": wall}))
    proc, numbers = _report(tmp_path, tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr
    assert max(walls) > sum(walls) / jobs  # the case of this test
    assert numbers["wall_time"]["all"] == {"count": 2, "total_h": pytest.approx(sum(walls) / 3600),
                                           "least_h": pytest.approx(max(walls) / 3600), "longest_s": max(walls)}
