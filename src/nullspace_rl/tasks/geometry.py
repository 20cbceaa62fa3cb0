"""Shared geometry for the point tasks: a quantity with its first and second time derivatives.

A :class:`Quantity` is a batch of ``K`` vectors of dimension ``d`` that depend on the joint state,
carried with everything the acceleration-level rows need:

- ``value``: ``x(q)``, shape ``(B, K, d)``;
- ``rate``: ``ẋ = J q̇``, shape ``(B, K, d)``;
- ``jacobian``: ``J = ∂x/∂q``, shape ``(B, K, d, n)``;
- ``bias``: ``J̇ q̇``, i.e. ``ẍ`` at ``q̈ = 0``, shape ``(B, K, d)``.

The operations below (fixed linear maps, differences, Euclidean norm, concatenation, selection) are
exact, including the second-order terms, so a task built from them has rows consistent with
``d²e/dt²``. Point kinematics from the robot is the usual starting point (:func:`point_quantity`).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch

from nullspace_rl.robot.types import PointRef

from .base import TaskConfigError, TaskKinematics

#: Norms below this (metres) are treated as this value when dividing, so the unit direction and the
#: curvature term stay finite at a singular point (where the direction itself is undefined).
NORM_EPS = 1e-9


class Quantity(NamedTuple):
    """A batched vector quantity with its derivatives (see the module docstring for shapes)."""

    value: torch.Tensor
    rate: torch.Tensor
    jacobian: torch.Tensor
    bias: torch.Tensor

    def linear(self, matrix: torch.Tensor, offset: torch.Tensor | float | None = None) -> "Quantity":
        """``y = M x + c`` for a fixed ``M`` (``(d', d)``) and ``c`` (broadcast to ``(K, d')``).

        ``ẏ = M ẋ``, ``J_y = M J``, ``J̇_y q̇ = M J̇ q̇``.
        """
        m = matrix.to(self.value)
        value = torch.einsum("ij,bkj->bki", m, self.value)
        if offset is not None:
            value = value + offset
        return Quantity(
            value,
            torch.einsum("ij,bkj->bki", m, self.rate),
            torch.einsum("ij,bkjn->bkin", m, self.jacobian),
            torch.einsum("ij,bkj->bki", m, self.bias),
        )

    def affine(self, scale: float, shift: torch.Tensor | float = 0.0) -> "Quantity":
        """``y = s x + c`` for a scalar ``s`` and a constant ``c`` (broadcast to ``(K, d)``)."""
        return Quantity(scale * self.value + shift, scale * self.rate, scale * self.jacobian, scale * self.bias)

    def __sub__(self, other: "Quantity") -> "Quantity":
        """Difference of two moving quantities (relative kinematics): every term subtracts."""
        return Quantity(*(a - b for a, b in zip(self, other)))

    def take(self, index: torch.Tensor) -> "Quantity":
        """Select (or repeat) entries along ``K``."""
        return Quantity(*(t[:, index] for t in self))

    def norm(self, eps: float = NORM_EPS) -> "Quantity":
        """``ρ = ‖x‖`` over ``d`` (result ``d = 1``), with ``u = x/ρ``:

        ``ρ̇ = u·ẋ``, ``J_ρ = uᵀ J``, ``J̇_ρ q̇ = u·(J̇ q̇) + (‖ẋ‖² − (u·ẋ)²)/ρ``.
        """
        rho = torch.linalg.vector_norm(self.value, dim=-1, keepdim=True)
        rho_safe = rho.clamp_min(eps)
        u = self.value / rho_safe
        rate = (u * self.rate).sum(-1, keepdim=True)
        jac = torch.einsum("bkd,bkdn->bkn", u, self.jacobian).unsqueeze(-2)
        curvature = ((self.rate * self.rate).sum(-1, keepdim=True) - rate * rate) / rho_safe
        bias = (u * self.bias).sum(-1, keepdim=True) + curvature
        return Quantity(rho, rate, jac, bias)

    def flatten(self) -> TaskKinematics:
        """Rows stacked point by point: ``(B, K·d)`` (and ``(B, K·d, n)`` for the Jacobian)."""
        b, k, d = self.value.shape
        n = self.jacobian.shape[-1]
        return TaskKinematics(
            self.value.reshape(b, k * d),
            self.rate.reshape(b, k * d),
            self.jacobian.reshape(b, k * d, n),
            self.bias.reshape(b, k * d),
        )


def cat(quantities: Sequence[Quantity]) -> Quantity:
    """Concatenate quantities along ``d`` (same ``B`` and ``K``)."""
    values, rates, jacobians, biases = zip(*quantities)
    return Quantity(torch.cat(values, -1), torch.cat(rates, -1), torch.cat(jacobians, -2), torch.cat(biases, -1))


def where(mask: torch.Tensor, a: Quantity, b: Quantity) -> Quantity:
    """Entry-wise choice: ``a`` where ``mask`` (shape ``(B, K)``) is true, else ``b``."""
    m = mask[..., None]  # (B, K, 1), broadcasting over d (and over n below)
    return Quantity(
        torch.where(m, a.value, b.value),
        torch.where(m, a.rate, b.rate),
        torch.where(m[..., None], a.jacobian, b.jacobian),
        torch.where(m, a.bias, b.bias),
    )


def constant(value: torch.Tensor, like: Quantity) -> Quantity:
    """A fixed quantity (e.g. a point in the world), shape ``(K, d)``, batched like ``like``."""
    v = value.to(like.value)
    bsz, n = like.value.shape[0], like.jacobian.shape[-1]
    k, d = v.shape
    zeros = like.value.new_zeros(bsz, k, d)
    return Quantity(v.expand(bsz, k, d), zeros, like.value.new_zeros(bsz, k, d, n), zeros)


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
        self.links: list[str] = [r.link for r in refs]
        self.offsets: torch.Tensor = torch.stack(offsets)  # (K, 3)
        self._robot_set = None  # the robot's PointSet of these points, built on first use

    def __len__(self) -> int:
        return len(self.links)

    def for_robot(self, robot):
        """The points as ``robot.point_set(...)``: validated and laid out once, then reused."""
        cached = self._robot_set
        if cached is None or cached.robot is not robot:
            cached = self._robot_set = robot.point_set(self.links, self.offsets)
        return cached

    def quantity(self, state) -> Quantity:
        """World positions of the points and their derivatives, one ``state.points`` call.

        With a :class:`~nullspace_rl.robot.KinematicState` the points are resolved once per robot
        (:meth:`for_robot`); any other state only needs ``points(links, offsets)``.
        """
        robot = getattr(state, "robot", None)
        if robot is not None and hasattr(robot, "point_set"):
            return point_quantity(state.points(self.for_robot(robot)))
        return point_quantity(state.points(self.links, self.offsets.to(state.q.device)))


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
    return t / length


def as_positive(param: str, value) -> float:
    """A finite number ``> 0``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TaskConfigError(f"{param} must be a positive number, got {value!r}") from None
    if not (v > 0.0 and math.isfinite(v)):
        raise TaskConfigError(f"{param} must be a finite number > 0, got {value!r}")
    return v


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
