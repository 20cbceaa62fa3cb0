"""Strict-priority hierarchical QP (paper eq. 5-7), one PIQP (or DAQP) solve per level."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
import piqp

from .errors import HQPConfigError
from .frozen import FrozenBlock, freeze
from .level import Level, LevelBatch
from .result import EMPTY, NON_FINITE, SKIPPED, SOLVED, HQPBatchResult, HQPResult
from .unconstrained import is_feasible, normal_equations, unconstrained_optimum
from .workspace import DaqpWorkspace, LevelArrays, LevelWorkspace

logger = logging.getLogger(__name__)

# A more cautious step and no Ruiz scaling: rescued every stalled level seen in testing.
DEFAULT_RETRY_SETTINGS: Mapping[str, Any] = MappingProxyType({"tau": 0.95, "preconditioner_iter": 0})
#: The QP backends (``solver=``).
SOLVERS = ("piqp", "daqp")


def _non_negative(name: str, value) -> float:
    """``value`` as a float; HQPConfigError unless it is a finite number >= 0."""
    if not _is_real(value) or value < 0:
        raise HQPConfigError(f"HierarchicalQP: {name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _flag(name: str, value) -> bool:
    """``value`` as a bool; HQPConfigError unless it is True or False (numpy's included)."""
    if not isinstance(value, (bool, np.bool_)):
        raise HQPConfigError(f"HierarchicalQP: {name} must be True or False, got {value!r}")
    return bool(value)


class _Checked:
    """An instance attribute checked at every assignment: ``check(name, value)`` returns the value
    stored (under the attribute's own name in the instance's ``__dict__``) or raises."""

    def __init__(self, check):
        self.check = check

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        try:
            return obj.__dict__[self.name]
        except KeyError:
            raise AttributeError(f"{type(obj).__name__!r} object has no attribute {self.name!r}") from None

    def __set__(self, obj, value) -> None:
        obj.__dict__[self.name] = self.check(self.name, value)


class HierarchicalQP:
    r"""Solve a stack of levels in strict priority order (level 0 first).

    Level ``p`` solves, over ``x`` (``n`` variables) and inequality slacks ``w``::

        min  ½(‖w‖² + ‖A_eq_p x - b_eq_p‖² + λ‖x‖²)
        s.t. A_ineq_p x - w <= b_ineq_p
             A_ineq_i x <= b_ineq_i + w_i* + inequality_band·s          (i < p)
             |A_eq_i x - (b_eq_i + w_i*)| <= equality_band·s            (i < p)

    This is paper eq. 7 with the equality slack ``w_eq = A_eq x - b_eq`` eliminated into
    the objective. Higher levels are frozen at their optimal slacks ``w_i*``; the bands
    (``s = max(1, |b|, |A x*|)`` per row, see :func:`~nullspace_rl.hqp.frozen.freeze`)
    turn a frozen equality into two inequalities and give active frozen inequalities a
    little room, so every QP keeps an interior: an exact freeze on top of active limit
    rows makes the interior-point solver fail. A higher level's residual may thus grow
    by at most its band in the solutions of the levels below.

    Because ``λ‖x‖²`` is part of every level, a level trades a tiny slack for a smaller
    ``x``: a pure inequality level that is feasible but does not contain ``x = 0`` is
    met only up to ``w ≈ λ‖x‖`` (paper eq. 7 as written).

    Tolerances: the component of ``x`` fixed only by ``λ‖x‖²`` is accurate to about
    (solver tolerance) / λ, so PIQP runs with ``eps_abs = eps_rel = 1e-11`` and equal
    duality-gap tolerances (≈ 2e-7 on that component for λ = 5e-5 by that estimate; measured
    against DAQP's exact solutions, PIQP's ``x`` is off by up to 1.8e-6 on the Panda stacks and
    4.8e-6 on the planar3 ones, ``scripts/bench_qp_solvers.py``, single states more). Every level's
    objective is a sum of squares, so the QP is never unbounded, and the frozen rows
    always contain the previous optimum, so it is never infeasible: PIQP's infeasibility
    tests are switched off in effect (``eps_*_inf = 1e-14``); with λ = 5e-5 the default
    unboundedness test wrongly fires. PIQP starts with larger proximal weights
    (``delta_init = 1e-2``, ``rho_init = 1e-4``), which removed stalls on stacks with
    pinned or duplicated rows; a failed level is retried once from a fresh setup with
    ``retry_settings``.

    ``solver="daqp"`` solves the same QPs with DAQP, a dual active-set method (exact up to
    rounding: on the controller's stacks its solutions agree with a PIQP run at 1e-13 to within
    that run's error, where the default PIQP tolerances leave ~1e-5), run with
    ``primal_tol = eps_abs`` and ``dual_tol = eps_rel`` and warm-started from the previous
    solve's active set. When DAQP fails on a level (seen about once in a thousand random
    degenerate stacks, reported as infeasible), that level is solved by PIQP as above.

    One solver is kept per level (per level of each position in a batch, :meth:`solve` being
    position 0's) and only updated while that level's row counts and those of the levels above
    are unchanged; DAQP's warm start is thus the active set of the problem solved at the same
    position before. A failed
    level (status not solved, or non-finite x) stops the solve: ``x`` is the last solved level's
    optimum, or ``None`` if no level with rows solved before it (level 0 failed, or every level
    above it is empty); :attr:`failure_count` is incremented and one warning logged.

    ``regularization``, ``equality_band``, ``inequality_band``, ``shortcut`` and ``log_failures``
    are attributes that may be assigned after construction: each is checked at every assignment as
    the constructor checks it (HQPConfigError naming it and the value), and the next solve uses it.
    ``n`` is read-only: the levels' solvers are sized for it, another ``n`` needs another
    HierarchicalQP (as do another backend or backend settings).

    Args:
        n: Number of decision variables.
        regularization: λ >= 0, weight of ``½λ‖x‖²`` at every level.
        equality_band: Half-width (>= 0) of a frozen equality row, for rows of size <= 1.
        inequality_band: Allowance (>= 0) on a frozen inequality row, for rows of size <= 1.
        eps_abs, eps_rel: PIQP residual and duality-gap tolerances (DAQP: primal and dual
            tolerances).
        max_iter: PIQP iteration limit per attempt (DAQP keeps its own ``iter_limit`` unless
            ``solver_settings`` sets it).
        shortcut: Try a level's closed-form unconstrained minimiser first; when it
            satisfies the level's and the frozen rows it is the exact optimum (``w = 0``)
            and PIQP is not called (``iterations`` 0). Typical for a limit level far from
            its limits, or a task the limits do not block. Not tried once a level with
            equality rows is frozen: its thin band is then almost never met by chance. With
            ``solver="daqp"`` only tried on levels without equality rows (``x = 0``).
        solver_settings: Further settings of the backend by name (override the above): PIQP
            settings, or DAQP settings with ``solver="daqp"``.
        retry_settings: PIQP settings of the one retry after a PIQP failure; ``None`` or ``{}``
            for no retry.
        solver: ``"piqp"`` (default) or ``"daqp"`` (with PIQP as the fallback).
        log_failures: log a warning for each failed solve (off for a caller that logs its own, as
            :class:`~nullspace_rl.control.HierarchicalController` does with the result's status).

    Raises:
        HQPConfigError: a parameter out of its range or of the wrong type, ``solver_settings`` or
            ``retry_settings`` not a mapping with string keys, or a setting the backend refuses.
    """

    regularization = _Checked(_non_negative)
    equality_band = _Checked(_non_negative)
    inequality_band = _Checked(_non_negative)
    shortcut = _Checked(_flag)
    log_failures = _Checked(_flag)

    def __init__(
        self,
        n: int,
        regularization: float = 5e-5,
        equality_band: float = 1e-5,
        inequality_band: float = 1e-6,
        *,
        eps_abs: float = 1e-11,
        eps_rel: float = 1e-11,
        max_iter: int = 100,
        shortcut: bool = True,
        solver_settings: Mapping[str, Any] | None = None,
        retry_settings: Mapping[str, Any] | None = DEFAULT_RETRY_SETTINGS,
        solver: str = "piqp",
        log_failures: bool = True,
    ):
        if solver not in SOLVERS:
            raise HQPConfigError(f"HierarchicalQP: solver must be one of {list(SOLVERS)}, got {solver!r}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise HQPConfigError(f"HierarchicalQP: n must be a positive integer, got {n!r}")
        self._n = int(n)
        self.regularization = regularization
        self.equality_band = equality_band
        self.inequality_band = inequality_band
        for name, value in (("eps_abs", eps_abs), ("eps_rel", eps_rel)):
            if not _is_real(value) or value <= 0:
                raise HQPConfigError(f"HierarchicalQP: {name} must be a finite number > 0, got {value!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise HQPConfigError(f"HierarchicalQP: max_iter must be a positive integer, got {max_iter!r}")
        self.shortcut = shortcut
        self.log_failures = log_failures
        solver_settings = _settings_dict(solver_settings, "solver_settings")
        retry_settings = _settings_dict(retry_settings, "retry_settings")
        self._solver = solver
        piqp_settings = {
            "eps_abs": eps_abs,
            "eps_rel": eps_rel,
            "eps_duality_gap_abs": eps_abs,
            "eps_duality_gap_rel": eps_rel,
            "eps_dual_inf": 1e-14,
            "eps_primal_inf": 1e-14,
            "delta_init": 1e-2,
            "rho_init": 1e-4,
            "max_iter": max_iter,
        }
        if solver == "piqp":
            self._settings: dict[str, Any] = {**piqp_settings, **solver_settings}
            self._fallback_settings: dict[str, Any] | None = None
        else:
            self._settings = {"primal_tol": eps_abs, "dual_tol": eps_rel, **solver_settings}
            self._fallback_settings = piqp_settings
        self._retry_settings: dict[str, Any] = retry_settings
        _check_settings(solver, self._settings, "solver_settings")
        _check_settings("piqp", self._retry_settings, "retry_settings")
        self.failure_count = 0  # solves with a failed level
        self.retry_count = 0  # levels that needed the retry
        self._workspaces: list[list[LevelWorkspace | None]] = []  # per problem of a batch, per level
        self._arrays: list[LevelArrays | None] = []  # per level: the QP arrays of the batch's problems

    def solve(self, levels: Sequence[Level]) -> HQPResult:
        """Solve ``levels`` (index 0 = highest priority) one after another.

        Returns:
            :class:`HQPResult`; ``x`` is the optimum of the last level solved.

        Raises:
            HQPConfigError: an item is not a :class:`Level`, a level's ``A`` does not
                have ``n`` columns, or a level's equality rows are too large to square in float64.
        """
        levels = list(levels)  # a generator would be used up by the check
        for p, level in enumerate(levels):
            if not isinstance(level, Level):
                raise HQPConfigError(f"level {p}: expected a Level, got {type(level).__name__}")
            _check_columns(p, level.A_ineq, level.A_eq, self.n)  # here: a level's batch of one drops a pair without rows
        return self.solve_batch([level.batch() for level in levels], batch_size=1).element(0)

    def solve_batch(self, levels: Sequence[LevelBatch], batch_size: int | None = None) -> HQPBatchResult:
        """Solve ``B`` hierarchical QPs of the same row counts, level by level for all of them.

        Problem ``i`` is solved exactly as :meth:`solve` solves ``[level.element(i) for level in
        levels]`` (the same arithmetic, bit for bit), each with solvers of its own: the batch's
        closed-form shortcuts, slacks and frozen rows are computed for all problems at once, and only
        the problems whose level needs a QP call the backend, one after another.

        ``batch_size`` (``B``) is needed only when no level has rows; otherwise it is read from the
        levels and, if given, checked against them.

        Raises:
            HQPConfigError: an item is not a :class:`LevelBatch`, a level's ``A`` does not have
                ``n`` columns, the levels' batch sizes differ (from each other or ``batch_size``),
                ``batch_size`` or the levels' batch size is not a positive integer, no level has
                rows and ``batch_size`` is not given, or a level's equality rows are too large to
                square in float64 (``A_eqᵀA_eq``, ``A_eqᵀb_eq``). All of it is checked before any
                level is solved.
        """
        levels = list(levels)
        B = self._check_batch(levels, batch_size)
        n, lam = self.n, self.regularization
        num = len(levels)
        while len(self._workspaces) < B:
            self._workspaces.append([])
        x = np.zeros((B, n))  # the last solved level's optima; 0 (the minimiser of λ‖x‖²) while no level has rows
        failed_level = np.empty(B, dtype=np.int64)
        failed_level.fill(-1)
        failures: dict[int, str] = {}  # problem -> status of its failed level
        active = None  # once a problem failed: the problems that have not
        slacks: list[np.ndarray] = []
        iterations = np.zeros((B, num), dtype=np.int64)
        frozen: list[FrozenBlock] = []
        k = 0  # frozen rows so far
        key: tuple = ()  # row counts of the levels so far: a level's QP shape
        band_frozen = False
        normals = _checked_normal_equations(levels, n, lam)  # every level's, before any solver runs
        for p, level in enumerate(levels):
            m_ineq, m_eq = level.m_ineq, level.m_eq
            key += ((m_ineq, m_eq),)
            if m_ineq == 0 and m_eq == 0:
                slacks.append(np.zeros((B, 0)))
                continue
            normal = normals[p]
            # Once a band is frozen, an unconstrained optimum inside it would be a coincidence.
            # With DAQP, a level with equality rows goes straight to the solver: an active-set solve
            # from the last active set costs less than the linear solve and test of the shortcut,
            # and gives the same optimum.
            try_shortcut = self.shortcut and not band_frozen and not (m_eq and self._solver == "daqp")
            if try_shortcut:
                x_p, found = unconstrained_optimum(level, n, lam, normal)
                feasible = is_feasible(x_p, level, frozen)
                needs_qp = ~feasible if found is None else ~(found & feasible)
                todo = (needs_qp if active is None else needs_qp & active).nonzero()[0].tolist()
            else:
                x_p = np.empty((B, n))
                todo = list(range(B)) if active is None else active.nonzero()[0].tolist()
            if todo:
                arrays = self._level_arrays(p, B, m_ineq, k, key)
                arrays.load(normal, frozen, level)
                failed: dict[int, str] = {}  # problem -> status of its failed solve
                for i in todo:
                    ws = self._workspace(i, p, arrays)
                    solved, name = ws.outcome(ws.solve())
                    iterations[i, p] = ws.iterations
                    self.retry_count += ws.retried
                    if solved:
                        x_p[i] = ws.x
                    else:
                        failed[i] = name
                # One test for the batch; the rows of problems not solved here may trip it too.
                if not np.logical_and.reduce(np.isfinite(x_p), axis=None):
                    for i in todo:
                        if not np.isfinite(x_p[i]).all():
                            failed.setdefault(i, NON_FINITE)
                if failed:
                    if active is None:
                        active = np.ones(B, dtype=bool)
                    for i, name in failed.items():
                        failures[i] = name
                        failed_level[i] = p
                        active[i] = False
            if active is None:
                x = x_p
            else:
                x[active] = x_p[active]
            # The last level's rows bound nothing below it: its slack only.
            slack, blocks = freeze(level, x, self.inequality_band, self.equality_band, blocks=p < num - 1)
            if active is not None:
                slack[~active] = np.nan
            slacks.append(slack)
            frozen += blocks
            k += m_ineq + m_eq
            band_frozen = band_frozen or m_eq > 0
        solved_row = tuple(EMPTY if level.is_empty else SOLVED for level in levels)
        status = [solved_row] * B
        has_x = np.empty(B, dtype=bool)
        has_x.fill(True)
        for i, name in sorted(failures.items()):
            p = int(failed_level[i])
            status[i] = (*solved_row[:p], name, *(SKIPPED,) * (num - p - 1))
            self.failure_count += 1
            if all(level.is_empty for level in levels[:p]):
                has_x[i] = False  # no level with rows solved: there is no safe solution to fall back on
                x[i] = np.nan
            if self.log_failures:
                logger.warning(
                    "hierarchical QP: level %d of %d failed (%s after %d iterations)%s; failure %d",
                    p, num, name, iterations[i, p], f" in problem {i} of {B}" if B > 1 else "", self.failure_count,
                )
        return HQPBatchResult(x=x, has_x=has_x, slacks=slacks, failed_level=failed_level, status=tuple(status),
                              iterations=iterations)

    # n, the backend and its settings are fixed at construction, where they are checked: the levels'
    # solvers are set up with them once and then only updated. Another n, backend or settings need
    # another HierarchicalQP.
    @property
    def n(self) -> int:
        """Number of decision variables (read-only)."""
        return self._n

    @n.setter
    def n(self, value) -> None:
        raise AttributeError(f"HierarchicalQP.n is read-only (it is {self._n}, assigned {value!r}): the levels' "
                             "solvers are sized for it; another n needs another HierarchicalQP")

    @property
    def solver(self) -> str:
        """The QP backend, ``"piqp"`` or ``"daqp"``."""
        return self._solver

    @property
    def settings(self) -> Mapping[str, Any]:
        """The backend's settings (read-only)."""
        return MappingProxyType(self._settings)

    @property
    def retry_settings(self) -> Mapping[str, Any]:
        """PIQP's settings of the retry after a failure (read-only; empty: no retry)."""
        return MappingProxyType(self._retry_settings)

    @property
    def fallback_settings(self) -> Mapping[str, Any] | None:
        """With DAQP, PIQP's settings for a level DAQP fails on (read-only); None with PIQP."""
        return None if self._fallback_settings is None else MappingProxyType(self._fallback_settings)

    def __getstate__(self) -> dict:
        """For pickling and ``copy.deepcopy``: everything but the levels' solver objects (PIQP's and
        DAQP's cannot be pickled), which a copy sets up afresh at its first solve."""
        state = self.__dict__.copy()
        del state["_workspaces"], state["_arrays"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._workspaces, self._arrays = [], []  # set up afresh at the first solve

    def _check_batch(self, levels: Sequence[LevelBatch], batch_size: int | None) -> int:
        """The batch size ``B`` of ``levels``, checked (see :meth:`solve_batch`)."""
        if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer))
                                       or batch_size < 1):
            raise HQPConfigError(f"HierarchicalQP: batch_size must be a positive integer, got {batch_size!r}")
        B = None if batch_size is None else int(batch_size)
        n = self.n
        for p, level in enumerate(levels):
            if not isinstance(level, LevelBatch):
                raise HQPConfigError(f"level {p}: expected a LevelBatch, got {type(level).__name__}")
            _check_columns(p, level.A_ineq, level.A_eq, n)
            if level.batch_size is not None:
                if B is not None and level.batch_size != B:
                    raise HQPConfigError(f"level {p}: batch size {level.batch_size}, expected {B}")
                B = level.batch_size
        if B is None:
            raise HQPConfigError("HierarchicalQP.solve_batch: no level has rows; give batch_size")
        if B < 1:
            raise HQPConfigError(f"HierarchicalQP.solve_batch: the levels hold {B} problems; a batch needs at least one")
        return B

    def _level_arrays(self, p: int, batch_size: int, m: int, k: int, key: tuple) -> LevelArrays:
        """Level ``p``'s QP arrays for ``batch_size`` problems: allocated anew when the QP's shape
        ``key`` changed or the batch is larger than any before at that shape (a smaller batch
        uses the first problems' arrays, so that batch sizes that vary keep one set)."""
        if len(self._arrays) <= p:
            self._arrays.extend([None] * (p + 1 - len(self._arrays)))
        arrays = self._arrays[p]
        if arrays is None or arrays.key != key or arrays.capacity < batch_size:
            order = DaqpWorkspace.order if self._solver == "daqp" else LevelWorkspace.order
            arrays = LevelArrays(batch_size, self.n, m, k, key, order)
            self._arrays[p] = arrays
        return arrays

    def _workspace(self, element: int, p: int, arrays: LevelArrays) -> LevelWorkspace:
        """Problem ``element``'s solver of level ``p`` on its part of ``arrays``: set up anew when the
        QP's shape changed, moved onto ``arrays`` (its solver kept) when only the batch size did."""
        mine = self._workspaces[element]
        if len(mine) <= p:
            mine.extend([None] * (p + 1 - len(mine)))
        ws = mine[p]
        if ws is None or ws.key != arrays.key:
            if self._solver == "daqp":
                ws = DaqpWorkspace(arrays, element, self._settings, self._retry_settings, self._fallback_settings)
            else:
                ws = LevelWorkspace(arrays, element, self._settings, self._retry_settings)
            mine[p] = ws
        elif ws.arrays is not arrays:
            ws.bind(arrays, element)
        return ws


def _checked_normal_equations(levels: Sequence[LevelBatch], n: int, lam: float) -> list:
    """Each level's :func:`normal_equations` (``None`` for a level without rows), after checking
    that no level's equality rows are too large to square in float64 (``A_eqᵀA_eq`` and
    ``A_eqᵀb_eq`` finite; the inequality rows' squares are checked where a level is made, see
    :class:`Level`). HQPConfigError naming the level otherwise, before any level is solved."""
    normals = []
    for p, level in enumerate(levels):
        if level.m_ineq == 0 and level.m_eq == 0:
            normals.append(None)
            continue
        normal = normal_equations(level, n, lam)
        if level.m_eq and not (np.isfinite(normal[0]).all() and np.isfinite(normal[1]).all()):
            raise HQPConfigError(f"level {p}: A_eqᵀA_eq or A_eqᵀb_eq overflows float64 (A_eq entries up to "
                                 f"{np.abs(level.A_eq).max():.3g}, b_eq up to {np.abs(level.b_eq).max():.3g}): "
                                 "scale the level's rows")
        normals.append(normal)
    return normals


def _check_columns(p: int, A_ineq: np.ndarray | None, A_eq: np.ndarray | None, n: int) -> None:
    """HQPConfigError unless level ``p``'s ``A`` arrays (``(m, cols)`` or ``(B, m, cols)``) have ``n``
    columns; a pair given as None (None, or stored as ``(0, 0)``) has none to check, but an ``A`` of
    no rows and other columns is refused."""
    for name, A in (("A_ineq", A_ineq), ("A_eq", A_eq)):
        if A is not None and A.shape[-1] != n and A.shape[-2:] != (0, 0):
            raise HQPConfigError(f"level {p}: {name} has {A.shape[-1]} columns, expected n={n}")


def _is_real(value) -> bool:
    """A finite real number (``bool`` is not one)."""
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
            and bool(np.isfinite(value)))


def _settings_dict(settings: Mapping[str, Any] | None, what: str) -> dict[str, Any]:
    """A copy of ``settings`` (``{}`` for None); HQPConfigError unless it is a Mapping with string keys."""
    if settings is None:
        return {}
    if not isinstance(settings, Mapping):
        raise HQPConfigError(f"HierarchicalQP: {what} must be a mapping of setting names to values, got "
                             f"{type(settings).__name__} {settings!r}")
    for name in settings:
        if not isinstance(name, str):
            raise HQPConfigError(f"HierarchicalQP: {what}: a setting's name must be a string, got {name!r} "
                                 f"({type(name).__name__})")
    return dict(settings)


def _check_settings(solver: str, settings: Mapping[str, Any], what: str) -> None:
    """Raise HQPConfigError unless every name is a setting of the backend accepting its value.

    PIQP checks its settings only when it solves: each setting (then all of them together) is tried
    on a one-variable QP, and one PIQP reports invalid is refused by name. DAQP takes any number
    without complaint (an infinite ``primal_tol`` makes it report violated rows as solved), so its
    settings are checked here: a finite number, an integer where DAQP's default is one (counts and
    switches), a tolerance (``*_tol``) not below 0; then they are set on a DAQP model. Non-finite
    numbers are refused for either backend."""
    if solver == "daqp":
        import daqp

        known = daqp.Model().settings
        for name, value in settings.items():
            if name not in known:
                raise HQPConfigError(f"HierarchicalQP: bad DAQP setting in {what}: {name}={value!r} (no such setting)")
            if not _is_real(value):
                raise HQPConfigError(f"HierarchicalQP: bad DAQP setting in {what}: {name}={value!r} (not a finite number)")
            if isinstance(known[name], int) and not isinstance(value, (int, np.integer)):
                raise HQPConfigError(f"HierarchicalQP: bad DAQP setting in {what}: {name}={value!r} (DAQP counts it "
                                     f"in whole numbers, default {known[name]})")
            if name.endswith("_tol") and value < 0:
                raise HQPConfigError(f"HierarchicalQP: bad DAQP setting in {what}: {name}={value!r} (a tolerance, >= 0)")
        try:
            daqp.Model().settings = dict(settings)
        except (TypeError, ValueError, OverflowError) as exc:
            raise HQPConfigError(f"HierarchicalQP: DAQP refuses the settings of {what}: {dict(settings)} ({exc})") from exc
        return
    for name, value in settings.items():
        if isinstance(value, (float, np.floating)) and not np.isfinite(value):
            raise HQPConfigError(f"HierarchicalQP: bad PIQP setting in {what}: {name}={value!r} (not finite)")
        try:
            valid = _piqp_accepts({name: value})
        except (AttributeError, TypeError) as exc:
            raise HQPConfigError(f"HierarchicalQP: bad PIQP setting in {what}: {name}={value!r} ({exc})") from exc
        if not valid:
            raise HQPConfigError(f"HierarchicalQP: bad PIQP setting in {what}: {name}={value!r} (PIQP refuses the value)")
    if settings and not _piqp_accepts(settings):
        raise HQPConfigError(f"HierarchicalQP: PIQP refuses the settings of {what} together: {dict(settings)}")


def _piqp_accepts(settings: Mapping[str, Any]) -> bool:
    """Whether PIQP solves ``min ½x², -1 <= x <= 1`` with ``settings`` without reporting them invalid."""
    probe = piqp.DenseSolver()
    for name, value in settings.items():
        setattr(probe.settings, name, value)
    probe.setup(np.eye(1), np.zeros(1), None, None, np.ones((1, 1)), -np.ones(1), np.ones(1))
    return probe.solve() != piqp.PIQP_INVALID_SETTINGS
