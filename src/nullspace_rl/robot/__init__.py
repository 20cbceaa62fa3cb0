"""MJCF robot models and their batched kinematics.

>>> from nullspace_rl.robot import load_robot
>>> robot = load_robot("panda", limits="controller")
>>> state = robot.state(q, qd)                      # (B, n) float64
>>> ee = state.points([robot.end_effector])         # PointKinematics, (B, 1, ...)
>>> pts = robot.point_set(["hand", "link7"], offsets)  # validated once; state.points(pts) every step
>>> union = robot.point_union([pts, other])         # several sets, one kinematics call:
>>> state.prefetch(union); state.point_data(pts)    # (B, K, 3, n + 3) [J | p | ṗ | J̇q̇], a slice

- :class:`Robot`: serial chain from the world body to an end effector of an MJCF model or scene.
- :class:`KinematicState`: positions, velocities, Jacobians and ``J̇ q̇`` of points/frames at ``(q, q̇)``.
- :mod:`nullspace_rl.robot.mjcf_chain`: pytorch-kinematics chains built from a compiled ``MjModel``.
- Shipped assets (``robot/assets``): ``planar3`` (3-DOF planar arm), ``panda`` (Franka Panda).
"""

from nullspace_rl.robot.errors import RobotModelError
from nullspace_rl.robot.kinematics import KinematicState, PointSet, PointUnion
from nullspace_rl.robot.model import ASSETS, Robot, asset_path, load_robot
from nullspace_rl.robot.types import FrameKinematics, JointLimits, PointKinematics, PointRef

__all__ = [
    "ASSETS",
    "FrameKinematics",
    "JointLimits",
    "KinematicState",
    "PointKinematics",
    "PointRef",
    "PointSet",
    "PointUnion",
    "Robot",
    "RobotModelError",
    "asset_path",
    "load_robot",
]
