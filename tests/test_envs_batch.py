"""ArmEnvBatch: several arm envs as one TorchRL env; each element steps as its env alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from nullspace_rl.envs import ArmEnvBatch, EnvConfigError, make_env

F64 = torch.float64
KEYS = ("joint_position", "joint_velocity", "goal_error", "success", "physics_error", "reward", "done",
        "terminated", "truncated")


def _commands(steps, batch, dof, seed=0):
    return torch.rand(steps, batch, dof, generator=torch.Generator().manual_seed(seed), dtype=F64) * 2 - 1


def test_each_element_steps_as_its_env_alone_and_the_specs_hold():
    batch = ArmEnvBatch([make_env("planar_reach") for _ in range(3)])
    assert batch.batch_size == (3,) and batch.action_spec.shape == (3, 3)
    check_env_specs(batch)
    commands = _commands(8, 3, 3)
    td = batch.reset()
    outputs = []
    for a in commands:
        td = batch.step(td.set("action", a))
        outputs.append(td["next"])
        td = batch.step_mdp(td)
    for i in range(3):
        single = make_env("planar_reach")
        one = single.reset()
        for a, out in zip(commands, outputs):
            one = single.step(one.set("action", a[i]))
            for key in KEYS:
                assert torch.equal(one["next", key], out[key][i]), key
            one = single.step_mdp(one)
    batch.close()
    assert all(env.is_closed for env in batch.envs)


def test_a_partial_step_and_a_partial_reset_leave_the_other_elements_as_they_were():
    batch = ArmEnvBatch([make_env("planar_reach") for _ in range(3)])
    td = batch.step(batch.reset().set("action", torch.full((3, 3), 0.5, dtype=F64)))
    first = td["next"].clone()
    td = batch.step_mdp(td).set("action", torch.full((3, 3), -0.5, dtype=F64))
    nxt = batch.step(td.set("_step", torch.tensor([True, False, True])))["next"]
    for key in KEYS:  # element 1 was not stepped: it keeps the entries of its last step
        assert torch.equal(nxt[key][1], first[key][1]), key
    assert not torch.equal(nxt["joint_position"][0], first["joint_position"][0])
    assert not torch.equal(nxt["joint_position"][2], first["joint_position"][2])
    start = torch.tensor(make_env("planar_reach").config["start_q"], dtype=F64)
    reset = batch.reset(nxt.clone().set("_reset", torch.tensor([[False], [True], [False]])))
    torch.testing.assert_close(reset["joint_position"][1], start, atol=0, rtol=0)
    assert torch.equal(reset["joint_position"][0], nxt["joint_position"][0])
    assert torch.equal(reset["joint_position"][2], nxt["joint_position"][2])
    assert not reset["done"].any()


def test_a_physics_error_ends_its_own_element_only():
    envs = [make_env("planar_reach") for _ in range(2)]
    batch = ArmEnvBatch(envs)
    td = batch.reset()
    td = batch.step_mdp(batch.step(td.set("action", torch.zeros(2, 3, dtype=F64))))
    last_q = td["joint_position"][1].clone()
    envs[1].physics.data.qvel[0] = np.nan  # test hook: an unstable state in element 1
    out = batch.step(td.set("action", torch.zeros(2, 3, dtype=F64)))["next"]
    assert out["physics_error"].flatten().tolist() == [False, True]
    assert out["done"].flatten().tolist() == [False, True] and out["terminated"].flatten().tolist() == [False, True]
    assert torch.isfinite(out["joint_velocity"]).all()
    torch.testing.assert_close(out["joint_position"][1], last_q)  # the last valid state
    assert batch.physics_error_count == 1 and envs[0].physics_error_count == 0
    # Stepped on without a reset, the element starts anew as its env alone does: reward 0, not done.
    single = make_env("planar_reach")
    one = single.step(single.reset().set("action", torch.zeros(3, dtype=F64)))["next"]
    single.physics.data.qvel[0] = np.nan
    one = single.step(one.set("action", torch.zeros(3, dtype=F64)))["next"]
    one = single.step(one.set("action", torch.zeros(3, dtype=F64)))["next"]
    again = batch.step(out.set("action", torch.zeros(2, 3, dtype=F64)))["next"]
    for key in KEYS:
        assert torch.equal(again[key][1], one[key]), key


def test_envs_that_cannot_be_batched_are_refused_by_index():
    with pytest.raises(EnvConfigError, match="at least one env"):
        ArmEnvBatch([])
    with pytest.raises(EnvConfigError, match="env 1 has other observation or action specs"):
        ArmEnvBatch([make_env("planar_reach"), make_env("panda_reach")])
    with pytest.raises(EnvConfigError, match="env 0 is .*not an unbatched NullspaceDMControlEnv"):
        ArmEnvBatch([object()])
    with pytest.raises(EnvConfigError, match="env 1 has frame_skip=3"):
        ArmEnvBatch([make_env("planar_reach"), make_env("planar_reach", env_kwargs={"frame_skip": 3})])
    # the batch reports env 0's configuration, and a safety layer is built on it
    with pytest.raises(EnvConfigError, match="env 1's config differs from env 0's at control_timestep"):
        ArmEnvBatch([make_env("planar_reach"), make_env("planar_reach", control_timestep=0.02)])
    one = make_env("planar_reach")
    with pytest.raises(EnvConfigError, match=r"envs \[1, 2\] repeat an earlier env object"):
        ArmEnvBatch([one] * 3)


def test_a_batch_refuses_an_action_not_finite_before_any_element_steps():
    batch = ArmEnvBatch([make_env("planar_reach") for _ in range(3)])
    td = batch.reset()
    action = torch.ones(3, 3, dtype=F64)
    action[2, 1] = float("nan")
    with pytest.raises(ValueError, match=r"action: the joint velocity command must be finite; elements \[2\]"):
        batch.step(td.set("action", action))
    assert [env.physics.data.time for env in batch.envs] == [0.0, 0.0, 0.0]
    td["_step"] = torch.tensor([True, True, False])  # the element left out of the step is not checked
    batch.step(td)
    assert [env.physics.data.time for env in batch.envs] == pytest.approx([0.01, 0.01, 0.0])


def test_an_action_of_another_shape_or_not_finite_is_refused_by_name():
    """The base env's action is the joint velocity command: NaN would reach MuJoCo as a physics
    error (counted as unstable physics), a shorter action would be broadcast over the joints."""
    env = make_env("panda_reach")
    td = env.reset()
    for action, match in ((torch.full((7,), float("nan"), dtype=torch.float64), "must be finite"),
                          (torch.tensor([0.5, float("inf"), 0, 0, 0, 0, 0], dtype=torch.float64), "must be finite"),
                          (torch.zeros(6, dtype=torch.float64), r"must have shape \(7,\).*got \(6,\)")):
        with pytest.raises(ValueError, match=f"action: the joint velocity command {match}"):
            env.step(td.clone().set("action", action))
    assert env.physics_error_count == 0


def test_seeding_chains_through_the_envs_as_a_serial_env_does():
    import functools

    from torchrl.envs import SerialEnv

    batch = ArmEnvBatch([make_env("planar_reach") for _ in range(3)])
    serial = SerialEnv(3, functools.partial(make_env, "planar_reach"))
    assert batch.set_seed(7) == serial.set_seed(7)
    serial.close()


def test_a_partial_reset_resets_its_elements_only():
    env = ArmEnvBatch([make_env("planar_reach") for _ in range(2)])
    td = env.reset()
    start = td["joint_position"].clone()
    td["action"] = 0.5 * env.robot.limits.velocity.to(torch.float64).expand(2, -1)
    moved = env.step(td)["next"]["joint_position"].clone()
    assert not torch.allclose(moved, start)
    out = env._reset(td.empty().set("_reset", torch.tensor([[True], [False]])))
    torch.testing.assert_close(out["joint_position"][0], start[0])
    torch.testing.assert_close(out["joint_position"][1], moved[1])
    np.testing.assert_array_equal(env.envs[1].physics.data.qpos[: env.robot.dof], moved[1].numpy())


def test_an_element_that_is_truncated_is_done():
    env = ArmEnvBatch([make_env("planar_reach") for _ in range(2)])
    td = env.reset()
    td["action"] = torch.zeros(2, env.robot.dof, dtype=torch.float64)
    second, step_arrays = env.envs[1], env.envs[1].step_arrays

    def truncated(action):  # as at a time limit: not terminated, truncated
        out = step_arrays(action)
        return (out[0], out[1], False, True, out[4])

    second.step_arrays = truncated
    out = env.step(td)["next"]
    assert out["truncated"].flatten().tolist() == [False, True] and out["terminated"].flatten().tolist() == [False, False]
    assert out["done"].flatten().tolist() == [False, True]
