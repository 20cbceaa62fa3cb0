"""Closed-form shortcut: a level whose unconstrained minimiser is feasible needs no QP."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from .frozen import FrozenBlock, product
from .level import LevelBatch


def normal_equations(level: LevelBatch, n: int, regularization: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A_eqᵀA_eq + λI, A_eqᵀ b_eq)`` per problem, ``(B, n, n)`` and ``(B, n)`` (``(λI, 0)`` without
    equality rows): the level's objective ``½(‖A_eq x - b_eq‖² + λ‖x‖²)`` is ``½ xᵀ M x - gᵀ x`` +
    const. Without equality rows the arrays returned are read-only views of shared ones."""
    if not level.m_eq:
        return _constants(n, float(regularization), level.batch_size or 1)
    lam_eye, _ = _constants(n, float(regularization), 1)
    lam_eye = lam_eye[0]
    A, b = level.A_eq, level.b_eq
    At = A.transpose(0, 2, 1)
    with np.errstate(over="ignore"):  # rows too large to square: the solver refuses them by name
        M = np.matmul(At, A)
        np.add(M, lam_eye, out=M)
        return M, np.matmul(At, b[:, :, None])[:, :, 0]


@functools.lru_cache(maxsize=64)
def _constants(n: int, regularization: float, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """``λI`` and ``0`` for ``batch`` problems, ``(batch, n, n)`` and ``(batch, n)`` read-only views."""
    lam_eye = regularization * np.eye(n)
    zeros = np.zeros(n)
    lam_eye.flags.writeable = zeros.flags.writeable = False
    return np.broadcast_to(lam_eye, (batch, n, n)), np.broadcast_to(zeros, (batch, n))


def unconstrained_optimum(
    level: LevelBatch, n: int, regularization: float, normal: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Minimisers of ``½(‖A_eq x - b_eq‖² + λ‖x‖²)`` with every inequality ignored, per problem.

    Returns ``x`` (``(B, n)``: ``(A_eqᵀA_eq + λI)⁻¹ A_eqᵀ b_eq``, ``0`` without equality rows) and
    ``found`` (``(B,)`` bool), False where that matrix is singular or nearly so (λ = 0 and a
    rank-deficient ``A_eq``: in floating point a condition number above :data:`SINGULAR_CONDITION`,
    where the solve returns an arbitrary, huge ``x`` instead of failing) or ``x`` is not finite; None
    instead of the array when the level has no equality rows and λ > 0 (every problem's ``x = 0``).
    ``normal`` may give :func:`normal_equations` already computed.
    """
    B = level.batch_size or 1
    if not level.m_eq:
        return np.zeros((B, n)), (None if regularization > 0.0 else np.zeros(B, dtype=bool))
    M, g = normal_equations(level, n, regularization) if normal is None else normal
    try:
        x = np.linalg.solve(M, g[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:  # one singular matrix fails the whole stack: solve them one by one
        x = np.zeros((B, n))
        found = np.zeros(B, dtype=bool)
        for i in range(B):
            try:
                x[i] = np.linalg.solve(M[i], g[i])
                found[i] = True
            except np.linalg.LinAlgError:
                pass
        return x, found & _all_rows(np.isfinite(x)) & _well_conditioned(M, regularization)
    return x, _all_rows(np.isfinite(x)) & _well_conditioned(M, regularization)


#: With λ = 0, ``A_eqᵀA_eq`` of a condition number above this counts as singular: its solve would
#: keep fewer than 4 of float64's 16 digits (the rows' own condition number is the square root).
SINGULAR_CONDITION = 1e12


def _well_conditioned(M: np.ndarray, regularization: float) -> np.ndarray | bool:
    """``(B,)``: whether each ``M`` is far from singular; always with λ > 0 (``M ⪰ λI``)."""
    if regularization > 0.0:
        return True
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.linalg.cond(M) < SINGULAR_CONDITION


def is_feasible(x: np.ndarray, level: LevelBatch, frozen: Sequence[FrozenBlock]) -> np.ndarray:
    """Per problem (``(B,)`` bool): ``A_ineq x <= b_ineq`` and ``lo <= F x <= hi`` for every frozen block.

    Where true, ``x`` with ``w = 0`` is the level's optimum: the level's QP is convex and its
    unconstrained minimiser (see :func:`unconstrained_optimum`) is feasible.
    """
    feasible = _all_rows(product(level.A_ineq, x) <= level.b_ineq) if level.m_ineq else None
    for F, lo, hi in frozen:
        if feasible is not None and not feasible.any():
            break  # no problem left to test
        Fx = product(F, x)
        inside = _all_rows(Fx <= hi)
        if not (isinstance(lo, float) and lo == -np.inf):
            inside &= _all_rows(Fx >= lo)
        feasible = inside if feasible is None else feasible & inside
    return np.ones(x.shape[0], dtype=bool) if feasible is None else feasible


def _all_rows(test: np.ndarray) -> np.ndarray:
    """``test.all(axis=1)`` without numpy's Python wrapper around the reduction."""
    return np.logical_and.reduce(test, axis=1)
