"""Constraints that keep a solved level at its optimal slack while lower levels are solved."""

from __future__ import annotations

import numpy as np

from .level import LevelBatch

# lo <= A x <= hi for a batch: A (B, r, n), hi (B, r); lo (B, r) or the scalar -inf.
FrozenBlock = tuple[np.ndarray, "np.ndarray | float", np.ndarray]


def freeze(
    level: LevelBatch, x: np.ndarray, inequality_band: float, equality_band: float, blocks: bool = True
) -> tuple[np.ndarray, list[FrozenBlock]]:
    """The slack of ``level`` at its optima ``x*`` (``(B, n)``) and the rows that hold it there (eq. 7).

    Returns ``w* = [max(0, A_ineq x* - b_ineq), A_eq x* - b_eq]`` (``(B, m)``) and, with
    ``s = max(1, |b|, |A x*|)`` per row, the blocks::

        A_ineq x <= b_ineq + w*_ineq + inequality_band * s    (= max(A_ineq x*, b_ineq) + ...)
        |A_eq x - A_eq x*| <= equality_band * s                (a thin band, not an equality)

    The bands keep an interior for the next interior-point solve; scaling them by ``s``
    makes them relative for rows larger than 1. A zero row constrains nothing; it gets the
    vacuous bound ``|0| <= 1`` instead of a near-zero one that stalls the solver.
    ``blocks=False`` (for the last level) computes the slack only and returns no blocks.
    """
    out: list[FrozenBlock] = []
    slacks = []
    if level.m_ineq:
        A, b = level.A_ineq, level.b_ineq
        Ax = product(A, x)
        h = np.maximum(Ax, b)
        slacks.append(h - b)
        if blocks:
            hi = h + inequality_band * _scale(Ax, b)
            _vacuous(A, hi, 1.0)
            out.append((A, -np.inf, hi))
    if level.m_eq:
        A, b = level.A_eq, level.b_eq
        Ax = product(A, x)
        slacks.append(Ax - b)
        if blocks:
            band = equality_band * _scale(Ax, b)
            _vacuous(A, band, 1.0)
            out.append((A, Ax - band, Ax + band))
    return (slacks[0] if len(slacks) == 1 else np.concatenate(slacks, axis=1)), out


def product(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A[i] @ x[i]`` for every ``i``: ``(B, m)`` from ``A`` ``(B, m, n)`` and ``x`` ``(B, n)``.

    numpy's stacked ``matmul`` computes each product as the unbatched ``A[i] @ x[i]`` does, to the
    last bit (``einsum`` does not); numpy does not promise it, ``tests/test_hqp_batch.py`` checks it."""
    return np.matmul(A, x[:, :, None])[:, :, 0]


def _scale(Ax: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``max(1, |b|, |A x|)`` per row."""
    s = np.abs(Ax)
    np.maximum(s, np.abs(b), out=s)
    return np.maximum(s, 1.0, out=s)


def _vacuous(A: np.ndarray, bound: np.ndarray, value: float) -> None:
    """Set ``bound`` to ``value`` on the zero rows of ``A``."""
    nonzero = np.logical_or.reduce(A, axis=2)  # A.any(axis=2), without its Python wrapper
    if not np.logical_and.reduce(nonzero, axis=None):
        bound[~nonzero] = value
