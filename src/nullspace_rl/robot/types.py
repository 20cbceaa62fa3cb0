"""Record types returned by :class:`nullspace_rl.robot.Robot` kinematics.

All tensors are float64 and batched: ``B`` is the batch size, ``K`` the number of points asked for,
``n`` the number of joints. Everything is expressed in the world frame of the MJCF model.
"""

from __future__ import annotations

from typing import NamedTuple

import torch


class JointLimits(NamedTuple):
    """Joint limits, each a float64 tensor of shape ``(n,)``.

    ``velocity`` and ``acceleration`` are symmetric bounds: ``|q̇| ≤ velocity``, ``|q̈| ≤ acceleration``.
    """

    position_lower: torch.Tensor
    position_upper: torch.Tensor
    velocity: torch.Tensor
    acceleration: torch.Tensor

    def joints_outside(self, q) -> list[int]:
        """Indices of the joints whose position in ``q`` ``(n,)`` lies outside
        ``[position_lower, position_upper]`` (the bounds themselves are inside; NaN is outside);
        ``ValueError`` for a ``q`` of another shape."""
        q = torch.as_tensor(q, dtype=self.position_lower.dtype)
        if q.shape != self.position_lower.shape:
            raise ValueError(f"q must have shape {tuple(self.position_lower.shape)}, got {tuple(q.shape)}")
        inside = (self.position_lower <= q) & (q <= self.position_upper)
        return torch.nonzero(~inside).flatten().tolist()


class PointRef(NamedTuple):
    """A point rigidly attached to a link: ``offset`` (shape ``(3,)``) is given in the link's frame."""

    link: str
    offset: torch.Tensor


class PointKinematics(NamedTuple):
    """Kinematics of ``K`` points fixed to links, at joint state ``(q, q̇)``.

    - ``position``: ``p``, shape ``(B, K, 3)``.
    - ``velocity``: ``ṗ = J q̇``, shape ``(B, K, 3)``.
    - ``jacobian``: ``J = ∂p/∂q``, shape ``(B, K, 3, n)``.
    - ``bias_acceleration``: ``J̇ q̇``, the acceleration of ``p`` when ``q̈ = 0``, shape ``(B, K, 3)``;
      so that ``p̈ = J q̈ + J̇ q̇``.
    """

    position: torch.Tensor
    velocity: torch.Tensor
    jacobian: torch.Tensor
    bias_acceleration: torch.Tensor


class FrameKinematics(NamedTuple):
    """Orientation kinematics of one link frame.

    - ``rotation``: ``R`` (columns are the link's axes in world), shape ``(B, 3, 3)``.
    - ``angular_velocity``: ``ω = J_ω q̇``, shape ``(B, 3)``.
    - ``angular_jacobian``: ``J_ω``, shape ``(B, 3, n)``.
    - ``angular_bias_acceleration``: ``J̇_ω q̇``, shape ``(B, 3)``; ``ω̇ = J_ω q̈ + J̇_ω q̇``.
    """

    rotation: torch.Tensor
    angular_velocity: torch.Tensor
    angular_jacobian: torch.Tensor
    angular_bias_acceleration: torch.Tensor
