"""A prioritized stack of tasks solved by the hierarchical QP at every control step.

:class:`HierarchicalController` turns ``(q, q̇)`` (and the RL task's command) into ``q̈``;
:func:`build_levels` builds its stack from plain configuration; :func:`run_closed_loop` runs it on
MuJoCo physics with velocity-controlled joints.
"""

from nullspace_rl.control.closed_loop import ClosedLoopLog, run_closed_loop, velocity_actuators
from nullspace_rl.control.controller import QP_SETTINGS, ControllerConfigError, ControlOutput, HierarchicalController
from nullspace_rl.control.spec import TASK_TYPES, StackSpecError, build_levels, build_task, resolve_points

__all__ = [
    "ClosedLoopLog",
    "ControlOutput",
    "ControllerConfigError",
    "HierarchicalController",
    "QP_SETTINGS",
    "StackSpecError",
    "TASK_TYPES",
    "build_levels",
    "build_task",
    "resolve_points",
    "run_closed_loop",
    "velocity_actuators",
]
