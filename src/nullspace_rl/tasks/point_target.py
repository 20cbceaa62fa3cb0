"""Move points to target positions (equality)."""

from __future__ import annotations

import torch

from .base import Checked, TaskConfigError
from .geometry import OnPoints, PointSet, Quantity, QuantityTask, as_axes, as_tensor


class PointTarget(OnPoints, QuantityTask):
    r"""Equality: drive each point ``p_k`` to its goal ``g_k`` along selected world axes.

    ``e = S (p − g)`` with ``S`` the ``(d, 3)`` selection matrix ``axes`` (default ``I₃``; rows used
    as given, not normalised), ``J_e = S J_p``, ``J̇_e q̇ = S J̇_p q̇``. ``d`` rows per point, stacked
    point by point. Rows ``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇`` mean ``ë = ë*``.

    Args:
        point: a :class:`~nullspace_rl.robot.types.PointRef` or a sequence of ``K`` of them.
        target: ``(3,)`` (shared by all points) or ``(K, 3)``, world frame; see :meth:`set_target`.
        kp, kd: positive gains.
        axes: ``(d, 3)`` row vectors, e.g. ``[[0, 1, 0], [0, 0, 1]]`` to ignore x.
    """

    equality = True

    axes = Checked(as_axes)

    def __init__(self, point, target, *, kp: float = 1.0, kd: float = 2.0, axes=None, name: str = "point_target"):
        super().__init__(name, kp, kd)
        self.points = PointSet(point, "point")
        self.axes = torch.eye(3, dtype=torch.float64) if axes is None else axes
        self.set_target(target)

    def set_target(self, target) -> None:
        """Replace the goal: ``(3,)`` or ``(K, 3)``; assigning ``target`` does the same."""
        g = as_tensor("target", target)
        k = len(self.points)
        if g.shape == (3,):
            g = g.expand(k, 3).clone()
        if g.shape != (k, 3):
            raise TaskConfigError(f"target must have shape (3,) or ({k}, 3), got shape {tuple(g.shape)}")
        self._target = g

    @property
    def target(self) -> torch.Tensor:
        """The goals, ``(K, 3)``, world frame."""
        return self._target

    @target.setter
    def target(self, value) -> None:
        self.set_target(value)

    @property
    def dim(self) -> int:
        return len(self.points) * self.axes.shape[0]

    def quantity(self, state) -> Quantity:
        if self.target.shape[0] != len(self.points):  # the points were assigned anew since
            raise TaskConfigError(f"{self.name}: target holds {self.target.shape[0]} goals for {len(self.points)} "
                                  "points; assign a target for the new points")
        p = self.points.quantity(state)
        offset = -(self.target @ self.axes.T).to(p.data)  # (K, d)
        return p.linear(self.axes, offset)
