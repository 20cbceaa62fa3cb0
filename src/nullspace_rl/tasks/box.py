"""Keep points inside an axis-aligned box."""

from __future__ import annotations

import torch

from .base import TaskConfigError
from .geometry import LinearPointTask, PointSet, as_vector

_AXES = "xyz"


class BoxConstraint(LinearPointTask):
    r"""Inequality: keep every point ``p`` inside the world-aligned cuboid ``lower ≤ p ≤ upper``.

    Six rows per point, stacked point by point; for each point, in this order:

    - rows 0–2: ``e = lower − p`` (x, y, z), ``J_e = −J_p``, ``J̇_e q̇ = −J̇_p q̇``;
    - rows 3–5: ``e = p − upper`` (x, y, z), ``J_e = J_p``,  ``J̇_e q̇ = J̇_p q̇``.

    ``e ≤ 0`` safe; ``e > 0`` is how far (metres) the point is outside that face's plane. Rows
    ``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇`` mean ``ë ≤ ë*``.

    Args:
        points: a :class:`~nullspace_rl.robot.types.PointRef` or a sequence of them.
        lower, upper: ``(3,)`` corners with ``lower < upper`` on every axis.
        kp, kd: positive gains.
    """

    equality = False

    def __init__(self, points, lower, upper, *, kp: float = 1.0, kd: float = 2.0, name: str = "box"):
        super().__init__(name, kp, kd)
        self.points = PointSet(points)
        self.lower = lower
        self.upper = upper
        _check_corners(self.lower, self.upper)
        self._map = None  # (lower, upper, M, c), see linear_map

    @property
    def lower(self) -> torch.Tensor:
        """``(3,)``: the lower corner (assigned later: checked below :attr:`upper` at the next rows,
        so that the two corners can be assigned one after the other)."""
        return self._lower

    @lower.setter
    def lower(self, value) -> None:
        self._lower = as_vector("lower", value, 3)

    @property
    def upper(self) -> torch.Tensor:
        """``(3,)``: the upper corner (assigned later: checked above :attr:`lower` at the next rows)."""
        return self._upper

    @upper.setter
    def upper(self, value) -> None:
        self._upper = as_vector("upper", value, 3)

    @property
    def dim(self) -> int:
        return 6 * len(self.points)

    @property
    def row_labels(self) -> list[str]:
        """``"<link>[k] lower x"`` … ``"<link>[k] upper z"``, one per row: the task's point ``k``, on ``link``."""
        return [
            f"{link}[{k}] {side} {ax}"
            for k, link in enumerate(self.points.links)
            for side in ("lower", "upper")
            for ax in _AXES
        ]

    def linear_map(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``M = [−I; I]`` ``(6, 3)``, ``c = [lower; −upper]``."""
        m = self._map
        if m is None or m[0] is not self.lower or m[1] is not self.upper:
            _check_corners(self.lower, self.upper)
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                eye = torch.eye(3, dtype=torch.float64)
                m = self._map = (self.lower, self.upper, torch.cat([-eye, eye]), torch.cat([self.lower, -self.upper]))
        return m[2], m[3]


def _check_corners(lower: torch.Tensor, upper: torch.Tensor) -> None:
    """TaskConfigError unless ``lower < upper`` on every axis."""
    bad = [_AXES[i] for i in range(3) if not lower[i] < upper[i]]
    if bad:
        raise TaskConfigError(f"lower must be < upper on every axis; not on {', '.join(bad)} "
                              f"(lower={lower.tolist()}, upper={upper.tolist()})")
