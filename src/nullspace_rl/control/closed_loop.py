"""Run a :class:`HierarchicalController` in closed loop on MuJoCo physics.

Each control step reads ``q, q̇`` from the simulator, solves the stack for ``q̈`` and commands the
joints' velocity actuators with ``q̇_cmd = q̇ + q̈ · dt`` (the measured velocity integrated over one
control period), then advances the physics by one control period. The task errors are measured from
the simulator's joint state at the start of every control step and once after the last one. A run
stops at unstable physics (MuJoCo's own reset of a state with NaN, Inf or huge values, or a joint
state that is not finite) and says where in its log.

The QP's ``q̈`` is realised only as far as the velocity actuators track their command. The shipped
arms are built for that (velocity actuators of ``kv`` 300 and 1000 that track a command within a
few physics steps; the planar arm moves in the horizontal plane, the Panda's moving bodies are
gravity-compensated, ``gravcomp="1"``). On an arm whose actuators lag, or which gravity drags
against them, the joint state drifts from the QP's prediction and a constraint can be crossed
while every level's slack is 0; the errors measured here are the simulator's, so such a drift
shows in them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
import torch

from nullspace_rl.control.controller import HierarchicalController

_log = logging.getLogger(__name__)

#: MuJoCo's warnings that it reset a simulation that had become unstable.
UNSTABLE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)


def velocity_actuators(model: mujoco.MjModel, robot) -> np.ndarray:
    """Index of the velocity actuator driving each of the robot's joints, in joint order.

    A velocity actuator (MJCF ``<velocity kv=...>``) with gear 1 applies ``kv (ctrl − q̇)``: fixed gain
    ``kv > 0``, affine bias ``(0, 0, −kv)``, no activation dynamics, so ``ctrl`` is the joint velocity
    it tracks. ``ValueError`` names a joint without exactly one joint actuator, whose actuator is of
    another kind (a position servo, a motor), or whose gear is not 1 (it would track ``ctrl / gear``)."""
    joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names]
    out = []
    for name, j in zip(robot.joint_names, joint_ids):
        hits = [
            a for a in range(model.nu)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[a, 0] == j
        ]
        if len(hits) != 1:
            raise ValueError(f"joint {name!r} needs exactly one actuator, found {len(hits)}")
        a = hits[0]
        kv = model.actuator_gainprm[a, 0]
        if not (
            model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
            and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
            and model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
            and kv > 0
            and np.array_equal(model.actuator_biasprm[a, :3], [0.0, 0.0, -kv])
        ):
            raise ValueError(f"the actuator of joint {name!r} is not a velocity actuator (<velocity kv=...>)")
        if model.actuator_gear[a, 0] != 1.0:
            raise ValueError(f"the velocity actuator of joint {name!r} has gear {model.actuator_gear[a, 0]:g}: it "
                             f"tracks ctrl / gear, not the commanded joint velocity; give it gear 1")
        out.append(a)
    return np.asarray(out)


@dataclass
class ClosedLoopLog:
    """What a closed-loop run measured.

    ``max_error[name]`` is the largest error of each task's rows over the run (for a constraint,
    ``> 0`` is a violation by that much); ``partial_failures`` and ``brakes`` count QP failures;
    ``physics_error`` says why and where the run stopped early (None: it did not).
    """

    steps: int = 0
    max_error: dict[str, float] = field(default_factory=dict)
    partial_failures: int = 0
    brakes: int = 0
    physics_error: str | None = None


def run_closed_loop(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    controller: HierarchicalController,
    steps: int,
    control_dt: float,
    command: Callable[[int], np.ndarray] | None = None,
    constraints_only: bool = True,
) -> ClosedLoopLog:
    """Simulate ``steps`` control steps; ``command(step)`` gives the RL task's command at each step.

    The errors recorded are those of the inequality tasks (``constraints_only``) or of all tasks.
    ``model`` must be the one the controller's robot was built from (:meth:`Robot.from_model`), and
    ``control_dt`` the controller's ``dt`` and a whole multiple of the model's timestep
    (``ValueError`` otherwise).
    """
    robot = controller.robot
    if model is not robot.model:  # its qpos/qvel indices and the tasks' frames are that model's
        raise ValueError("model is not the model the controller's robot was built from: its joint indices and "
                         "world frame would be another model's; build the robot with Robot.from_model(model)")
    if abs(control_dt - controller.dt) > 1e-12:  # the rows' one-step velocity bounds assume the controller's dt
        raise ValueError(f"control_dt={control_dt} differs from the controller's dt={controller.dt}: the joint "
                         "velocity rows bound q̇ + q̈·dt for the controller's dt, and the command integrates q̈ over control_dt")
    substeps = round(control_dt / model.opt.timestep)
    if substeps < 1 or abs(substeps * model.opt.timestep - control_dt) > 1e-9:
        raise ValueError(
            f"control_dt={control_dt} must be a whole multiple of the physics timestep {model.opt.timestep}"
        )
    actuators = velocity_actuators(model, robot)
    tasks = [t for t in controller.tasks if not (constraints_only and t.equality)]
    log = ClosedLoopLog(max_error={t.name: -np.inf for t in tasks})
    failures0, brakes0 = controller.partial_failure_count, controller.brake_count
    warned = [data.warning[w].number for w in UNSTABLE_WARNINGS]

    def measure() -> tuple[torch.Tensor, torch.Tensor] | None:
        """The joint state, its errors recorded; None (and ``physics_error`` set) if it is not finite."""
        q = torch.from_numpy(data.qpos[robot.qpos_indices].copy())
        qd = torch.from_numpy(data.qvel[robot.qvel_indices].copy())
        if not (torch.isfinite(q).all() and torch.isfinite(qd).all()):
            log.physics_error = f"the joint state is not finite after {log.steps} control steps"
            return None
        state = controller.state(q, qd)
        for t in tasks:
            e = t.state_error(state)
            if e.numel():
                log.max_error[t.name] = max(log.max_error[t.name], float(e.max()))
        return q, qd

    for step in range(steps):
        joint_state = measure()
        if joint_state is None:
            break
        q, qd = joint_state
        a = None if command is None else torch.as_tensor(command(step), dtype=torch.float64)
        out = controller.solve(q, qd, a)
        data.ctrl[actuators] = qd.numpy() + out.qdd[0].numpy() * control_dt
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        log.steps += 1
        reset = [w.name for w, n in zip(UNSTABLE_WARNINGS, warned) if data.warning[w].number > n]
        if reset:
            log.physics_error = (f"MuJoCo reset the unstable simulation ({', '.join(reset)}) in control step "
                                 f"{step} (counted from 0)")
            break
    else:
        if steps > 0:
            measure()  # the state the last command led to
    if log.physics_error is not None:
        _log.warning("closed loop stopped: %s", log.physics_error)
    log.partial_failures = controller.partial_failure_count - failures0
    log.brakes = controller.brake_count - brakes0
    return log
