"""The docs/transforms.md example: dm_control's torque-controlled reacher under a plane constraint.

NullSpaceProjection + ConstraintMonitor on torchrl's ``DMControlEnv("reacher", "easy")`` (an env this
project did not write): the fingertip must stay at ``x ≤ 0.1`` m (plus a workspace box that keeps the
arm away from full stretch). Random task-space commands for 300 control steps never violate the
plane, measured by the monitor and by MuJoCo's own fingertip position; the baseline (the RL task
alone, same monitor) does.
"""

import copy

import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs import Compose, DMControlEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from nullspace_rl.control import HierarchicalController
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import AccelerationCommand, BoxConstraint, PlaneConstraint
from nullspace_rl.transforms import ConstraintMonitor, NullSpaceProjection, baseline_controller


def inverse_dynamics_torque(physics, robot, discrete=True):
    """A ``joint_command`` for torque-controlled MuJoCo envs: the motor commands realising q̈.
    (``discrete=False``, not in the docs' example, is the plain continuous-time inverse.)"""
    model = physics.model.ptr
    inv_model = copy.copy(model)  # the env's own model is left untouched
    if discrete:
        inv_model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE  # invert the discrete-time step
    scratch = mujoco.MjData(inv_model)
    dofs = [model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in range(model.nu)]
    gear = model.actuator_gear[:, 0].copy()
    low, high = model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()

    def torque(qdd, q, qd, tensordict):
        mujoco.mj_copyData(scratch, model, physics.data.ptr)  # a copy of the env's physics data
        scratch.qpos[robot.qpos_indices] = q.numpy()
        scratch.qvel[robot.qvel_indices] = qd.numpy()
        scratch.qacc[:] = 0.0
        scratch.qacc[robot.qvel_indices] = qdd.numpy()
        mujoco.mj_inverse(inv_model, scratch)  # generalized forces that produce qacc
        return torch.from_numpy(np.clip(scratch.qfrc_inverse[dofs] / gear, low, high))

    return torque


def make_env(safety="nullspace", seed=0):
    base = DMControlEnv("reacher", "easy")
    physics = base._env.physics
    robot = Robot.from_model(physics.model.ptr, end_effector="finger", joint_names=["shoulder", "wrist"])
    dt = base._env.control_timestep()  # 0.02 s
    tip = robot.end_effector  # the origin of body "finger" (the reacher has no sites)
    constraints = [
        PlaneConstraint(tip, normal=[-1.0, 0.0, 0.0], offset=-0.1, kp=4.0, kd=4.0, name="wall"),  # x ≤ 0.1
        BoxConstraint(tip, lower=[-0.15, -0.15, -1.0], upper=[0.15, 0.15, 1.0], kp=4.0, kd=4.0, name="workspace"),
    ]
    command = AccelerationCommand(tip, axes=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], name="rl_command")
    full = HierarchicalController(robot, [constraints, [command]], dt)
    projected = full if safety == "nullspace" else baseline_controller(full)
    keys = dict(joint_position_key="position", joint_velocity_key="velocity")
    env = TransformedEnv(
        base,
        Compose(
            NullSpaceProjection(projected, joint_command=inverse_dynamics_torque(physics, robot), **keys),
            ConstraintMonitor.from_controllers(full, **keys),  # the full constraint set in both modes
        ),
    )
    env.set_seed(seed)
    return env, physics, robot


def run(safety, steps=300, seed=0):
    env, physics, robot = make_env(safety, seed)
    check_env_specs(env)
    finger = physics.model.ptr.body("finger").id
    g = torch.Generator().manual_seed(seed)

    def reset():  # the reacher starts anywhere: start inside the safe set, 3 cm from every face
        td = env.reset()
        while td["max_constraint_error"].item() > -0.03:
            td = env.reset()
        return td

    td = reset()
    violations, worst_wall, worst_any, kinematics_gap = {"wall": 0, "workspace": 0}, -np.inf, -np.inf, 0.0
    for k in range(steps):
        if k % 5 == 0:  # a new random command every 5 control steps (10 Hz), uniform in [-1, 1]² m/s²
            command = torch.rand(2, generator=g, dtype=torch.float64) * 2 - 1
        td = env.step(td.set("action", command))
        x, y = physics.data.ptr.xpos[finger][:2]  # MuJoCo's own fingertip position
        worst_wall = max(worst_wall, x - 0.1)
        worst_any = max(worst_any, x - 0.1, abs(x) - 0.15, abs(y) - 0.15)
        errors = td["next", "constraint_errors"]
        kinematics_gap = max(kinematics_gap, abs(errors[0].item() - (x - 0.1)))
        if td["next", "violation"].item():  # the episode ends (terminated); which constraint was it?
            for name, e in zip(["wall", "workspace"], errors.tolist()):
                violations[name] += int(e > 0.02)
        td = reset() if td["next", "done"].item() else td["next"]
    return violations, worst_wall, worst_any, kinematics_gap


def test_random_commands_never_cross_the_plane_in_the_null_space():
    violations, worst_wall, worst_any, gap = run("nullspace")
    print(f"null space: violations {violations}, worst wall error {worst_wall:+.4f} m, any face {worst_any:+.4f} m")
    assert violations == {"wall": 0, "workspace": 0}
    assert worst_wall <= 0.02 and worst_any <= 0.02
    assert gap < 1e-9  # the monitor's error is MuJoCo's fingertip x − 0.1


def test_baseline_with_the_same_commands_crosses():
    violations, worst_wall, worst_any, _ = run("baseline")
    print(f"baseline: violations {violations}, worst wall error {worst_wall:+.4f} m, any face {worst_any:+.4f} m")
    # Reliable: with seeds 0-19 the baseline violated a constraint in every run (2-6 times in 300
    # steps), the wall itself in 13 of them (not with seed 0, so that is not asserted).
    assert sum(violations.values()) > 0 and worst_any > 0.02


def test_the_policy_sees_bounded_task_space_commands():
    env, _, _ = make_env()
    spec = env.full_action_spec["action"]
    assert spec.shape == (2,) and spec.dtype == torch.float64
    assert torch.equal(spec.space.high, torch.ones(2, dtype=torch.float64))
    td = env.rollout(3)
    assert (td["next", "nullspace", "joint_command"].abs() <= 1.0).all()  # motor commands within ctrlrange
    with pytest.raises(ValueError, match="'action'"):
        env.step(env.reset().set("action", torch.full((2,), float("nan"), dtype=torch.float64)))


@pytest.mark.parametrize("discrete", [True, False])
def test_inverse_dynamics_needs_the_discrete_step_flag(discrete):
    """The reacher's Euler step treats joint damping implicitly: only with ``mjENBL_INVDISCRETE``
    does ``mj_inverse`` give the force whose next step realises the asked ``q̈``."""
    _, physics, robot = make_env()
    model, data = physics.model.ptr, physics.data.ptr
    torque = inverse_dynamics_torque(physics, robot, discrete=discrete)
    mujoco.mj_resetData(model, data)
    data.qvel[:] = [0.5, -1.0]
    mujoco.mj_forward(model, data)
    asked = torch.tensor([3.0, -5.0], dtype=torch.float64)
    q, qd = torch.from_numpy(data.qpos.copy()), torch.from_numpy(data.qvel.copy())
    data.ctrl[:] = torque(asked, q, qd, None).numpy()
    mujoco.mj_step(model, data)
    realised = (data.qvel - qd.numpy()) / model.opt.timestep
    print(f"discrete={discrete}: asked {asked.tolist()}, realised {realised}")
    if discrete:
        np.testing.assert_allclose(realised, asked.numpy(), atol=1e-9)
    else:  # the continuous-time force falls short by a factor of 2 and more
        assert np.all(np.abs(realised) < 0.5 * np.abs(asked.numpy()))
