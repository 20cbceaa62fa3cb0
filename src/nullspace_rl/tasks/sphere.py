"""Keep points outside spheres: fixed in the world, or attached to the robot's own links."""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch

from nullspace_rl.robot.types import PointRef

from .base import Checked, TaskConfigError, check_positive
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


def _as_centers(param: str, value) -> torch.Tensor:
    """Sphere centres ``(S, 3)`` (a single ``(3,)`` centre as ``(1, 3)``), finite."""
    c = as_tensor(param, value)
    if c.shape == (3,):
        c = c[None]
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0:
        raise TaskConfigError(f"{param} must have shape (3,) or (S, 3), got shape {tuple(c.shape)}")
    return c


def _radii(param: str, radius, count: int | None = None) -> torch.Tensor:
    """Radii ``(S,)``, each ``> 0``: with ``count``, a scalar (for all) or ``count`` numbers; without,
    a scalar (as ``(1,)``) or any non-empty vector, whose count the task checks against its centres."""
    r = as_tensor(param, radius)
    if r.ndim == 0:
        r = r.expand(1 if count is None else count).clone()
    if r.ndim != 1 or r.numel() == 0 or (count is not None and r.shape != (count,)):
        expected = "a non-empty vector" if count is None else f"shape ({count},)"
        raise TaskConfigError(f"{param} must be a scalar or have {expected}, got shape {tuple(r.shape)}")
    if not (r > 0).all():
        raise TaskConfigError(f"{param} must be > 0, got {r.tolist()}")
    return r


def _check_other_links(point_links: Sequence[str], spheres: Sequence[LinkSphere]) -> None:
    """``TaskConfigError`` for a sphere on the link of one of the points: the two move together, so
    their distance is constant, its row ``0 · q̈ ≤ b`` cannot act, and a point inside stays inside."""
    for i, sphere in enumerate(spheres):
        if sphere.link in point_links:
            raise TaskConfigError(
                f"spheres[{i}] is on link {sphere.link!r}, the link of point {list(point_links).index(sphere.link)}: "
                "their distance never changes; attach the sphere to another link")


def _check_moved_apart(points, pi: torch.Tensor, ci: torch.Tensor, num_points: int) -> None:
    """``TaskConfigError`` for a (point, sphere) row whose two links the same joints move (``points.mask``):
    a sphere on a link rigidly fixed to the point's (e.g. a body without joints below it) keeps its
    distance, like one on the point's own link."""
    mask = points.mask[:, 0, :]
    for row, (p, c) in enumerate(zip(pi.tolist(), ci.tolist())):
        if torch.equal(mask[p], mask[c]):
            raise TaskConfigError(
                f"spheres[{c - num_points}] is on link {points.links[c]!r}, which the same joints move as point "
                f"{p}'s link {points.links[p]!r} (no joint between them): their distance never changes; attach "
                "the sphere to a link a joint moves relative to the point")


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

    centers = Checked(_as_centers)
    radii = Checked(_radii)

    def __init__(self, points, center, radius, *, kp: float = 1.0, kd: float = 2.0, name: str = "sphere"):
        super().__init__(name, kp, kd)
        self.points = PointSet(points)
        self.centers = _as_centers("center", center)
        self.radii = _radii("radius", radius, self.centers.shape[0])
        self._cached = None  # see _maps

    @property
    def dim(self) -> int:
        return len(self.points) * self.centers.shape[0]

    def _maps(self) -> tuple:
        """``(point index, centre and radius of each (point, sphere) row, distance terms)``, rebuilt
        when the points, centres or radii are assigned anew (``TaskConfigError`` if the radii no
        longer match the centres)."""
        cached = self._cached
        k = len(self.points)
        if cached is None or cached[0] is not self.centers or cached[1] is not self.radii or cached[2] != k:
            s = self.centers.shape[0]
            if tuple(self.radii.shape) != (s,):
                raise TaskConfigError(f"{self.name}: one radius per centre: centers has shape "
                                      f"{tuple(self.centers.shape)}, radii {tuple(self.radii.shape)}")
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                pi, si = _pairs(k, s)
                eye = torch.eye(3, dtype=torch.float64).expand(s, 3, 3).clone()
                cached = self._cached = (self.centers, self.radii, k, pi, self.centers[si], self.radii[si],
                                         (eye, -self.centers, self.radii))
        return cached[3:]

    def distance_terms(self):
        """``(I, −c_j, r_j)`` per sphere: ``e = r_j − ‖p − c_j‖``."""
        return self._maps()[3]

    def quantity(self, state) -> Quantity:
        pi, centers, radii, _ = self._maps()
        p = self.points.quantity(state).take(pi)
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
            e.g. from :func:`spheres_along`, on links that a joint moves relative to the point's
            (``TaskConfigError`` otherwise: on the point's own link, or on one fixed to it without a
            joint between them, the distance never changes; the latter is found at the first use
            with a robot, a controller's construction).
        kp, kd: positive gains.
    """

    equality = False

    def __init__(self, point, spheres: Sequence, *, kp: float = 1.0, kd: float = 2.0, name: str = "self_collision"):
        super().__init__(name, kp, kd)
        self.points = PointSet(point, "point")
        self.spheres = spheres
        self._cached = None  # see _tables
        self._rigid_checked = None  # the robot PointSet last checked by _check_moved_apart

    @property
    def spheres(self) -> tuple:
        """The :class:`LinkSphere` s, a tuple: assign a new sequence to change them (checked as at
        construction); the rows' tables are rebuilt on assignment."""
        return tuple(self._spheres)

    @spheres.setter
    def spheres(self, spheres) -> None:
        if not isinstance(spheres, (list, tuple)) or not spheres:
            raise TaskConfigError(f"spheres must be a non-empty sequence of LinkSphere, got {spheres!r}")
        checked = []
        for i, s in enumerate(spheres):
            try:
                link, center, radius = s
            except (TypeError, ValueError):
                raise TaskConfigError(f"spheres[{i}] must be a LinkSphere(link, center, radius), got {s!r}") from None
            if not isinstance(link, str) or not link:
                raise TaskConfigError(f"spheres[{i}].link must be a non-empty link name, got {link!r}")
            checked.append(LinkSphere(link, as_vector(f"spheres[{i}].center", center, 3),
                                      check_positive(f"spheres[{i}].radius", radius)))
        _check_other_links(self.points.links, checked)
        self._spheres = checked  # a list of its own, never handed out: the tables' key is its identity

    @property
    def dim(self) -> int:
        return len(self.points) * len(self._spheres)

    @property
    def radii(self) -> torch.Tensor:
        """``(S,)``: the spheres' radii (assigning it replaces the radii of :attr:`spheres`)."""
        return self._tables()[4]

    @radii.setter
    def radii(self, value) -> None:
        r = _radii("radii", value, len(self._spheres))
        self.spheres = [LinkSphere(s.link, s.center, float(ri)) for s, ri in zip(self._spheres, r)]

    def _tables(self) -> tuple:
        """``(all points, point index, centre index, radius of each row, radii)``: the point(s) and
        every centre as one PointSet (one kinematics call), rebuilt when the points, their links or
        offsets, or the spheres are assigned anew."""
        points = self.points
        key = (points, points.links, points.offsets, self._spheres)
        cached = self._cached
        if cached is None or any(a is not b for a, b in zip(cached[0], key)):
            spheres = self._spheres
            _check_other_links(points.links, spheres)  # the points' links may have been assigned anew
            refs = [PointRef(l, o) for l, o in zip(points.links, points.offsets)]
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                every = PointSet(refs + [PointRef(s.link, s.center) for s in spheres], "point")
                radii = torch.tensor([check_positive(f"spheres[{i}].radius", s.radius) for i, s in enumerate(spheres)],
                                     dtype=torch.float64)
                k = len(points)
                pi, si = _pairs(k, len(spheres))
                cached = self._cached = (key, every, pi, si + k, radii[si], radii)
        return cached[1:]

    def point_sets(self, robot) -> tuple:
        every, pi, ci, _, _ = self._tables()
        points = every.for_robot(robot)
        if self._rigid_checked is not points:
            _check_moved_apart(points, pi, ci, len(self.points))
            self._rigid_checked = points
        return (points,)

    def quantity(self, state) -> Quantity:
        every, pi, ci, row_radii, _ = self._tables()
        robot = getattr(state, "robot", None)
        if robot is not None:
            self.point_sets(robot)  # the check of the rows' links, once per robot PointSet
        allq = every.quantity(state)
        return _outside(allq.take(pi) - allq.take(ci), row_radii)

    def error(self, state) -> torch.Tensor:
        """``e = r_j − ‖p − c_j‖`` of every row, from the positions alone."""
        robot = getattr(state, "robot", None)
        if robot is None or not hasattr(state, "positions"):
            return super().error(state)
        _, pi, ci, row_radii, _ = self._tables()
        p = state.positions(self.point_sets(robot)[0])  # (B, K, 3)
        return row_radii - torch.linalg.vector_norm(p[:, pi] - p[:, ci], dim=-1)
