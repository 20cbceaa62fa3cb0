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
