"""The paper's baseline: the same environment and monitor, the projection given the RL task alone."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms._common import TransformConfigError


def baseline_controller(
    robot_or_controller: Robot | HierarchicalController,
    levels: Sequence[Sequence] | None = None,
    dt: float | None = None,
    *,
    regularization: float | None = None,
    solver: str | None = None,
) -> HierarchicalController:
    """A controller whose stack is the RL task alone: no constraint is enforced.

    The command task (``acceleration_command``) is taken from the full stack, so the policy's action
    means the same thing as under the null-space controller; every other task is dropped. The
    resulting ``q̈`` is the least-norm solution of ``S p̈ = a`` (regularised by λ).

    Call as ``baseline_controller(controller)`` with a full :class:`HierarchicalController`, or as
    ``baseline_controller(robot, levels, dt)`` with a stack spec (``conf/stack/*.yaml``'s ``levels``,
    or already built task levels). ``regularization`` and ``solver`` (the QP backend) default to the
    full controller's (5e-5 and ``"piqp"`` for a stack spec), and its ``qp_settings`` are kept.
    """
    if isinstance(robot_or_controller, HierarchicalController):
        full = robot_or_controller
        if levels is not None:
            raise TransformConfigError("baseline_controller(controller) takes no levels")
        robot, dt = full.robot, full.dt if dt is None else dt
        lam = full.qp.regularization if regularization is None else regularization
        solver = full.qp.solver if solver is None else solver
        command = full.command_task
        qp_settings = full.qp_settings
    else:
        robot = robot_or_controller
        if not isinstance(robot, Robot):
            raise TransformConfigError(f"expected a Robot or a HierarchicalController, got {robot!r}")
        if levels is None or dt is None:
            raise TransformConfigError("baseline_controller(robot, levels, dt) needs the stack and dt")
        if isinstance(levels, Mapping):
            levels = levels["levels"]
        built = levels if _is_built(levels) else build_levels(robot, levels, dt)
        full = HierarchicalController(robot, built, dt)
        command = full.command_task
        qp_settings = None
        lam = 5e-5 if regularization is None else regularization
    if command is None:
        raise TransformConfigError("the stack has no acceleration_command task: there is no RL task to keep")
    return HierarchicalController(robot, [[command]], dt, regularization=lam, solver=solver or "piqp",
                                  qp_settings=qp_settings)


def _is_built(levels) -> bool:
    from nullspace_rl.tasks import Task

    return all(isinstance(t, Task) for level in levels for t in level)
