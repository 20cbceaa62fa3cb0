"""Shared geometry for the point tasks: a quantity with its first and second time derivatives.

A :class:`Quantity` is a batch of ``K`` vectors of dimension ``d`` that depend on the joint state,
carried with everything the acceleration-level rows need:

- ``value``: ``x(q)``, shape ``(B, K, d)``;
- ``rate``: ``ẋ = J q̇``, shape ``(B, K, d)``;
- ``jacobian``: ``J = ∂x/∂q``, shape ``(B, K, d, n)``;
- ``bias``: ``J̇ q̇``, i.e. ``ẍ`` at ``q̈ = 0``, shape ``(B, K, d)``.

The four are stored side by side in one tensor ``data`` of shape ``(B, K, d, n + 3)``,
``[J | x | ẋ | J̇ q̇]`` (the layout of :meth:`KinematicState.point_data`): a fixed linear map of the
quantity is then a single matrix product, and a difference, selection or choice a single operation.

The operations below (fixed linear maps, differences, Euclidean norm, concatenation, selection) are
exact, including the second-order terms, so a task built from them has rows consistent with
``d²e/dt²``. Point kinematics from the robot is the usual starting point (:meth:`PointSet.quantity`).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import Sequence

import torch

from nullspace_rl.robot.types import PointRef

from .base import PDTask, Rows, TaskConfigError, TaskKinematics

#: Norms below this (metres) are treated as this value when dividing, so the unit direction and the
#: curvature term stay finite at a singular point (where the direction itself is undefined).
NORM_EPS = 1e-9

# Columns of Quantity.data after the Jacobian's n: value, rate, bias.
_VALUE, _RATE, _BIAS = -3, -2, -1


class Quantity:
    """A batched vector quantity with its derivatives (see the module docstring for shapes).

    ``Quantity(value, rate, jacobian, bias)`` packs the four into :attr:`data`; the fields are views of
    it. It unpacks like the tuple ``(value, rate, jacobian, bias)``.
    """

    __slots__ = ("data",)

    def __init__(self, value: torch.Tensor, rate: torch.Tensor, jacobian: torch.Tensor, bias: torch.Tensor):
        self.data = torch.cat([jacobian, torch.stack([value, rate, bias], dim=-1)], dim=-1)

    @classmethod
    def from_data(cls, data: torch.Tensor) -> "Quantity":
        """Wrap ``data`` ``(B, K, d, n + 3)`` laid out as ``[J | x | ẋ | J̇ q̇]`` (not copied)."""
        q = object.__new__(cls)
        q.data = data
        return q

    @property
    def value(self) -> torch.Tensor:
        return self.data[..., _VALUE]

    @property
    def rate(self) -> torch.Tensor:
        return self.data[..., _RATE]

    @property
    def jacobian(self) -> torch.Tensor:
        return self.data[..., :_VALUE]

    @property
    def bias(self) -> torch.Tensor:
        return self.data[..., _BIAS]

    def __iter__(self):
        return iter((self.value, self.rate, self.jacobian, self.bias))

    def __repr__(self) -> str:
        b, k, d, c = self.data.shape
        return f"Quantity(B={b}, K={k}, d={d}, n={c - 3})"

    def linear(self, matrix: torch.Tensor, offset: torch.Tensor | float | None = None) -> "Quantity":
        """``y = M x + c`` for a fixed ``M`` (``(d', d)``) and ``c`` (broadcast to ``(K, d')``).

        ``ẏ = M ẋ``, ``J_y = M J``, ``J̇_y q̇ = M J̇ q̇``.
        """
        data = matrix.to(self.data) @ self.data  # (d', d) @ (B, K, d, n + 3)
        if offset is not None:
            data[..., _VALUE] += offset
        return Quantity.from_data(data)

    def affine(self, scale: float, shift: torch.Tensor | float = 0.0) -> "Quantity":
        """``y = s x + c`` for a scalar ``s`` and a constant ``c`` (broadcast to ``(K, d)``)."""
        data = scale * self.data
        if not (isinstance(shift, float) and shift == 0.0):
            data[..., _VALUE] += shift
        return Quantity.from_data(data)

    def __sub__(self, other: "Quantity") -> "Quantity":
        """Difference of two moving quantities (relative kinematics): every term subtracts."""
        return Quantity.from_data(self.data - other.data)

    def take(self, index: torch.Tensor) -> "Quantity":
        """Select (or repeat) entries along ``K``."""
        return Quantity.from_data(self.data[:, index])

    def norm(self, eps: float = NORM_EPS) -> "Quantity":
        """``ρ = ‖x‖`` over ``d`` (result ``d = 1``), with ``u = x/ρ``:

        ``ρ̇ = u·ẋ``, ``J_ρ = uᵀ J``, ``J̇_ρ q̇ = u·(J̇ q̇) + (‖ẋ‖² − (u·ẋ)²)/ρ``.

        Where ``ρ < eps`` (``x`` vanishes: a point at a sphere's centre, on a cylinder's axis) the
        direction is undefined: ``u = x / eps`` (``‖u‖ = ρ / eps < 1``, and ``u = 0`` at ``x = 0``), so
        ``J_ρ`` and ``ρ̇`` shrink to 0 with ``ρ``, and the curvature term is 0 (divided by ``eps`` it
        would grow with ``‖ẋ‖²`` and switch the row off for a moving point): at ``x = 0`` a
        constraint row asks ``0 ≤ −Kp·e``, met only by the QP's slack.
        """
        x, xd = self.data[..., _VALUE], self.data[..., _RATE]
        rho = torch.linalg.vector_norm(x, dim=-1, keepdim=True)  # (B, K, 1)
        rho_safe = rho.clamp_min(eps)
        u = x / rho_safe
        rate = (u * xd).sum(-1, keepdim=True)
        curvature = ((xd * xd).sum(-1, keepdim=True) - rate * rate) / rho_safe
        curvature = curvature.masked_fill(rho < eps, 0.0)
        data = u.unsqueeze(-2) @ self.data  # (B, K, 1, n + 3): [uᵀJ | u·x | u·ẋ | u·J̇q̇]
        data[..., _VALUE] = rho
        data[..., _BIAS] += curvature
        return Quantity.from_data(data)

    def flatten(self) -> TaskKinematics:
        """Rows stacked point by point: ``(B, K·d)`` (and ``(B, K·d, n)`` for the Jacobian)."""
        b, k, d, c = self.data.shape
        flat = self.data.reshape(b, k * d, c)
        return TaskKinematics(flat[..., _VALUE], flat[..., _RATE], flat[..., :_VALUE], flat[..., _BIAS])

    def pd_rows(self, kp: float, kd: float, equality: bool) -> Rows:
        """Rows ``A = J``, ``b = −Kp x − Kd ẋ − J̇ q̇`` stacked point by point (eq. 6)."""
        b, k, d, c = self.data.shape
        flat = self.data.reshape(b, k * d, c)
        gains = torch.tensor([-kp, -kd, -1.0], dtype=flat.dtype, device=flat.device)
        return Rows(flat[..., :_VALUE], flat[..., _VALUE:] @ gains, equality)


def cat(quantities: Sequence[Quantity]) -> Quantity:
    """Concatenate quantities along ``d`` (same ``B`` and ``K``)."""
    return Quantity.from_data(torch.cat([q.data for q in quantities], dim=-2))


def where(mask: torch.Tensor, a: Quantity, b: Quantity) -> Quantity:
    """Entry-wise choice: ``a`` where ``mask`` (shape ``(B, K)``) is true, else ``b``."""
    return Quantity.from_data(torch.where(mask[..., None, None], a.data, b.data))


class QuantityTask(PDTask):
    """A PD task whose task function is a :class:`Quantity` (of the robot's points).

    Subclasses implement :meth:`quantity`; :meth:`kinematics` flattens it and :meth:`rows` applies the
    PD law to it directly (``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇``).
    """

    @abstractmethod
    def quantity(self, state) -> Quantity:
        """The task function ``e`` with its derivatives at ``state``, ``K`` entries of dimension ``d``."""

    def kinematics(self, state) -> TaskKinematics:
        return self.quantity(state).flatten()

    def error(self, state) -> torch.Tensor:
        return self.quantity(state).flatten().error

    def rows(self, state) -> Rows:
        return self.quantity(state).pd_rows(self.kp, self.kd, self.equality)


class OnPoints:
    """Mixin for a task on the points ``self.points`` (a :class:`PointSet`): :meth:`point_sets` is
    their robot PointSet."""

    points: "PointSet"

    def point_sets(self, robot) -> tuple:
        return (self.points.for_robot(robot),)


class LinearPointTask(OnPoints, QuantityTask):
    """A PD task on a fixed affine map of its points: ``e_k = M p_k + c_k`` for each point ``k``.

    Subclasses set ``self.points`` (a :class:`PointSet`) and implement :meth:`linear_map`. Several
    such tasks on the same points are evaluated by :class:`~nullspace_rl.tasks.TaskStack` with a
    single matrix product.
    """

    @abstractmethod
    def linear_map(self) -> tuple[torch.Tensor, torch.Tensor | float]:
        """``(M, c)``: ``M`` ``(d, 3)`` and ``c`` broadcastable to ``(K, d)``, both float64.

        The same objects are returned while the task's parameters are unchanged.
        """

    def quantity(self, state) -> Quantity:
        matrix, offset = self.linear_map()
        return self.points.quantity(state).linear(matrix, offset)


class DistancePointTask(OnPoints, QuantityTask):
    """A PD task on distances: ``e = r_j − ‖M_j p_k + c_j‖`` for each point ``k`` and term ``j``
    (rows point by point, then term by term), e.g. spheres (``M = I``) or infinite cylinders
    (``M`` the projection across the axis).

    Subclasses set ``self.points`` and implement :meth:`distance_terms`; several such tasks on the
    same points are evaluated together by :class:`~nullspace_rl.tasks.TaskStack`.
    """

    @abstractmethod
    def distance_terms(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """``(M, c, r)``: ``(J, 3, 3)``, ``(J, 3)``, ``(J,)`` float64, the same objects while the
        task's parameters are unchanged; or None when the task is not of this form (then its rows
        are evaluated on their own)."""


# --------------------------------------------------------------------------------------------------
# Points attached to links


class PointSet:
    """One or several :class:`~nullspace_rl.robot.types.PointRef`, queried in one kinematics call."""

    def __init__(self, points, param: str = "points"):
        if isinstance(points, PointRef):
            refs = [points]
        elif isinstance(points, (list, tuple)) and points and all(isinstance(p, PointRef) for p in points):
            refs = list(points)
        else:
            raise TaskConfigError(
                f"{param} must be a PointRef or a non-empty sequence of PointRef "
                f"(e.g. robot.site('ee')), got {type(points).__name__}"
            )
        offsets = []
        for i, ref in enumerate(refs):
            if not isinstance(ref.link, str) or not ref.link:
                raise TaskConfigError(f"{param}[{i}].link must be a non-empty link name, got {ref.link!r}")
            offsets.append(as_vector(f"{param}[{i}].offset", ref.offset, 3))
        self._links = [r.link for r in refs]
        self._offsets = torch.stack(offsets)  # (K, 3)
        self._robot_set = None  # (links, offsets, the robot's PointSet of them), built on first use

    @property
    def links(self) -> list[str]:
        """The points' link names; assign a list of as many as there are offsets."""
        return self._links

    @links.setter
    def links(self, links) -> None:
        if (not isinstance(links, (list, tuple)) or len(links) != len(self._offsets)
                or not all(isinstance(link, str) and link for link in links)):
            raise TaskConfigError(f"links must be a list of {len(self._offsets)} non-empty link names (one per "
                                  f"offset; assign offsets of another count first), got {links!r}")
        self._links = list(links)

    @property
    def offsets(self) -> torch.Tensor:
        """``(K, 3)`` float64, each point's offset in its link's frame; assign ``(K', 3)`` to change them
        (with ``K' != K``, assign ``links`` of the new count next)."""
        return self._offsets

    @offsets.setter
    def offsets(self, offsets) -> None:
        t = as_tensor("offsets", offsets)
        if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
            raise TaskConfigError(f"offsets must have shape (K, 3), got shape {tuple(t.shape)}")
        self._offsets = t

    def __len__(self) -> int:
        return len(self._links)

    def for_robot(self, robot):
        """The points as ``robot.point_set(...)``: validated and laid out once, then reused.

        Point sets with the same links and offsets share one robot PointSet, so a state evaluates
        them once (``state.point_data`` is memoized per PointSet); the shared sets are stored on the
        robot and released with it. Assigning new ``links`` or ``offsets`` is picked up; modifying
        the offsets tensor in place is not.
        """
        cached = self._robot_set
        if cached is None or cached[2].robot is not robot or cached[0] is not self.links or cached[1] is not self.offsets:
            shared = vars(robot).setdefault(_SHARED_POINT_SETS, {})
            key = (tuple(self.links), self.offsets.numpy().tobytes())
            ps = shared.get(key)
            if ps is None:
                with torch.inference_mode(False):  # kept across calls: never an inference tensor
                    ps = shared[key] = robot.point_set(self.links, self.offsets)
            cached = self._robot_set = (self.links, self.offsets, ps)
        return cached[2]

    def quantity(self, state) -> Quantity:
        """World positions of the points and their derivatives (``d = 3``).

        With a :class:`~nullspace_rl.robot.KinematicState`: ``state.point_data`` of the points resolved
        once per robot (:meth:`for_robot`), so evaluated once per state (or served from a
        ``state.prefetch``). Any other state only needs ``points(links, offsets)``.
        """
        robot = getattr(state, "robot", None)
        if robot is not None and hasattr(state, "point_data"):
            return Quantity.from_data(state.point_data(self.for_robot(robot)))
        return point_quantity(state.points(self.links, self.offsets.to(state.q.device)))


# Attribute of a robot holding {(links, offsets): robot PointSet}, see PointSet.for_robot; kept on the
# robot itself, so it is released together with the robot.
_SHARED_POINT_SETS = "_task_point_sets"


def point_quantity(pk) -> Quantity:
    """A :class:`Quantity` from :class:`~nullspace_rl.robot.types.PointKinematics` (``d = 3``)."""
    return Quantity(pk.position, pk.velocity, pk.jacobian, pk.bias_acceleration)


# --------------------------------------------------------------------------------------------------
# Parameter validation


def as_tensor(param: str, value) -> torch.Tensor:
    """``value`` as a float64 CPU tensor with finite entries, else :class:`TaskConfigError`."""
    try:
        t = torch.as_tensor(value, dtype=torch.float64).detach().clone().cpu()
    except (TypeError, ValueError, RuntimeError):
        raise TaskConfigError(f"{param} must be numeric, got {value!r}") from None
    if not torch.isfinite(t).all():
        raise TaskConfigError(f"{param} must be finite, got {value!r}")
    return t


def as_vector(param: str, value, dim: int) -> torch.Tensor:
    """A finite float64 vector of shape ``(dim,)``."""
    t = as_tensor(param, value)
    if t.shape != (dim,):
        raise TaskConfigError(f"{param} must have shape ({dim},), got shape {tuple(t.shape)}")
    return t


def as_unit_vector(param: str, value, dim: int = 3) -> torch.Tensor:
    """A vector of shape ``(dim,)`` scaled to unit length; zero length is refused."""
    t = as_vector(param, value, dim)
    length = float(torch.linalg.vector_norm(t))
    if not length > 1e-12:
        raise TaskConfigError(f"{param} must have non-zero length, got {value!r}")
    if not math.isfinite(length):
        raise TaskConfigError(f"{param}: its length overflows float64, got {value!r}; scale it down")
    return t / length


def as_axes(param: str, value) -> torch.Tensor:
    """A selection matrix ``S`` of shape ``(d, 3)``, ``1 ≤ d ≤ 3``, rows of non-zero length."""
    s = as_tensor(param, value)
    if s.ndim == 1 and s.shape == (3,):
        s = s[None]
    if s.ndim != 2 or s.shape[1] != 3 or not 1 <= s.shape[0] <= 3:
        raise TaskConfigError(f"{param} must be a (d, 3) matrix of row vectors with 1 ≤ d ≤ 3, got shape {tuple(s.shape)}")
    if not (torch.linalg.vector_norm(s, dim=1) > 1e-12).all():
        raise TaskConfigError(f"{param} has a row of zero length: {value!r}")
    return s


def as_scalar(param: str, value) -> float:
    """A finite number."""
    t = as_tensor(param, value)
    if t.ndim != 0:
        raise TaskConfigError(f"{param} must be a scalar, got shape {tuple(t.shape)}")
    return float(t)
