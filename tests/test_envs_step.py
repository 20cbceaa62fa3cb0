"""The three environments under TorchRL: specs, reset, joint velocity tracking, done signalling,
physics errors."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from nullspace_rl.envs import ENV_NAMES, NullspaceDMControlEnv, make_env
from nullspace_rl.robot import Robot

F64 = torch.float64


@pytest.fixture(scope="module", params=ENV_NAMES)
def env(request) -> NullspaceDMControlEnv:
    return make_env(request.param)


def _step(env, action, td=None):
    td = env.reset() if td is None else td
    td = td.clone()
    td["action"] = torch.as_tensor(action, dtype=F64)
    return env.step(td)["next"]


def test_registry_names():
    assert set(ENV_NAMES) == {"planar_reach", "panda_reach", "panda_book"}


def test_check_env_specs(env):
    check_env_specs(env)
    assert env.full_observation_spec["physics_error"].dtype == torch.bool
    for key in ("joint_position", "joint_velocity"):
        assert env.full_observation_spec[key].dtype == F64
        assert env.full_observation_spec[key].shape == (env.robot.dof,)
    goal_key, dim = {"planar_reach": ("goal_error", 2), "panda_reach": ("goal_error", 3),
                     "panda_book": ("corner_error", 8)}[env.name]
    assert env.full_observation_spec[goal_key].shape == (dim,)
    assert env.full_observation_spec[goal_key].dtype == F64


def test_action_spec_is_the_velocity_limits(env):
    spec = env.action_spec
    assert spec.shape == (env.robot.dof,) and spec.dtype == F64
    torch.testing.assert_close(spec.space.high, env.robot.limits.velocity)
    torch.testing.assert_close(spec.space.low, -env.robot.limits.velocity)


def test_reset_gives_start_pose_at_rest(env):
    env.rand_step(env.reset())  # move away first
    td = env.reset()
    start = torch.tensor(env.config["start_q"], dtype=F64)
    torch.testing.assert_close(td["joint_position"], start, atol=0, rtol=0)
    assert torch.all(td["joint_velocity"] == 0)
    assert not td["physics_error"].item()
    q = env.physics.data.qpos[env.robot.qpos_indices]
    np.testing.assert_array_equal(q, start.numpy())


def test_zero_command_keeps_arm_still(env):
    td = env.reset()
    start = td["joint_position"].clone()
    for _ in range(20):
        td = _step(env, torch.zeros(env.robot.dof), td)
    assert td["joint_velocity"].abs().max() < 1e-9
    assert (td["joint_position"] - start).abs().max() < 1e-9


def test_joint_velocity_command_is_tracked(env):
    """Within 2 % after 5 control steps (what the null-space projection relies on)."""
    n = env.robot.dof
    cmd = 0.4 * env.robot.limits.velocity * torch.tensor([(-1.0) ** i for i in range(n)], dtype=F64)
    td = env.reset()
    for _ in range(5):
        td = _step(env, cmd, td)
    rel = (td["joint_velocity"] - cmd).abs() / cmd.abs()
    assert rel.max() < 0.02, rel
    # A new command is tracked as well (from motion, not only from rest).
    cmd2 = -0.5 * cmd
    for _ in range(5):
        td = _step(env, cmd2, td)
    assert ((td["joint_velocity"] - cmd2).abs() / cmd2.abs()).max() < 0.02


def test_command_is_clipped_to_the_velocity_limits(env):
    td = env.reset()
    big = 10.0 * env.robot.limits.velocity
    _step(env, big, td)
    ctrl = env.physics.data.ctrl
    np.testing.assert_allclose(np.sort(ctrl), np.sort(env.robot.limits.velocity.numpy()))


def test_no_truncation_and_no_contacts(env):
    td = env.rollout(15, break_when_any_done=False)
    assert not td["next", "truncated"].any()
    assert not td["next", "physics_error"].any()
    assert env.physics.data.ncon == 0


def test_robot_is_the_simulated_model(env):
    assert isinstance(env.robot, Robot)
    td = env.rollout(5)
    q = td["next", "joint_position"][-1]
    ee = env.robot.state(q).points([env.robot.end_effector]).position[0, 0]
    np.testing.assert_allclose(ee.numpy(), env.physics.named.data.site_xpos["ee"], atol=1e-9)
    assert "phases" in env.safety_config


def test_physics_error_ends_episode_and_run_goes_on(env, caplog):
    td = env.reset()
    td = _step(env, torch.zeros(env.robot.dof), td)
    before = env.physics_error_count
    last_q = td["joint_position"].clone()
    env.physics.data.qvel[env.robot.qvel_indices[0]] = np.nan  # test hook: an unstable state
    with caplog.at_level(logging.WARNING, logger="nullspace_rl.envs.wrapper"):
        out = _step(env, torch.zeros(env.robot.dof), td)
    assert out["physics_error"].item() and out["done"].item() and out["terminated"].item()
    assert not out["truncated"].item()
    assert env.physics_error_count == before + 1
    assert len([r for r in caplog.records if r.name == "nullspace_rl.envs.wrapper"]) == 1
    # The last valid state is returned: finite, where the arm was.
    for key in ("joint_position", "joint_velocity", "reward"):
        assert torch.isfinite(out[key]).all()
    torch.testing.assert_close(out["joint_position"], last_q)
    # The run goes on: reset and step normally.
    td = env.reset()
    assert not td["physics_error"].item()
    torch.testing.assert_close(td["joint_position"], torch.tensor(env.config["start_q"], dtype=F64))
    out = _step(env, torch.zeros(env.robot.dof), td)
    assert not out["physics_error"].item() and not out["done"].item()


def test_physics_error_inside_a_rollout():
    env = make_env("planar_reach")

    def policy(td):
        if td["joint_velocity"].abs().max() > 0.05:  # moving: blow it up
            env.physics.data.qvel[0] = 1e30
        td["action"] = torch.full((3,), 0.5, dtype=F64)
        return td

    td = env.rollout(20, policy=policy, break_when_any_done=False)
    flags = td["next", "physics_error"].flatten()
    assert flags.any() and env.physics_error_count >= 1
    first = int(flags.nonzero()[0])
    assert td["next", "terminated"].flatten()[first] and td["next", "done"].flatten()[first]
    # after the error, the rollout went on from a reset
    assert not td["physics_error"].flatten()[first + 1]
    torch.testing.assert_close(td["joint_position"][first + 1], torch.tensor([0.3, -0.8, -1.3], dtype=F64))
