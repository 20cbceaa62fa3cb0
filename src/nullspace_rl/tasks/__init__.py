"""Acceleration-level QP rows of safety constraints and motion tasks (paper eq. 1–6).

Every task maps the joint state to :class:`Rows` ``(A, b, equality)`` with ``A = J_e`` and
``b = ë* − J̇_e q̇``; inequality rows ``A q̈ ≤ b`` mean ``ë ≤ ë*`` and their safe set is ``e ≤ 0``.

Constraints (inequality): :class:`JointLimits`, :class:`PlaneConstraint`, :class:`CylinderConstraint`,
:class:`BoxConstraint`, :class:`SphereConstraint`, :class:`SelfCollisionConstraint`.
Motion tasks (equality): :class:`PointTarget`, :class:`AccelerationCommand` (the RL task),
:class:`Posture`, :class:`AxisAlignment`.

:class:`TaskStack` evaluates the rows of several tasks at one state with fewer tensor operations.
"""

from .acceleration_command import AccelerationCommand
from .axis_alignment import AxisAlignment
from .base import CommandError, PDTask, Rows, Task, TaskConfigError, TaskKinematics, check_positive
from .box import BoxConstraint
from .cylinder import CylinderConstraint
from .geometry import LinearPointTask, Quantity, QuantityTask
from .joint_limits import ROW_KINDS, JointLimitConstraint, JointLimits
from .plane import PlaneConstraint
from .point_target import PointTarget
from .posture import Posture
from .sphere import LinkSphere, SelfCollisionConstraint, SphereConstraint, spheres_along
from .stack import TaskStack

__all__ = [
    "AccelerationCommand",
    "AxisAlignment",
    "BoxConstraint",
    "CommandError",
    "CylinderConstraint",
    "JointLimitConstraint",
    "JointLimits",
    "LinearPointTask",
    "LinkSphere",
    "PDTask",
    "PlaneConstraint",
    "PointTarget",
    "Posture",
    "Quantity",
    "QuantityTask",
    "ROW_KINDS",
    "Rows",
    "SelfCollisionConstraint",
    "SphereConstraint",
    "Task",
    "TaskConfigError",
    "TaskKinematics",
    "TaskStack",
    "check_positive",
    "spheres_along",
]
