"""Closed-form shortcut: a level whose unconstrained minimiser is feasible needs no QP."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .frozen import FrozenBlock
from .level import Level


def unconstrained_optimum(level: Level, n: int, regularization: float) -> np.ndarray | None:
    """Minimiser of ``½(‖A_eq x - b_eq‖² + λ‖x‖²)`` with every inequality ignored.

    Returns ``(A_eqᵀA_eq + λI)⁻¹ A_eqᵀ b_eq`` (``0`` without equality rows), or ``None``
    when that matrix is singular (λ = 0 and rank-deficient ``A_eq``).
    """
    if not level.m_eq:
        return np.zeros(n) if regularization > 0.0 else None
    A, b = level.A_eq, level.b_eq
    M = A.T @ A
    M.flat[:: n + 1] += regularization
    try:
        x = np.linalg.solve(M, A.T @ b)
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
        if not ((Fx <= hi).all() and (Fx >= lo).all()):
            return False
    return True
