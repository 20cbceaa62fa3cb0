"""Configuration values that would make the safety layer or the environment meaningless are refused
with an error naming the key: a zero control period of the projection, a success bonus that is not a
finite number."""

import pytest

from test_transforms_env import Planar3Env, table1
from nullspace_rl.envs import make_env
from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import NullSpaceProjection, TransformConfigError


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


@pytest.mark.parametrize("dt", [0.0, -0.01])
def test_projection_refuses_a_control_period_that_is_not_positive(robot, dt):
    """dt integrates q̈ into the commanded velocity: it must be > 0 (0 would command nothing)."""
    with pytest.raises(TransformConfigError, match=r"dt must be a finite number > 0"):
        NullSpaceProjection(table1(robot), dt=dt)


@pytest.mark.parametrize("bonus", [float("nan"), float("inf"), "100", True])
def test_env_refuses_a_success_bonus_that_is_not_a_finite_number(bonus):
    with pytest.raises(EnvConfigError, match=r"reward\.success_bonus"):
        make_env("planar_reach", reward={"success_bonus": bonus})


def test_a_start_pose_on_a_joint_limit_is_inside_it():
    """The Panda's controller limits put joint 7 in [-2.8, 2.8]: a start exactly on the bound -2.8 is
    within them (the check refuses only poses outside), one 1e-3 below it is refused."""
    q = [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, -2.8]
    assert make_env("panda_reach", start_q=q).config["start_q"] == q
    with pytest.raises(EnvConfigError, match=r"start_q\[6\] = -2.801 is outside"):
        make_env("panda_reach", start_q=[0.0, -1.17, 0.0, -2.85, 0.0, 1.82, -2.801])


def test_env_accepts_a_negative_or_zero_success_bonus():
    """The bonus need not be positive (unlike the distance weight): 0 and -1 are valid numbers."""
    for bonus in (0.0, -1.0):
        assert make_env("planar_reach", reward={"success_bonus": bonus}).config["reward"]["success_bonus"] == bonus


def _planar(mutate):
    import copy

    from nullspace_rl.envs import load_env_config

    cfg = copy.deepcopy(load_env_config("planar_reach"))
    mutate(cfg)
    return cfg


def test_a_start_pose_violating_a_constraint_below_the_rl_task_is_refused():
    """The monitor measures every constraint of the stack: a plane below the RL task that the start
    pose (ee at y = 0.215) violates would end every episode at its first step."""
    low = {"type": "plane", "name": "low_plane", "points": "ee", "normal": [0, -1, 0], "offset": 0.0, "kp": 1.0, "kd": 2.0}
    cfg = _planar(lambda c: c["safety"]["phases"]["C0"]["levels"][-1].append(low))
    with pytest.raises(EnvConfigError, match=r"start_q violates the constraint 'low_plane' "
                                             r"\(safety.phases.C0.levels\[3\]\[1\], row 0\) by 0.2153"):
        make_env("planar_reach", cfg=cfg)


@pytest.mark.parametrize("level, key, value", [(1, "kp", "1.0"), (1, "kd", "2"), (0, "kp", True)])
def test_a_gain_that_is_a_string_or_a_flag_is_refused_by_name(level, key, value):
    cfg = _planar(lambda c: c["safety"]["phases"]["C0"]["levels"][level][0].__setitem__(key, value))
    with pytest.raises(EnvConfigError, match=rf"safety.phases.C0.levels\[{level}\]\[0\] .*{key} must be a positive "
                                             rf"number, got {value!r}"):
        make_env("planar_reach", cfg=cfg)


def test_numpy_and_torch_values_are_taken_as_their_lists():
    """``solve_site_ik(...).q`` (a numpy array) as ``start_q``, a numpy scalar as a number."""
    import numpy as np
    import torch

    for start in (np.array([0.3, -0.8, -1.25]), torch.tensor([0.3, -0.8, -1.25], dtype=torch.float64)):
        env = make_env("planar_reach", start_q=start, control_timestep=np.float64(0.02))
        assert env.config["start_q"] == [0.3, -0.8, -1.25] and env.config["control_timestep"] == 0.02
    with pytest.raises(EnvConfigError, match=r"an override: .*not a supported primitive type"):
        make_env("planar_reach", goal=object())


@pytest.mark.parametrize("override, match", [
    ({"goal": [[-0.2, -0.5]]}, r"goal must be 2 finite numbers, .* got \[\[-0.2, -0.5\]\]"),
    ({"start_q": [[0.3], [-0.8], [-1.3]]}, r"start_q must be 3 finite numbers, got \[\[0.3\], \[-0.8\], \[-1.3\]\]"),
])
def test_a_nested_goal_or_start_pose_is_refused(override, match):
    """Before, they were checked flattened and handed on nested: a goal_error of the wrong shape at
    the first step, a broadcast error at the first reset."""
    with pytest.raises(EnvConfigError, match=match):
        make_env("planar_reach", **override)
