"""Acceleration-level QP rows of safety constraints and motion tasks (paper eq. 1–6).

Every task maps the joint state to :class:`Rows` ``(A, b, equality)`` with ``A = J_e`` and
``b = ë* − J̇_e q̇``; inequality rows ``A q̈ ≤ b`` mean ``ë ≤ ë*`` and their safe set is ``e ≤ 0``.

Constraints (inequality): :class:`JointLimits`, :class:`PlaneConstraint`, :class:`CylinderConstraint`,
:class:`BoxConstraint`, :class:`SphereConstraint`, :class:`SelfCollisionConstraint`.
Motion tasks (equality): :class:`PointTarget`, :class:`AccelerationCommand` (the RL task),
:class:`Posture`, :class:`AxisAlignment`.
"""

from .acceleration_command import AccelerationCommand
from .axis_alignment import AxisAlignment
from .base import CommandError, PDTask, Rows, Task, TaskConfigError, TaskKinematics, check_gain
from .box import BoxConstraint
from .cylinder import CylinderConstraint
from .geometry import Quantity
from .joint_limits import ROW_KINDS, JointLimitConstraint, JointLimits
from .plane import PlaneConstraint
from .point_target import PointTarget
from .posture import Posture
from .sphere import LinkSphere, SelfCollisionConstraint, SphereConstraint, spheres_along

__all__ = [
    "AccelerationCommand",
    "AxisAlignment",
    "BoxConstraint",
    "CommandError",
    "CylinderConstraint",
    "JointLimitConstraint",
    "JointLimits",
    "LinkSphere",
    "PDTask",
    "PlaneConstraint",
    "PointTarget",
    "Posture",
    "Quantity",
    "ROW_KINDS",
    "Rows",
    "SelfCollisionConstraint",
    "SphereConstraint",
    "Task",
    "TaskConfigError",
    "TaskKinematics",
    "check_gain",
    "spheres_along",
]
