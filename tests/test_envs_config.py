"""Configuration of the environments: loading, overrides, and every refusal at construction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from nullspace_rl.envs import (
    CONF_DIR_ENV,
    EnvConfigError,
    arm_reach,
    env_config_path,
    load_env_config,
    make_dm_env,
    make_env,
    rl_level_index,
)
from nullspace_rl.robot import RobotModelError

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------ loading
def test_default_config_is_the_repo_file():
    for name in ("planar_reach", "panda_reach", "panda_book"):
        assert env_config_path(name) == REPO / "conf" / "env" / f"{name}.yaml"
        cfg = load_env_config(name)
        assert cfg["name"] == name
        # the posture's nominal pose is the reset pose (relative interpolation, resolved)
        for phase in cfg["safety"]["phases"].values():
            posture = [t for level in phase["levels"] for t in level if t["type"] == "posture"]
            assert posture and posture[0]["nominal_q"] == cfg["start_q"]


def test_planar_stack_equals_the_table1_stack():
    stack = OmegaConf.to_container(OmegaConf.load(REPO / "conf" / "stack" / "planar3_table1.yaml"), resolve=True)
    env_levels = load_env_config("planar_reach")["safety"]["phases"]["C0"]["levels"]
    assert env_levels == stack["levels"]


def test_each_phase_has_one_rl_task():
    for name in ("planar_reach", "panda_reach", "panda_book"):
        for phase in load_env_config(name)["safety"]["phases"].values():
            level = phase["levels"][rl_level_index(phase["levels"])]
            assert [t["type"] for t in level] == ["acceleration_command"]


def test_config_mapping_and_hydra_style_node(tmp_path, monkeypatch):
    raw = OmegaConf.load(env_config_path("panda_reach"))
    # a plain mapping, a DictConfig nested under `env` (as in a composed Hydra config), a file path
    nested = OmegaConf.create({"env": raw, "other": {"x": 1}})
    for cfg in (OmegaConf.to_container(raw), nested.env, str(env_config_path("panda_reach"))):
        env = make_env("panda_reach", cfg)
        assert env.config == load_env_config("panda_reach")
    # overrides: nested mappings merge, the posture follows an overridden start pose
    q = [0.0, -1.0, 0.0, -2.6, 0.0, 1.8, 0.8]
    env = make_env("panda_reach", nested.env, start_q=q, reward={"success_bonus": 100.0})
    assert env.config["reward"] == {"distance_weight": 10.0, "success_distance": 0.02, "success_bonus": 100.0}
    assert env.safety_config["phases"]["C0"]["levels"][3][0]["nominal_q"] == q
    torch.testing.assert_close(env.reset()["joint_position"], torch.tensor(q, dtype=torch.float64))
    # the conf directory can be moved with NULLSPACE_RL_CONF_DIR
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "planar_reach.yaml").write_text(
        env_config_path("planar_reach").read_text().replace("goal: [-0.2, -0.5]", "goal: [-0.1, -0.5]")
    )
    monkeypatch.setenv(CONF_DIR_ENV, str(tmp_path))
    assert make_env("planar_reach").config["goal"] == [-0.1, -0.5]
    with pytest.raises(EnvConfigError, match=CONF_DIR_ENV):
        make_env("panda_book")


def test_overrides_reach_interpolations_of_a_node_resolved_in_its_root():
    """A node whose interpolations reach outside it: the overrides are merged before resolving."""
    raw = OmegaConf.load(env_config_path("panda_reach"))
    raw.control_timestep = "${sim.dt}"
    root = OmegaConf.create({"env": raw, "sim": {"dt": 0.02}})
    OmegaConf.set_struct(root, True)
    OmegaConf.set_readonly(root, True)
    q = [0.0, -1.0, 0.0, -2.6, 0.0, 1.8, 0.8]
    cfg = load_env_config("panda_reach", root.env, {"start_q": q})
    assert cfg["control_timestep"] == 0.02 and cfg["start_q"] == q
    assert cfg["safety"]["phases"]["C0"]["levels"][3][0]["nominal_q"] == q
    assert list(root.env.start_q) == [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84]  # the root is left as it was


def test_arm_reach_refuses_a_site_off_the_robot():
    env = make_dm_env("planar_reach")
    model = env.physics.model.ptr
    with pytest.raises(RobotModelError, match="no site named 'tip'"):
        arm_reach(model, env.robot, "tip")
    with pytest.raises(RobotModelError, match="'goal' is on body 'world'"):
        arm_reach(model, env.robot, "goal")


def test_control_timestep_sets_the_substeps():
    env = make_dm_env("planar_reach", control_timestep=0.02)
    assert env.control_timestep() == pytest.approx(0.02)
    env = make_dm_env("planar_reach")
    assert env.control_timestep() == pytest.approx(0.01)
    assert env.robot.dof == 3 and env.config["name"] == "planar_reach" and "goal" in env.scene_info


# ---------------------------------------------------------------------------------------- refusals

def _planar_q_with_ee_at(target):
    from nullspace_rl.envs import solve_site_ik

    env = make_dm_env("planar_reach")
    r = solve_site_ik(env.physics.model.ptr, ["ee"], [target], [0.3, -0.8, -1.3], env.robot.qpos_indices,
                      env.robot.qvel_indices, -2 * np.ones(3), 2 * np.ones(3))
    assert r.error < 1e-6
    return r.q.tolist()


def _book_cfg():
    return load_env_config("panda_book")


BAD = {
    # case: (name, overrides, text the message must contain)
    "unknown env name": ("planar_reacher", {}, "known: ['planar_reach', 'panda_reach', 'panda_book']"),
    "unknown top-level key": ("planar_reach", {"gaol": [0.0, 0.0]}, "'gaol'"),
    "unknown nested key": ("panda_reach", {"reward": {"success_radius": 0.05}}, "'reward.success_radius'"),
    "unknown scene key": ("panda_book", {"scene": {"cabinet": {"colour": [1, 0, 0, 1]}}}, "'scene.cabinet.colour'"),
    "unknown phase key": ("panda_book", {"safety": {"phases": {"C1": {"priority": 1}}}}, "'safety.phases.C1.priority'"),
    "planar goal out of reach": ("planar_reach", {"goal": [1.2, 0.0]}, "goal = [1.2, 0.0] is outside the reachable"),
    "panda goal out of reach": ("panda_reach", {"goal": [-1.2, 0.0, 0.72]}, "goal = [-1.2, 0.0, 0.72] is outside"),
    "goal of wrong size": ("planar_reach", {"goal": [0.1]}, "goal must be 2"),
    "panda goal of the planar size": ("panda_reach", {"goal": [-0.2, 0.0]}, "goal must be 3"),
    "planar goal of the panda size": ("planar_reach", {"goal": [-0.2, -0.5, 0.0]}, "goal must be 2"),
    "goal of four numbers": ("panda_reach", {"goal": [-0.2, 0.0, 0.72, 0.0]}, "goal: expected at most 3"),
    "end effector not in the model": ("planar_reach", {"robot": {"end_effector": "tip"}}, "robot.end_effector"),
    "end effector a world site": ("planar_reach", {"robot": {"end_effector": "goal"}}, "robot.end_effector"),
    "end effector a body (reaching)": ("panda_reach", {"robot": {"end_effector": "link7"}}, "robot.end_effector"),
    "unknown robot asset": ("planar_reach", {"robot": {"asset": "foo"}}, "robot.asset: no shipped robot named 'foo'"),
    "book attached to no name": ("panda_book", {"book": {"attach_to": None}}, "book.attach_to: expected the name of a body"),
    "end effector not a name": ("panda_reach", {"robot": {"end_effector": None}},
                                "robot.end_effector = None, robot.limits = 'controller': end effector must be a name"),
    "end effector other than the RL task's point": ("panda_reach", {"robot": {"end_effector": "flange"}},
                                                    "robot.end_effector = 'flange' (on link 'hand' at [0.0, 0.0, 0.0]) "
                                                    "is not the point the RL task 'rl_command'"),
    "book target line out of reach": (
        "panda_book", {"target_lines": [[-1.6, 0.78], [-0.25, 0.78], [-0.25, 0.58], [-0.39, 0.58]]}, "target_lines[0]"
    ),
    "planar start outside joint limits": ("planar_reach", {"start_q": [2.5, -0.8, -1.3]}, "start_q[0] = 2.5"),
    "panda start outside controller limits": ("panda_reach", {"start_q": [0.0, -1.17, 0.0, -0.1, 0.0, 1.82, 0.84]},
                                              "start_q[3] = -0.1 is outside the joint limits [-3.0, -0.15]"),
    "start pose of wrong size": ("panda_reach", {"start_q": [0.0, 0.0]}, "start_q must be 7"),
    "planar start beyond the right plane": ("planar_reach", {"start_q": [0.0, 0.0, 0.0]}, "'right_plane'"),
    "panda start below the workspace": ("panda_reach", {"robot": {"base": {"pos": [0.4, 0.0, 0.2]}}}, "'down_plane'"),
    "book start outside the C0 cuboid": (  # joint1 turned from -0.51 to 0.6: the end effector leaves x <= 0.2
        "panda_book", {"start_q": [0.6, -1.0474, 0.5367, -2.6745, 2.4022, 2.8413, 1.971]}, "'c0_cuboid'"
    ),
    "control timestep not a multiple": ("planar_reach", {"control_timestep": 0.005}, "control_timestep = 0.005"),
    "control timestep negative": ("planar_reach", {"control_timestep": -0.01}, "control_timestep"),
    "control timestep a flag": ("planar_reach", {"control_timestep": True}, "control_timestep: expected a number, got True"),
    "control timestep a string": ("planar_reach", {"control_timestep": "0.01"}, "control_timestep: expected a number, got '0.01'"),
    "goal of strings": ("planar_reach", {"goal": ["-0.2", "-0.5"]}, "goal: expected at most 3 numbers (x, y, z), got ['-0.2', '-0.5']"),
    "base position of strings": ("planar_reach", {"robot": {"base": {"pos": ["0", "0", "0"]}}},
                                 "robot.base.pos: expected 3 numbers, got ['0', '0', '0']"),
    "start pose of strings": ("planar_reach", {"start_q": ["0.3", "-0.8", "-1.3"]}, "start_q must be 3 numbers, got ['0.3'"),
    "start pose of flags": ("planar_reach", {"start_q": [True, False, True]}, "start_q must be 3 numbers, got [True"),
    "target lines of strings": ("panda_book", {"target_lines": [["0.0", "0.62"]] * 4}, "target_lines[0]: expected 2 numbers"),
    "floor of negative size": ("planar_reach", {"scene": {"floor": {"half_size": [-1, -2]}}},
                               "scene.floor.half_size: expected 2 positive numbers"),
    "negative reward weight": ("planar_reach", {"reward": {"distance_weight": -1.0}}, "reward.distance_weight"),
    "unknown limit set": ("panda_reach", {"robot": {"limits": "factory"}}, "limit set 'factory'"),
    "unknown task type": ("planar_reach", {"safety": {"phases": {"C0": {"levels": [[{"type": "wall"}]]}}}},
                          "safety.phases.C0.levels[0][0].type"),
    "bad task parameter": ("panda_reach", {"safety": {"phases": {"C0": {"levels": [
        [{"type": "plane", "points": "ee", "normal": [0, 0], "offset": 0.7}],
        [{"type": "acceleration_command", "point": "ee", "axes": [[1, 0, 0]]}]]}}}}, "safety.phases.C0.levels[0][0]"),
    "RL axes other than the goal's world axes": ("panda_reach", {"goal": [-0.2, 0.72], "safety": {"phases": {"C0": {"levels": [
        [{"type": "joint_limits"}], [{"type": "acceleration_command", "point": "ee", "axes": [[1, 0, 0], [0, 0, 1]]}]]}}}},
        "must command those axes ([[1, 0, 0], [0, 1, 0]]), got axes [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]"),
    "no RL task": ("panda_reach", {"safety": {"phases": {"C0": {"levels": [[{"type": "joint_limits"}]]}}}},
                   "exactly one RL task"),
    "unknown switch phase": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C2", "condition": {}}]}},
                             "safety.switches[0].to"),
    "unknown switch condition type": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C1", "condition": {
        "type": "allx"}}]}}, "safety.switches[0].condition.type: unknown condition type 'allx'"),
    "switch height not a number": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C1", "condition": {
        "type": "points_above", "points": ["book_corner_0"], "height": "0.555"}}]}},
        "safety.switches[0].condition.height: expected a finite number, got '0.555'"),
    "misspelt switch condition key": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C1", "condition": {
        "type": "points_above", "points": ["book_corner_0"], "heigth": 0.5}}]}},
        "safety.switches[0].condition: unknown keys ['heigth'] for type 'points_above'"),
    "switch into its own phase": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C0", "condition": {}}]}},
                                  "safety.switches[0]: from and to are the same phase 'C0'"),
    "unknown switch point": ("panda_book", {"safety": {"switches": [{
        "from": "C0", "to": "C1", "condition": {"type": "points_above", "points": ["book_corner_9"], "height": 0.5},
    }]}}, "safety.switches[0].condition.points"),
    "unknown nested switch point": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C1", "condition": {
        "type": "all", "of": [{"type": "points_above", "points": ["book_corner_0", "book_corner_9"], "height": 0.5}],
    }}]}}, "safety.switches[0].condition.of[0].points[1]"),
    "unknown switch key": ("panda_book", {"safety": {"switches": [{"from": "C0", "to": "C1", "condition": {},
                                                                   "once": True}]}}, "'safety.switches[0].once'"),
    "switches not a list": ("panda_book", {"safety": {"switches": {"from": "C0", "to": "C1"}}}, "safety.switches"),
    "switches not a list (cfg)": ("panda_book", {"cfg": {**_book_cfg(), "safety": {**_book_cfg()["safety"],
                                                                               "switches": {"from": "C0"}}}},
                                  "safety.switches: expected a list"),
    "missing cabinet position (cfg)": ("panda_book", {"cfg": {**_book_cfg(), "scene": {**_book_cfg()["scene"], "cabinet": {
        k: v for k, v in _book_cfg()["scene"]["cabinet"].items() if k != "pos"}}}}, "missing config key 'scene.cabinet.pos'"),
    "two tasks of one name in a phase": ("panda_reach", {"safety": {"phases": {"C0": {"levels": [
        [{"type": "joint_limits", "name": "up_plane"}, {"type": "plane", "name": "up_plane", "points": "ee",
                                                       "normal": [0, 0, -1], "offset": -1.3}],
        [{"type": "acceleration_command", "point": "ee", "axes": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}]]}}}},
        "safety.phases.C0.levels[0][1]: a second task named 'up_plane' in phase 'C0' (the first is safety.phases.C0.levels[0][0])"),
    "unknown safety key": ("panda_book", {"safety": {"initial_phase": "C1"}}, "'safety.initial_phase'"),
    "book corner outside the book": (
        "panda_book", {"book": {"corners": [[0, 0.2, 0.1], [0, 0.07, 0.1], [0, 0.07, -0.1], [0, -0.07, -0.1]]}},
        "book.corners[0]",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_refused(case):
    name, overrides, text = BAD[case]
    with pytest.raises(EnvConfigError) as info:
        make_env(name, **overrides)
    assert text in str(info.value), str(info.value)


def test_start_inside_an_obstacle_is_refused():
    q = _planar_q_with_ee_at([0.2, -0.1, 0.0])  # centre of obstacle_2
    with pytest.raises(EnvConfigError, match="'obstacle_2'"):
        make_env("planar_reach", start_q=q)


@pytest.mark.parametrize("x", [0.601, 0.599])
def test_a_start_pose_is_refused_for_any_violation_however_small(x):
    """The end effector 1 mm beyond the right plane (x ≤ 0.6) at the start is refused, 1 mm inside is not."""
    q = _planar_q_with_ee_at([x, 0.0, 0.0])
    if x > 0.6:
        with pytest.raises(EnvConfigError, match="'right_plane'") as info:
            make_env("planar_reach", start_q=q)
        depth = float(str(info.value).split(" by ")[1].split()[0])
        assert depth == pytest.approx(1e-3, abs=1e-5)
    else:
        assert make_env("planar_reach", start_q=q).name == "planar_reach"


def test_config_for_another_env_is_refused():
    with pytest.raises(EnvConfigError, match="name: the configuration is for 'planar_reach', not 'panda_reach'"):
        make_env("panda_reach", cfg=load_env_config("planar_reach"))
    assert make_env(cfg=load_env_config("planar_reach")).name == "planar_reach"  # name taken from cfg


def test_bad_cfg_type_is_refused():
    with pytest.raises(EnvConfigError, match="cfg"):
        make_env("planar_reach", cfg=42)
    with pytest.raises(EnvConfigError, match="no such configuration file"):
        make_env("planar_reach", cfg="/nonexistent/planar_reach.yaml")
    with pytest.raises(EnvConfigError, match="cfg: no such configuration file '/nonexistent/planar_reach.yaml'"):
        make_env(cfg="/nonexistent/planar_reach.yaml")  # no name given: the file is named, not the name


def test_a_yaml_file_as_cfg(tmp_path):
    """A file is read as the configuration, named by its own ``name``; one that does not parse or
    holds a list is refused naming the file."""
    source = Path(__file__).resolve().parents[1] / "conf" / "env" / "planar_reach.yaml"
    assert make_env(cfg=str(source)).name == "planar_reach"
    listed, broken = tmp_path / "list.yaml", tmp_path / "broken.yaml"
    listed.write_text("- 1\n- 2\n")
    broken.write_text("goal: [0.1, 0.2\n")
    with pytest.raises(EnvConfigError, match="list.yaml: an environment configuration is a mapping"):
        make_env("planar_reach", cfg=str(listed))
    with pytest.raises(EnvConfigError, match="broken.yaml: not a readable YAML configuration"):
        make_env("planar_reach", cfg=str(broken))
