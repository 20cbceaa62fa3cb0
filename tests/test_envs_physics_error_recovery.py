"""A physics error: truncated stays False, the last valid controls are restored, the next step is a
reset, and a non-finite reward in the restored state reads 0."""

from __future__ import annotations

import numpy as np
import torch

from nullspace_rl.envs import ArmEnvBatch, make_env

F64 = torch.float64


def _after_one_step(env, action):
    td = env.reset()
    return env.step_mdp(env.step(td.set("action", action)))


def test_a_physics_error_in_a_batch_element_is_no_truncation():
    """The element with a physics error is done and terminated, not truncated."""
    envs = [make_env("planar_reach") for _ in range(2)]
    batch = ArmEnvBatch(envs)
    td = _after_one_step(batch, torch.zeros(2, 3, dtype=F64))
    envs[1].physics.data.qvel[0] = np.nan
    out = batch.step(td.set("action", torch.zeros(2, 3, dtype=F64)))["next"]
    assert out["physics_error"].flatten().tolist() == [False, True]
    assert out["truncated"].flatten().tolist() == [False, False]


def test_the_controls_of_the_last_valid_state_are_restored():
    """After a physics error the actuators hold the command of the last successful step."""
    env = make_env("planar_reach")
    first = torch.tensor([0.3, -0.2, 0.1], dtype=F64)
    td = _after_one_step(env, first)
    ctrl = env.physics.data.ctrl.copy()
    env.physics.data.qvel[0] = np.nan
    out = env.step(td.set("action", torch.tensor([-0.5, 0.5, -0.5], dtype=F64)))["next"]
    assert out["physics_error"].item()
    np.testing.assert_array_equal(env.physics.data.ctrl, ctrl)


def test_the_step_after_a_physics_error_starts_a_new_episode():
    """Stepped on without a reset, the env starts anew (dm_control's reset): the start
    configuration at rest, reward 0, not done."""
    env = make_env("planar_reach")
    start = torch.tensor(env.config["start_q"], dtype=F64)
    td = _after_one_step(env, torch.full((3,), 0.5, dtype=F64))
    env.physics.data.qvel[0] = np.nan
    td = env.step_mdp(env.step(td.set("action", torch.zeros(3, dtype=F64))))
    out = env.step(td.set("action", torch.full((3,), 0.5, dtype=F64)))["next"]
    torch.testing.assert_close(out["joint_position"], start, atol=0, rtol=0)
    assert out["reward"].item() == 0.0 and not out["done"].item() and not out["physics_error"].item()


def test_a_non_finite_reward_in_the_restored_state_reads_0():
    """The reward returned with a physics error is 0 when the task's reward is not finite."""
    env = make_env("planar_reach")
    td = _after_one_step(env, torch.zeros(3, dtype=F64))
    env.dm_env.task.get_reward = lambda physics: float("nan")
    env.physics.data.qvel[0] = np.nan
    out = env.step(td.set("action", torch.zeros(3, dtype=F64)))["next"]
    assert out["physics_error"].item() and out["reward"].item() == 0.0
