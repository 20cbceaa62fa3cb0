"""A run's start records (``run_info.json``), the settings and command read from them, the comparison
of two runs' settings, and the run directory's lock (:mod:`nullspace_rl.training.provenance`)."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf

from nullspace_rl.training.provenance import (
    RunDirectoryInUse,
    first_difference,
    read_run_info,
    record_start,
    recorded_settings,
    run_config,
    run_lock,
    run_settings,
    run_setup,
    with_added_settings,
)


def test_first_difference_names_the_first_differing_key_with_both_values():
    a = {"algo": {"lr": 1e-3, "tau": 0.01}, "seed": 0}
    b = {"algo": {"lr": 1e-3, "tau": 0.02}, "seed": 1}
    assert first_difference(a, b) == "algo.tau (0.01 vs 0.02)"
    assert first_difference(a, a) is None


def test_first_difference_compares_a_name_before_the_other_keys():
    """Another algorithm is the difference to report, not a setting only one of them has."""
    a = {"algo": {"name": "naf", "batch_size": 8, "lr": 1e-3}}
    b = {"algo": {"name": "ddpg", "batch_size": 16, "actor_lr": 1e-3}}
    assert first_difference(a, b) == "algo.name ('naf' vs 'ddpg')"


@pytest.mark.parametrize("a, b", [({"x": 1, "y": 2}, {"x": 1}), ({"x": 1}, {"x": 1, "y": 2})])
def test_first_difference_names_a_key_set_in_one_run_only(a, b):
    assert first_difference(a, b) == "y (set in one run only)"


def test_first_difference_of_equal_nested_settings_is_none():
    a = {"env": {"name": "planar_reach", "goal": [0.1, 0.2]}, "train": {"episodes": 3}}
    assert first_difference(a, json.loads(json.dumps(a))) is None


def test_recorded_settings_are_those_of_the_latest_start_that_recorded_them():
    records = [{"settings": {"seed": 0}}, {"settings": {"seed": 1}}, {"settings": None}, {}]
    assert recorded_settings(records) == {"seed": 1}
    assert recorded_settings([{"settings": None}]) is None


def test_record_start_appends_a_record_per_start(tmp_path):
    first = record_start(tmp_path, 0, {"seed": 0})
    second = record_start(tmp_path, 3, {"seed": 0})
    assert len(first) == 1 and len(second) == 2
    records = read_run_info(tmp_path)
    assert [r["start_episode"] for r in records] == [0, 3]
    assert all(r["settings"] == {"seed": 0} and r["command"] is None for r in records)  # outside a Hydra job
    assert {"started", "commit", "dirty", "versions"} <= set(records[0])


def test_a_run_without_start_records_has_none(tmp_path):
    assert read_run_info(tmp_path) == []


def test_a_run_info_that_is_not_a_list_is_refused(tmp_path):
    (tmp_path / "run_info.json").write_text(json.dumps({"started": "x"}))
    with pytest.raises(ValueError, match=r"run_info.json: expected a list of start records, got dict"):
        read_run_info(tmp_path)


def _hydra_run(tmp_path, cfg, records=None):
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(OmegaConf.create(cfg), tmp_path / ".hydra" / "config.yaml")
    if records is not None:
        (tmp_path / "run_info.json").write_text(json.dumps(records))


def test_run_config_takes_the_recorded_groups_whole_over_hydras_file(tmp_path):
    """A refused start left its settings in ``.hydra/config.yaml``; the recorded ones win, each group
    replaced whole (a key only the refused start had is gone)."""
    _hydra_run(tmp_path, {"seed": 5, "algo": {"name": "naf", "lr": 0.1, "extra": 1}, "logger": "csv"},
               [{"start_episode": 0, "settings": {"seed": 0, "algo": {"name": "naf", "lr": 0.001}}}])
    cfg = run_config(tmp_path)
    added = {"num_hidden_layers": 2, "output_init_scale": 0.1, "diag_offset": 1e-3,  # NAF's settings added since
             "store_violating": True}
    assert cfg.seed == 0 and OmegaConf.to_container(cfg.algo) == {"name": "naf", "lr": 0.001, **added}
    assert cfg.logger == "csv"


@pytest.mark.parametrize("algo, added", [
    ("naf", {"num_hidden_layers": 2, "output_init_scale": 0.1, "diag_offset": 1e-3, "store_violating": True}),
    ("ddpg", {"output_init_scale": 0.1, "store_violating": True}),
    ("reinforce", {"min_variance": 0.0}),
])
def test_a_run_recorded_before_settings_were_added_reads_with_the_values_it_ran_with(tmp_path, algo, added):
    """The network layout, HoldCommand's reward mode and the QP's numerics came into conf/ after runs
    had been made with them fixed in code; such a run's config has them at those values, and the
    settings it recorded itself are kept."""
    recorded = {"seed": 0, "algo": {"name": algo, "hidden": 128}, "episode": {"policy_rate_hz": 10},
                "train": {"episodes": 4}, "safety": {"mode": "nullspace"}}
    _hydra_run(tmp_path, recorded, [{"start_episode": 0, "settings": recorded}])
    cfg = run_config(tmp_path)
    assert OmegaConf.to_container(cfg.algo) == {"name": algo, "hidden": 128, **added}
    assert OmegaConf.to_container(cfg.episode) == {"policy_rate_hz": 10, "hold_reward": "last"}
    assert OmegaConf.to_container(cfg.train) == {"episodes": 4, "parallel_episodes": 1}
    assert OmegaConf.to_container(cfg.safety) == {"mode": "nullspace", "qp": {
        "equality_band": 1e-5, "inequality_band": 1e-6, "eps_abs": 1e-11, "eps_rel": 1e-11, "max_iter": 100}}
    own = {**recorded, "algo": {"name": algo, **{k: 7 for k in added}}, "episode": {"hold_reward": "sum"}}
    filled = with_added_settings(own)
    assert filled == {**own, "train": {"episodes": 4, "parallel_episodes": 1}, "safety": filled["safety"]}
    filled["safety"]["qp"]["max_iter"] = 7  # a copy of its own: the next run's backfill is unchanged
    assert with_added_settings(own)["safety"]["qp"]["max_iter"] == 100
    assert own["train"] == {"episodes": 4}  # a new dict: the caller's settings are left as they were


def test_run_config_of_a_directory_without_hydra_config_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"not a training run directory"):
        run_config(tmp_path)


def test_run_setup_returns_the_runs_config_and_policy(tmp_path):
    _hydra_run(tmp_path, {"seed": 2, "env": {"name": "planar_reach"}})
    (tmp_path / "policy.pt").write_bytes(b"")
    (tmp_path / "summary.json").write_text("{}")
    cfg, policy = run_setup(tmp_path, ["episodes=3"], ("env",))
    assert cfg.seed == 2 and policy == tmp_path / "policy.pt"


def test_run_setup_refuses_a_run_that_has_not_finished(tmp_path):
    """Resumed and stopped: its policy.pt is of the earlier finish, its settings of the later start."""
    _hydra_run(tmp_path, {"seed": 2, "env": {"name": "planar_reach"}})
    (tmp_path / "policy.pt").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match=r"not finished \(no summary.json.*finish it with resume=true"):
        run_setup(tmp_path, [], ("env",))


@pytest.mark.parametrize("settings", [5, [1], {"safety": None}, {"env": "planar_reach"}])
def test_a_start_record_whose_settings_are_not_groups_is_refused(tmp_path, settings):
    _hydra_run(tmp_path, {"seed": 2}, records=[{"start_episode": 0, "settings": settings}])
    with pytest.raises(ValueError, match=r"run_info.json: start record 0's settings are not an object of the run's "
                                         r"settings groups"):
        run_config(tmp_path)
    (tmp_path / "run_info.json").write_text(json.dumps([{"start_episode": 0, "settings": {"seed": 3, "env": {}}}]))
    assert run_config(tmp_path).seed == 3


def test_run_settings_are_plain_values_of_the_named_keys():
    cfg = OmegaConf.create({"seed": 1, "algo": {"lr": "${x}"}, "x": 0.5, "logger": "csv"})
    settings = run_settings(cfg, ("seed", "algo"))
    assert settings == {"seed": 1, "algo": {"lr": 0.5}} and type(settings["algo"]) is dict


def test_a_held_run_lock_refuses_a_second_holder_naming_the_first(tmp_path):
    """While one holder has the lock, another open of it is refused naming the holder; once released
    the lock can be taken again and its file is emptied."""
    import os

    with run_lock(tmp_path):
        with pytest.raises(RunDirectoryInUse, match=rf"in use by process {os.getpid()} on "):
            with run_lock(tmp_path):
                pass
    assert (tmp_path / ".lock").read_text() == ""
    with run_lock(tmp_path):
        pass
