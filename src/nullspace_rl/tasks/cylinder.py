"""Keep points outside a cylinder (infinite, or finite with flat caps)."""

from __future__ import annotations

import torch

from .base import Checked, check_positive
from .geometry import DistancePointTask, PointSet, Quantity, as_unit_vector, as_vector, cat, where


class CylinderConstraint(DistancePointTask):
    r"""Inequality: keep every point ``p`` outside a solid cylinder.

    The cylinder has axis ``a`` (normalised) through ``c`` and radius ``r``. With ``w = p − c``, the
    axial coordinate ``z = a·w`` and the radial vector ``w⊥ = (I − a aᵀ) w`` of length ``ρ``:

    **Infinite** (``height=None``): ``e = r − ρ``, ``J_e = −ûᵀ P⊥ J_p`` with ``û = w⊥/ρ`` and
    ``J̇_e q̇ = −(û·P⊥ J̇_p q̇ + (‖ẇ⊥‖² − (û·ẇ⊥)²)/ρ)`` (curvature of the distance to a line).

    **Finite** (``height=h``): the solid is ``ρ ≤ r, 0 ≤ z ≤ h``, i.e. ``c`` is the centre of the
    base disc and the cylinder extends ``h`` along ``+a``. ``e`` is minus the signed distance to the
    solid, with exact ``J_e`` and ``J̇_e q̇`` in each region (:meth:`region`):

    ========== =================== ===================================================
    region     where               e
    ========== =================== ===================================================
    SIDE       ρ > r, 0 ≤ z ≤ h    ``r − ρ`` (as the infinite cylinder)
    TOP        ρ ≤ r, z > h        ``h − z`` (plane of the top cap, no curvature)
    BOTTOM     ρ ≤ r, z < 0        ``z``
    TOP_RIM    ρ > r, z > h        ``−‖(ρ − r, z − h)‖`` (distance to the top rim circle)
    BOTTOM_RIM ρ > r, z < 0        ``−‖(ρ − r, z)‖``
    INSIDE     ρ ≤ r, 0 ≤ z ≤ h    ``min(r − ρ, z, h − z) ≥ 0`` (depth to the nearest face)
    ========== =================== ===================================================

    ``e`` is continuous everywhere and continuously differentiable across SIDE/RIM and
    TOP(BOTTOM)/RIM boundaries; at the rim circle itself and on the axis, the direction is undefined
    and a tiny norm floor keeps the rows finite. One row per point, in the order given; rows
    ``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇`` mean ``ë ≤ ë*``.

    Args:
        points: a :class:`~nullspace_rl.robot.types.PointRef` or a sequence of them.
        center: ``(3,)``, a point on the axis (base centre if finite).
        axis: ``(3,)``, non-zero direction.
        radius: ``r > 0``.
        height: ``h > 0`` or ``None`` for an infinite cylinder.
        kp, kd: positive gains.
    """

    equality = False

    INSIDE, SIDE, TOP, BOTTOM, TOP_RIM, BOTTOM_RIM = range(6)

    center = Checked(as_vector, 3)
    axis = Checked(as_unit_vector, 3)
    radius = Checked(check_positive)
    height = Checked(check_positive, optional=True)  # None: infinite

    def __init__(
        self,
        points,
        center,
        axis,
        radius: float,
        height: float | None = None,
        *,
        kp: float = 1.0,
        kd: float = 2.0,
        name: str = "cylinder",
    ):
        super().__init__(name, kp, kd)
        self.points = PointSet(points)
        self.center = center
        self.axis = axis
        self.radius = radius
        self.height = height
        self._cached = None  # see _maps

    @property
    def dim(self) -> int:
        return len(self.points)

    def _maps(self) -> tuple:
        """``(P⊥, −P⊥ c, a, −a·c, distance terms)``, rebuilt when the centre, axis or radius change."""
        key = (self.center, self.axis, self.radius)
        cached = self._cached
        if cached is None or cached[0][0] is not key[0] or cached[0][1] is not key[1] or cached[0][2] != key[2]:
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                a = self.axis
                radial = torch.eye(3, dtype=torch.float64) - torch.outer(a, a)
                radial_offset = -(radial @ self.center)  # P⊥(p − c) = P⊥ p − P⊥ c
                terms = (radial[None], radial_offset[None], torch.tensor([self.radius], dtype=torch.float64))
                cached = self._cached = (key, (radial, radial_offset, a[None, :], -float(a @ self.center), terms))
        return cached[1]

    def distance_terms(self):
        """Infinite: ``(P⊥, −P⊥ c, r)``, ``e = r − ‖P⊥ p − P⊥ c‖``; finite: None."""
        return None if self.height is not None else self._maps()[4]

    def _parts(self, state, axial: bool = True):
        radial, radial_offset, axial_row, axial_offset, _ = self._maps()
        p = self.points.quantity(state)
        rho = p.linear(radial, radial_offset.to(p.data)).norm()  # ‖P⊥(p − c)‖
        z = p.linear(axial_row, axial_offset) if axial else None  # a·(p − c)
        return rho, z

    def _regions(self, rho: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        r, h = self.radius, self.height
        out = rho[..., 0] > r
        above, below = z[..., 0] > h, z[..., 0] < 0.0
        region = torch.full_like(out, self.INSIDE, dtype=torch.long)
        region[out & ~above & ~below] = self.SIDE
        region[~out & above] = self.TOP
        region[~out & below] = self.BOTTOM
        region[out & above] = self.TOP_RIM
        region[out & below] = self.BOTTOM_RIM
        return region

    def region(self, state) -> torch.Tensor:
        """Region of each point, ``(B, K)`` long (class constants); always SIDE/INSIDE if infinite."""
        rho, z = self._parts(state, axial=self.height is not None)
        if self.height is None:
            return torch.where(rho.value[..., 0] > self.radius, self.SIDE, self.INSIDE)
        return self._regions(rho.value, z.value)

    def quantity(self, state) -> Quantity:
        rho, z = self._parts(state, axial=self.height is not None)
        r = self.radius
        side = rho.affine(-1.0, r)
        if self.height is None:
            return side
        h = self.height
        top, bottom = z.affine(-1.0, h), z
        radial_gap = rho.affine(1.0, -r)
        top_rim = cat([radial_gap, z.affine(1.0, -h)]).norm().affine(-1.0)
        bottom_rim = cat([radial_gap, z]).norm().affine(-1.0)
        inside = where(
            (side.value <= top.value).squeeze(-1) & (side.value <= bottom.value).squeeze(-1),
            side,
            where((bottom.value <= top.value).squeeze(-1), bottom, top),
        )
        region = self._regions(rho.value, z.value)
        e = inside
        for code, q in (
            (self.SIDE, side),
            (self.TOP, top),
            (self.BOTTOM, bottom),
            (self.TOP_RIM, top_rim),
            (self.BOTTOM_RIM, bottom_rim),
        ):
            e = where(region == code, q, e)
        return e
