"""Closed-form shortcut: a level whose unconstrained minimiser is feasible needs no QP."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from .frozen import FrozenBlock
from .level import Level


def normal_equations(level: Level, n: int, regularization: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A_eqᵀA_eq + λI, A_eqᵀ b_eq)`` (``(λI, 0)`` without equality rows): the level's objective
    ``½(‖A_eq x - b_eq‖² + λ‖x‖²)`` is ``½ xᵀ M x - gᵀ x`` + const. Without equality rows the
    arrays returned are shared and read-only."""
    lam_eye, zeros = _constants(n, float(regularization))
    if not level.m_eq:
        return lam_eye, zeros
    A, b = level.A_eq, level.b_eq
    M = A.T @ A
    np.add(M, lam_eye, out=M)
    return M, A.T @ b


@functools.lru_cache(maxsize=16)
def _constants(n: int, regularization: float) -> tuple[np.ndarray, np.ndarray]:
    lam_eye = regularization * np.eye(n)
    zeros = np.zeros(n)
    lam_eye.flags.writeable = zeros.flags.writeable = False
    return lam_eye, zeros


def unconstrained_optimum(
    level: Level, n: int, regularization: float, normal: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray | None:
    """Minimiser of ``½(‖A_eq x - b_eq‖² + λ‖x‖²)`` with every inequality ignored.

    Returns ``(A_eqᵀA_eq + λI)⁻¹ A_eqᵀ b_eq`` (``0`` without equality rows), or ``None``
    when that matrix is singular (λ = 0 and rank-deficient ``A_eq``). ``normal`` may give
    :func:`normal_equations` already computed.
    """
    if not level.m_eq:
        return np.zeros(n) if regularization > 0.0 else None
    M, g = normal_equations(level, n, regularization) if normal is None else normal
    try:
        x = np.linalg.solve(M, g)
    except np.linalg.LinAlgError:
        return None
    return x if np.isfinite(x).all() else None


def is_feasible(x: np.ndarray, level: Level, frozen: Sequence[FrozenBlock]) -> bool:
    """True when ``A_ineq x <= b_ineq`` and ``lo <= F x <= hi`` for every frozen block.

    Then ``x`` with ``w = 0`` is the level's optimum: the level's QP is convex and its
    unconstrained minimiser (see :func:`unconstrained_optimum`) is feasible.
    """
    if level.m_ineq and not (level.A_ineq @ x <= level.b_ineq).all():
        return False
    for F, lo, hi in frozen:
        Fx = F @ x
        if not (Fx <= hi).all():
            return False
        if not (isinstance(lo, float) and lo == -np.inf) and not (Fx >= lo).all():
            return False
    return True
