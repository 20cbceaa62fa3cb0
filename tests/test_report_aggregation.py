"""scripts/report.py's reading of runs into tables: which runs each table counts, how runs are grouped
into cells (and refused), the labels of a run's code and of its episode numbers, the commands the
page prints, and which runs are left out as unfinished."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def _run(env="planar_reach", algo="naf", safety="nullspace", threshold=0.02, seed=0, settings=None, **extra):
    return {"env": env, "algo": algo, "safety": safety, "threshold": threshold, "seed": seed,
            "dir": Path(f"/runs/{env}/{algo}/{safety}/{threshold}/seed{seed}"),
            "settings": settings if settings is not None else {"algo": {"name": algo, "lr": 1e-3}}, **extra}


def test_table2_counts_reaching_runs_of_the_three_algorithms_at_its_threshold(report):
    assert report.in_table2(_run(), 0.02)
    assert report.in_table2(_run(env="panda_reach", algo="reinforce"), 0.02)
    assert report.in_table2(_run(threshold=0.02 + 1e-12), 0.02)  # the same threshold, as written in another run
    assert not report.in_table2(_run(threshold=0.05), 0.02)
    assert not report.in_table2(_run(env="panda_book"), 0.02)
    assert not report.in_table2(_run(algo="sac"), 0.02)


def test_table3_counts_naf_book_runs_at_any_of_its_thresholds(report):
    assert report.in_table3(_run(env="panda_book", threshold=0.05), [0.02, 0.05])
    assert report.in_table3(_run(env="panda_book", threshold=0.02), [0.02, 0.05])
    assert not report.in_table3(_run(env="panda_book", threshold=0.03), [0.02, 0.05])
    assert not report.in_table3(_run(env="panda_book", algo="ddpg", threshold=0.02), [0.02, 0.05])
    assert not report.in_table3(_run(env="panda_reach", threshold=0.02), [0.02, 0.05])


def test_runs_are_grouped_by_env_algorithm_and_mode_at_the_threshold(report):
    runs = [_run(seed=0), _run(seed=1), _run(safety="baseline"), _run(algo="ddpg"), _run(threshold=0.05, seed=7)]
    groups = report.group(runs, 0.02)
    assert sorted(groups) == [("planar_reach", "ddpg", "nullspace"), ("planar_reach", "naf", "baseline"),
                              ("planar_reach", "naf", "nullspace")]
    assert [r["seed"] for r in groups[("planar_reach", "naf", "nullspace")]] == [0, 1]
    assert [r["seed"] for r in report.group(runs, 0.05)[("planar_reach", "naf", "nullspace")]] == [7]


def test_a_cell_whose_runs_differ_in_a_setting_is_refused_naming_it(report):
    runs = [_run(seed=0), _run(seed=1, settings={"algo": {"name": "naf", "lr": 1e-2}})]
    with pytest.raises(SystemExit, match=r"belong to one table cell but differ in algo.lr \(0.001 vs 0.01\)"):
        report.group(runs, 0.02)


def test_a_cell_with_a_seed_twice_is_refused_naming_the_seed(report):
    with pytest.raises(SystemExit, match=r"have the same seed 3"):
        report.group([_run(seed=3), _run(seed=3)], 0.02)


def test_episode_numbers_are_shown_as_ranges(report):
    assert report._ranges([0, 1, 2, 5, 6]) == "0-2, 5-6"
    assert report._ranges([0, 2, 3, 9]) == "0, 2-3, 9"
    assert report._ranges([4]) == "4"
    assert report._ranges([]) == "none"
    assert report._ranges([0, 1, None]) == "0-1, None"  # a record without its number
    assert report._ranges([0, None, 1, 2]) == "0, None, 1-2"
    assert report._ranges([0, True, 2]) == "0, True, 2"


def test_the_code_label_lists_each_commit_once_marking_uncommitted_changes(report):
    starts = [{"commit": "0123456789abcdef", "dirty": False}, {"commit": "0123456789abcdef", "dirty": False},
              {"commit": "fedcba9876543210", "dirty": True}, {"commit": None, "dirty": None}]
    assert report.code_label(starts) == "0123456, fedcba9+, unknown"
    assert report.code_label([]) == "not recorded"


def test_the_papers_learned_within_is_given_for_null_space_runs_of_a_task_that_has_one(report):
    cfg = {"paper": {"learned_within_episodes": {"planar_reach": 40}}}
    assert report.paper_learned(cfg, _run()) == "~40"
    assert report.paper_learned(cfg, _run(safety="baseline")) == "—"
    assert report.paper_learned(cfg, _run(env="panda_reach")) == "—"
    assert report.paper_learned({"paper": {}}, _run()) == "—"


def test_a_train_command_marks_a_multirun_and_leaves_out_hydras_own_mode(report):
    assert report.train_command("RUN", ["algo=naf"], ["hydra.mode=RUN", "hydra.run.dir=/tmp/x"]) == \
        "python scripts/train.py algo=naf hydra.run.dir=/tmp/x"
    assert report.train_command("MULTIRUN", ["seed=0,1"], []) == "python scripts/train.py -m seed=0,1"
    assert report.train_command(None, ["env.goal=[0.1, 0.2]"], []) == "python scripts/train.py 'env.goal=[0.1, 0.2]'"


def _job(*task, hydra=()):
    """A job's command as its start records it."""
    return {"mode": "MULTIRUN", "task": list(task), "hydra": list(hydra)}


BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


def test_a_job_is_covered_only_by_a_multirun_that_launches_exactly_its_overrides(report):
    multirun = {"overrides": {"task": ["seed=0,1", "algo=naf"], "hydra": []}, "sweeper": None}
    assert report.sweep_covers(multirun, _job("seed=1", "algo=naf"))
    assert report.sweep_covers(multirun, _job("algo=naf", "seed=1", hydra=["hydra.mode=MULTIRUN"]))  # any order
    assert not report.sweep_covers(multirun, _job("seed=2", "algo=naf"))
    assert not report.sweep_covers(multirun, _job("seed=1"))  # a job without a setting the multirun gives
    assert not report.sweep_covers(multirun, _job("seed=1", "algo=naf", "env=panda_reach"))  # one it does not give
    assert not report.sweep_covers(multirun, _job("seed=0,1", "algo=naf"))  # the sweep itself is no job
    assert not report.sweep_covers(multirun, _job("seed=1", "algo=naf", hydra=["hydra/launcher=slurm"]))  # launched otherwise
    assert report.sweep_covers({"overrides": {"task": ["+experiment=quick"], "hydra": []}}, _job("+experiment=quick"))


def test_a_jobs_resolved_hydra_override_matches_its_multiruns_interpolation(report):
    """A job records its Hydra overrides resolved; the multirun keeps ``${...}`` as given."""
    subdir = "hydra.sweep.subdir=${hydra:runtime.choices.algo}/seed${seed}"
    multirun = {"overrides": {"task": ["algo=naf", "seed=0,1"], "hydra": ["hydra.sweep.dir=/m", subdir]}}
    assert report.sweep_covers(multirun, _job("algo=naf", "seed=1", hydra=["hydra.sweep.dir=/m", "hydra.sweep.subdir=naf/seed1"]))
    assert not report.sweep_covers(multirun, _job("algo=naf", "seed=1", hydra=["hydra.sweep.dir=/n", "hydra.sweep.subdir=naf/seed1"]))
    assert not report.sweep_covers(multirun, _job("algo=naf", "seed=1", hydra=["hydra.sweep.dir=/m"]))


def test_the_command_line_wins_over_an_experiments_sweep_as_in_hydra(report):
    """``+experiment=quick seed=1`` into a directory of ``+experiment=quick`` runs launches seed 1
    only: the seed-0 jobs are not that multirun's, whatever the experiment file sweeps."""
    multirun = {"overrides": {"task": ["+experiment=quick", "seed=1"], "hydra": []},
                "sweeper": {"_target_": BASIC_SWEEPER, "params": {"algo": "naf,ddpg", "seed": "0"}}}
    assert report.sweep_covers(multirun, _job("algo=ddpg", "seed=1", "+experiment=quick"))
    assert not report.sweep_covers(multirun, _job("algo=ddpg", "seed=0", "+experiment=quick"))
    assert len(report.sweep_jobs(multirun)) == 2


def test_a_multirun_hydra_cannot_expand_covers_nothing(report):
    other = {"overrides": {"task": ["seed=0"], "hydra": []}, "sweeper": {"_target_": "some.OptunaSweeper", "params": {}}}
    assert report.sweep_jobs(other) is None and not report.sweep_covers(other, _job("seed=0"))
    unparsed = {"overrides": {"task": ["seed=[0"], "hydra": []}, "sweeper": None}
    assert report.sweep_jobs(unparsed) is None and not report.sweep_covers(unparsed, _job("seed=[0"))


def test_a_run_at_a_threshold_per_constraint_is_refused_naming_the_setting(report):
    from omegaconf import OmegaConf

    assert report.single_threshold(Path("/r"), OmegaConf.create({"safety": {"threshold": 0.05}})) == 0.05
    for bad in ({"obstacle_1": 0.05}, True, "0.02"):
        with pytest.raises(SystemExit, match=r"/r: safety.threshold is .*, not one number"):
            report.single_threshold(Path("/r"), OmegaConf.create({"safety": {"threshold": bad}}))


def test_override_values_are_compared_as_yaml_reads_them(report):
    assert report._value("false") is False and report._value("0.50") == 0.5 and report._value("[1, 2]") == [1, 2]
    assert report._value("a: [") == "a: ["  # not YAML: the text itself


def test_a_job_command_is_the_recorded_one_else_hydras_saved_one(report, tmp_path):
    from omegaconf import OmegaConf

    assert report.job_commands(tmp_path) == []
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(OmegaConf.create({"hydra": {"mode": "RUN", "overrides": {"task": ["seed=3"], "hydra": []}}}),
                   tmp_path / ".hydra" / "hydra.yaml")
    assert report.job_commands(tmp_path) == [{"mode": "RUN", "task": ["seed=3"], "hydra": []}]
    recorded = {"mode": "RUN", "task": ["seed=4"], "hydra": []}
    (tmp_path / "run_info.json").write_text(json.dumps([{"start_episode": 0, "command": recorded}]))
    assert report.job_commands(tmp_path) == [recorded]


def test_a_run_resumed_to_train_longer_lists_that_resume_too(report, tmp_path):
    """The page's commands must make the episodes its tables count: a resume that raised
    ``train.episodes`` is listed after the command that made the run; one that found it finished not."""
    made = {"mode": "RUN", "task": ["seed=4", "train.episodes=2"], "hydra": []}
    longer = {"mode": "RUN", "task": ["seed=4", "train.episodes=4", "resume=true"], "hydra": []}
    again = {"mode": "RUN", "task": ["seed=4", "train.episodes=4", "resume=true", "logger=csv"], "hydra": []}
    records = [{"start_episode": 0, "command": made, "settings": {"train": {"episodes": 2}}},
               {"start_episode": 2, "command": longer, "settings": {"train": {"episodes": 4}}},
               {"start_episode": 4, "command": again, "settings": {"train": {"episodes": 4}}}]
    (tmp_path / "run_info.json").write_text(json.dumps(records))
    assert report.job_commands(tmp_path) == [made, longer]
    assert report.run_commands([tmp_path], [{"dir": tmp_path}]) == [
        "python scripts/train.py seed=4 train.episodes=2", "python scripts/train.py seed=4 train.episodes=4 resume=true"]


def test_the_commands_that_made_runs_come_before_a_multirun_that_resumed_them(report, tmp_path):
    """Two jobs of a multirun whose record was replaced by a later ``resume=true`` multirun into the
    same directory: their own commands first, then the resume (in that order they remake the runs)."""
    from omegaconf import OmegaConf

    resume = ["algo=naf", "seed=0,1", "train.episodes=4", "resume=true"]
    OmegaConf.save(OmegaConf.create({"hydra": {"mode": "MULTIRUN", "overrides": {"task": resume, "hydra": []}}}),
                   tmp_path / "multirun.yaml")
    runs = []
    for seed in (0, 1):
        run_dir = tmp_path / f"seed{seed}"
        run_dir.mkdir()
        made = {"mode": "MULTIRUN", "task": ["algo=naf", f"seed={seed}", "train.episodes=4"], "hydra": []}
        again = {"mode": "MULTIRUN", "task": ["algo=naf", f"seed={seed}", "train.episodes=4", "resume=true"], "hydra": []}
        episodes = {"train": {"episodes": 4}}  # stopped after 2 of 4 episodes, then resumed
        (run_dir / "run_info.json").write_text(json.dumps([{"start_episode": 0, "command": made, "settings": episodes},
                                                           {"start_episode": 2, "command": again, "settings": episodes}]))
        runs.append({"dir": run_dir})
    assert report.run_commands([tmp_path], runs) == [
        "python scripts/train.py -m algo=naf seed=0 train.episodes=4", "python scripts/train.py -m algo=naf seed=1 train.episodes=4",
        "python scripts/train.py -m algo=naf seed=0,1 train.episodes=4 resume=true"]


def test_runs_that_started_and_have_no_summary_are_unfinished(report, tmp_path):
    for name, files in {"done": ["run_info.json", "episodes.jsonl", "summary.json"], "running": ["episodes.jsonl"],
                        "failed": ["run_info.json"], "empty": []}.items():
        (tmp_path / "runs" / name).mkdir(parents=True)
        for f in files:
            (tmp_path / "runs" / name / f).write_text("")
    assert report.unfinished_runs([tmp_path / "runs"]) == [(tmp_path / "runs" / n).resolve() for n in ("failed", "running")]


def test_a_path_is_quoted_as_one_hydra_override_value(report):
    assert report._quoted_value(Path("/a/b,c=d")) == "'/a/b,c=d'"
    assert report._quoted_value(Path("/it's")) == "'/it\\'s'"


def test_the_largest_allowed_success_rate_and_one_job_are_accepted(report):
    cfg = {"parallel_jobs": 1, "learned_window": 1, "learned_success_rate": 1.0, "table2_threshold": 0.02,
           "thresholds": [0.02], "paper": {"table3": {"naf": {m: {"0.02": 1.0} for m in ("nullspace", "baseline")}}}}
    report.check_report_config(cfg)
    with pytest.raises(SystemExit, match=r"paper.table3.naf.baseline has no entry for the threshold 0.02"):
        report.check_report_config({**cfg, "paper": {"table3": {"naf": {"nullspace": {"0.02": 1.0}}}}})


def test_a_multirun_saved_above_the_given_directory_names_the_jobs_it_covers(report, tmp_path):
    """An experiment that writes its runs below another's directory (``fig2`` into ``table2``) saves
    its ``multirun.yaml`` above it: the report gives that multirun's command for the runs it covers
    and each other run its own job's command; a directory's own multirun that made none of them is
    not listed (Hydra keeps the last one there, even of a multirun that trained nothing)."""
    from omegaconf import OmegaConf

    def save_multirun(directory, task, params):
        directory.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(OmegaConf.create({"hydra": {"mode": "MULTIRUN", "overrides": {"task": task, "hydra": []},
                                                   "sweeper": {"params": params}}}), directory / "multirun.yaml")

    def job(run_dir, task):
        run_dir.mkdir(parents=True)
        command = {"mode": "MULTIRUN", "task": task, "hydra": []}
        (run_dir / "run_info.json").write_text(json.dumps([{"start_episode": 0, "command": command}]))
        return {"dir": run_dir}

    sweep = tmp_path / "multirun"
    save_multirun(sweep, ["+experiment=fig2"], {"+fig2": "a,b", "seed": "0,1"})
    runs = [job(sweep / "table2" / "a" / "seed0", ["+fig2=a", "seed=0", "+experiment=fig2"]),
            job(sweep / "table2" / "b" / "seed1", ["+fig2=b", "seed=1", "+experiment=fig2"]),
            job(sweep / "table2" / "c" / "seed0", ["env=panda_reach", "seed=0"])]
    assert report.run_commands([sweep / "table2"], runs) == [
        "python scripts/train.py -m +experiment=fig2", "python scripts/train.py -m env=panda_reach seed=0"]
    save_multirun(sweep / "table2", ["+experiment=table2"], {"seed": "0,1,2"})  # covers none of them
    assert report.run_commands([sweep / "table2"], runs) == [
        "python scripts/train.py -m +experiment=fig2", "python scripts/train.py -m env=panda_reach seed=0"]
    assert report.multirun_files(sweep / "table2") == [sweep / "table2" / "multirun.yaml", sweep / "multirun.yaml"]
