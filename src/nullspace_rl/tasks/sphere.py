"""Keep points outside spheres: fixed in the world, or attached to the robot's own links."""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch

from nullspace_rl.robot.types import PointRef

from .base import TaskConfigError, check_positive
from .geometry import DistancePointTask, PointSet, Quantity, QuantityTask, as_tensor, as_vector


class LinkSphere(NamedTuple):
    """A sphere rigidly attached to ``link``: ``center`` ``(3,)`` in the link frame, ``radius`` in m."""

    link: str
    center: torch.Tensor
    radius: float


def spheres_along(link: str, start, end, radius: float, spacing: float) -> list[LinkSphere]:
    """Spheres of ``radius`` centred evenly on the segment ``start → end`` (link frame), at most
    ``spacing`` apart, both ends included: a chain approximating a capsule of that radius.

    ``spacing`` should be below ``radius`` for the chain's surface to have shallow dents: between two
    neighbouring centres the covered radius is ``√(r² − (s/2)²)``.
    """
    if not isinstance(link, str) or not link:
        raise TaskConfigError(f"link must be a non-empty link name, got {link!r}")
    a, b = as_vector("start", start, 3), as_vector("end", end, 3)
    r = check_positive("radius", radius)
    s = check_positive("spacing", spacing)
    length = float(torch.linalg.vector_norm(b - a))
    count = 1 if length == 0.0 else math.ceil(length / s - 1e-12) + 1
    t = torch.linspace(0.0, 1.0, count, dtype=torch.float64)
    return [LinkSphere(link, a + ti * (b - a), r) for ti in t]


def _pairs(n_points: int, n_spheres: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of the point and of the sphere for each row, point-major."""
    pi = torch.arange(n_points).repeat_interleave(n_spheres)
    si = torch.arange(n_spheres).repeat(n_points)
    return pi, si


def _outside(relative: Quantity, radii: torch.Tensor) -> Quantity:
    """``e = r − ‖w‖`` per (point, sphere) pair, ``w = p − c`` the point relative to the centre."""
    return relative.norm().affine(-1.0, radii.to(relative.data)[:, None])


def _radii(param: str, radius, count: int) -> torch.Tensor:
    r = as_tensor(param, radius)
    if r.ndim == 0:
        r = r.expand(count).clone()
    if r.shape != (count,):
        raise TaskConfigError(f"{param} must be a scalar or have shape ({count},), got shape {tuple(r.shape)}")
    if not (r > 0).all():
        raise TaskConfigError(f"{param} must be > 0, got {r.tolist()}")
    return r


class SphereConstraint(DistancePointTask):
    r"""Inequality: keep every point ``p`` outside fixed spheres (centres ``c_j`` in the world).

    One row per (point, sphere), stacked point by point, spheres in the order given:
    ``e = r_j − ‖p − c_j‖``; with ``u = (p − c)/‖p − c‖``: ``J_e = −uᵀ J_p``,
    ``J̇_e q̇ = −(u·J̇_p q̇ + (‖ṗ‖² − (u·ṗ)²)/‖p − c‖)``. Rows ``A = J_e``,
    ``b = −Kp e − Kd ė − J̇_e q̇`` mean ``ë ≤ ë*``.

    Args:
        points: a :class:`~nullspace_rl.robot.types.PointRef` or a sequence of them.
        center: ``(3,)`` or ``(S, 3)``.
        radius: a scalar or ``(S,)``, each ``> 0``.
        kp, kd: positive gains.
    """

    equality = False

    def __init__(self, points, center, radius, *, kp: float = 1.0, kd: float = 2.0, name: str = "sphere"):
        super().__init__(name, kp, kd)
        self.points = PointSet(points)
        c = as_tensor("center", center)
        if c.shape == (3,):
            c = c[None]
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0:
            raise TaskConfigError(f"center must have shape (3,) or (S, 3), got shape {tuple(c.shape)}")
        self.centers = c
        self.radii = _radii("radius", radius, c.shape[0])
        self._pi, self._si = _pairs(len(self.points), c.shape[0])
        self._cached = None  # see _maps

    @property
    def dim(self) -> int:
        return len(self.points) * self.centers.shape[0]

    def _maps(self) -> tuple:
        """``(centre, radius) of each (point, sphere) row, distance terms)``, rebuilt when the centres
        or radii change."""
        cached = self._cached
        if cached is None or cached[0] is not self.centers or cached[1] is not self.radii:
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                s = self.centers.shape[0]
                eye = torch.eye(3, dtype=torch.float64).expand(s, 3, 3).clone()
                cached = self._cached = (self.centers, self.radii, self.centers[self._si], self.radii[self._si],
                                         (eye, -self.centers, self.radii))
        return cached[2:]

    def distance_terms(self):
        """``(I, −c_j, r_j)`` per sphere: ``e = r_j − ‖p − c_j‖``."""
        return self._maps()[2]

    def quantity(self, state) -> Quantity:
        centers, radii, _ = self._maps()
        p = self.points.quantity(state).take(self._pi)
        return _outside(p.affine(1.0, -centers.to(p.data)), radii)  # c fixed: w = p − c


class SelfCollisionConstraint(QuantityTask):
    r"""Inequality: keep a point (e.g. the end effector) outside spheres fixed to the robot's links.

    Both the point ``p`` and each centre ``c_j`` move with ``q``; the rows use their relative
    kinematics ``w = p − c_j`` (``ẇ = ṗ − ċ_j``, ``J_w = J_p − J_c``, ``J̇_w q̇ = J̇_p q̇ − J̇_c q̇``):
    ``e = r_j − ‖w‖``, ``J_e = −uᵀ J_w``, ``J̇_e q̇ = −(u·J̇_w q̇ + (‖ẇ‖² − (u·ẇ)²)/‖w‖)``, with
    ``u = w/‖w‖``. One row per (point, sphere), stacked point by point, spheres in the order given.
    The point and all centres come from one ``state.points`` call.

    Args:
        point: a :class:`~nullspace_rl.robot.types.PointRef` (or a sequence of them).
        spheres: a non-empty sequence of :class:`LinkSphere` (or ``(link, center, radius)`` tuples),
            e.g. from :func:`spheres_along`.
        kp, kd: positive gains.
    """

    equality = False

    def __init__(self, point, spheres: Sequence, *, kp: float = 1.0, kd: float = 2.0, name: str = "self_collision"):
        super().__init__(name, kp, kd)
        self.points = PointSet(point, "point")
        if not isinstance(spheres, (list, tuple)) or not spheres:
            raise TaskConfigError(f"spheres must be a non-empty sequence of LinkSphere, got {spheres!r}")
        links, centers, radii = [], [], []
        for i, s in enumerate(spheres):
            try:
                link, center, radius = s
            except (TypeError, ValueError):
                raise TaskConfigError(f"spheres[{i}] must be a LinkSphere(link, center, radius), got {s!r}") from None
            if not isinstance(link, str) or not link:
                raise TaskConfigError(f"spheres[{i}].link must be a non-empty link name, got {link!r}")
            links.append(link)
            centers.append(as_vector(f"spheres[{i}].center", center, 3))
            radii.append(check_positive(f"spheres[{i}].radius", radius))
        self.spheres = [LinkSphere(l, c, r) for l, c, r in zip(links, centers, radii)]
        # The point(s) and every centre, evaluated in one kinematics call.
        refs = [PointRef(l, o) for l, o in zip(self.points.links, self.points.offsets)]
        self._all_points = PointSet(refs + [PointRef(l, c) for l, c in zip(links, centers)], "point")
        self.radii = torch.tensor(radii, dtype=torch.float64)
        k = len(self.points)
        pi, si = _pairs(k, len(links))
        self._pi, self._ci, self._si = pi, si + k, si
        self._pair_radii = (self.radii, self.radii[si])  # radius of each row, for these radii

    @property
    def dim(self) -> int:
        return len(self.points) * len(self.spheres)

    def point_sets(self, robot) -> tuple:
        return (self._all_points.for_robot(robot),)

    def _row_radii(self) -> torch.Tensor:
        """The radius of each row (rebuilt when ``radii`` is assigned anew)."""
        if self._pair_radii[0] is not self.radii:
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                self._pair_radii = (self.radii, self.radii[self._si])
        return self._pair_radii[1]

    def quantity(self, state) -> Quantity:
        allq = self._all_points.quantity(state)
        return _outside(allq.take(self._pi) - allq.take(self._ci), self._row_radii())

    def error(self, state) -> torch.Tensor:
        """``e = r_j − ‖p − c_j‖`` of every row, from the positions alone."""
        robot = getattr(state, "robot", None)
        if robot is None or not hasattr(state, "positions"):
            return super().error(state)
        p = state.positions(self._all_points.for_robot(robot))  # (B, K, 3)
        return self._row_radii() - torch.linalg.vector_norm(p[:, self._pi] - p[:, self._ci], dim=-1)
