"""Keep points on one side of a plane."""

from __future__ import annotations

import torch

from .base import Checked
from .geometry import LinearPointTask, PointSet, as_scalar, as_unit_vector


class PlaneConstraint(LinearPointTask):
    r"""Inequality: keep every point ``p`` in the half-space ``n·p ≥ d``.

    ``n`` (normalised at construction) points into the allowed side; ``d`` is the plane's offset
    along it (the plane is ``{x : n·x = d}``). One row per point, in the order the points are given:

    - ``e = d − n·p`` (metres; ``e ≤ 0`` safe, ``e > 0`` is the depth on the wrong side);
    - ``J_e = −nᵀ J_p``;  ``J̇_e q̇ = −n·(J̇_p q̇)`` (a plane has no curvature);
    - rows ``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇``, meaning ``ë ≤ ë*``.

    Args:
        points: a :class:`~nullspace_rl.robot.types.PointRef` or a sequence of them.
        normal: ``(3,)``, non-zero.
        offset: ``d`` in metres.
        kp, kd: positive gains of ``ë* = −Kp e − Kd ė``.
    """

    equality = False

    normal = Checked(as_unit_vector, 3)
    offset = Checked(as_scalar)

    def __init__(self, points, normal, offset: float, *, kp: float = 1.0, kd: float = 2.0, name: str = "plane"):
        super().__init__(name, kp, kd)
        self.points = PointSet(points)
        self.normal = normal
        self.offset = offset
        self._map = None  # (normal, offset, M, c), see linear_map

    @property
    def dim(self) -> int:
        return len(self.points)

    def linear_map(self) -> tuple[torch.Tensor, float]:
        """``M = −nᵀ`` ``(1, 3)``, ``c = d``: ``e = −n·p + d``."""
        m = self._map
        if m is None or m[0] is not self.normal or m[1] != self.offset:
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                m = self._map = (self.normal, self.offset, -self.normal[None, :], self.offset)
        return m[2], m[3]
