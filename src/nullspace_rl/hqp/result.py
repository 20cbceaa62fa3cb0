"""Result of one hierarchical solve."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLVED = "solved"
EMPTY = "empty"  # level without rows: nothing to solve, x unchanged
SKIPPED = "skipped"  # not attempted because a higher level failed
NON_FINITE = "non_finite"  # the solver reported success but returned NaN/inf


@dataclass(frozen=True, slots=True)
class HQPResult:
    """Outcome of :meth:`HierarchicalQP.solve` on levels ``0..P-1`` (0 = highest priority).

    Attributes:
        x: Solution after the last level that solved, shape ``(n,)``. It satisfies every
            level up to that one at its optimal slack. ``None`` when a level failed before
            any level with rows solved (level 0, or one below only empty levels).
            With no levels (or only empty levels) it is ``0``, the minimiser of ``λ‖x‖²``.
        slacks: One entry per level, inequality rows first then equality rows, evaluated
            at that level's optimum ``x_p``: ``max(0, A_ineq x_p - b_ineq)`` and
            ``A_eq x_p - b_eq``. An empty level gives an empty array; the failed level
            and every level below it give ``None``.
        ok: Every level solved (empty levels count as solved).
        failed_level: Index of the first level the solver failed on, or ``None``.
        status: Per level: ``"solved"``, ``"empty"``, ``"skipped"``, ``"non_finite"`` or the
            PIQP status name of a failure (e.g. ``"PIQP_MAX_ITER_REACHED"``).
        iterations: Per level, the solver's iteration count (0 when not run).
    """

    x: np.ndarray | None
    slacks: list[np.ndarray | None]
    ok: bool
    failed_level: int | None
    status: tuple[str, ...]
    iterations: tuple[int, ...]

    @property
    def num_solved(self) -> int:
        """Number of leading levels solved (or empty); ``x`` is the optimum of the last of them."""
        return len(self.status) if self.failed_level is None else self.failed_level


@dataclass(frozen=True, slots=True)
class HQPBatchResult:
    """Outcome of :meth:`HierarchicalQP.solve_batch` on ``B`` problems of ``P`` levels.

    Problem ``i`` is what :meth:`HierarchicalQP.solve` returns for it (:meth:`element` gives that
    :class:`HQPResult`); as arrays:

    Attributes:
        x: ``(B, n)``; row ``i`` is problem ``i``'s solution after its last level that solved. NaN
            where ``has_x`` is False (no level with rows solved: there is no solution to use).
        has_x: ``(B,)`` bool, see ``x``.
        slacks: One ``(B, m_p)`` array per level, as :attr:`HQPResult.slacks`; NaN in the rows of a
            problem whose level ``p`` did not solve (the failed level and those below it).
        failed_level: ``(B,)`` int64, the first level that failed, or ``-1``.
        status: per problem the tuple of its levels' status names, as :attr:`HQPResult.status`.
        iterations: ``(B, P)`` int64, the solver's iterations per level (0 when not run).
    """

    x: np.ndarray
    has_x: np.ndarray
    slacks: list[np.ndarray]
    failed_level: np.ndarray
    status: tuple[tuple[str, ...], ...]
    iterations: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """``(B,)`` bool: every level of the problem solved (empty levels count as solved)."""
        return self.failed_level < 0

    def element(self, i: int) -> HQPResult:
        """Problem ``i``'s result as :meth:`HierarchicalQP.solve` gives it (views, not copies)."""
        failed = int(self.failed_level[i])
        solved = len(self.slacks) if failed < 0 else failed
        return HQPResult(
            x=self.x[i] if self.has_x[i] else None,
            slacks=[w[i] if p < solved else None for p, w in enumerate(self.slacks)],
            ok=failed < 0,
            failed_level=None if failed < 0 else failed,
            status=self.status[i],
            iterations=tuple(int(k) for k in self.iterations[i]),
        )
