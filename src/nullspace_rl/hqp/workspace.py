"""One level's QP: its preallocated arrays for a batch of problems and each problem's solver, reused
across calls of equal shape.

:class:`LevelArrays` holds the level's arrays for the whole batch and fills them at once; each
problem's workspace solves its own views of them with one of two backends: :class:`LevelWorkspace`
(PIQP, interior point, the default) or :class:`DaqpWorkspace` (DAQP, dual active set).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import piqp

from .frozen import FrozenBlock
from .level import LevelBatch


class LevelArrays:
    """The QP arrays of one level for up to ``capacity`` problems of a batch (see :class:`_Workspace`),
    filled for the whole batch at once.

    ``H`` ``(capacity, n+m, n+m)``, ``c`` ``(capacity, n+m)``, ``G`` ``(capacity, k+m, n+m)``,
    ``h_l``, ``h_u`` ``(capacity, k+m)``; the parts that do not depend on the problem (``I`` on the
    slacks, ``-I`` on their rows, ``-inf`` below the level's own rows) are written once. A batch of
    ``B <= capacity`` problems uses the first ``B``. ``order`` is the memory order of each problem's
    ``H[i]`` and ``G[i]`` (``"F"`` for PIQP, ``"C"`` for DAQP), so that a problem's solver reads its
    view without a copy.
    """

    __slots__ = ("key", "capacity", "n", "m", "k", "H", "c", "G", "h_l", "h_u")

    def __init__(self, capacity: int, n: int, m: int, k: int, key: Any, order: str):
        self.key, self.capacity, self.n, self.m, self.k = key, capacity, n, m, k
        nz = n + m
        self.H = _stacked(capacity, (nz, nz), order)
        self.H[:, n:, n:] = np.eye(m)
        self.c = np.zeros((capacity, nz))
        self.G = _stacked(capacity, (k + m, nz), order)
        self.G[:, k:, n:] = -np.eye(m)
        self.h_l = np.full((capacity, k + m), -np.inf)
        self.h_u = np.zeros((capacity, k + m))

    def load(self, normal: tuple[np.ndarray, np.ndarray], frozen: Sequence[FrozenBlock], level: LevelBatch) -> None:
        """Write every problem's data of a batch into the first ``B`` problems' arrays (``B`` the
        batch size of ``normal``; shapes must match ``key``).

        ``normal`` is ``(A_eqᵀA_eq + λI, A_eqᵀ b_eq)`` (see
        :func:`~nullspace_rl.hqp.unconstrained.normal_equations`), ``frozen`` the blocks of the
        ``k`` frozen rows ``lo <= F x <= hi``, ``level`` the level whose own ``m`` inequality rows
        this QP holds.
        """
        n, k = self.n, self.k
        Hxx, g = normal
        B = g.shape[0]
        np.negative(g, out=self.c[:B, :n])
        self.H[:B, :n, :n] = Hxx
        r = 0
        for F, lo, hi in frozen:
            r1 = r + F.shape[1]
            self.G[:B, r:r1, :n] = F
            self.h_l[:B, r:r1] = lo
            self.h_u[:B, r:r1] = hi
            r = r1
        if self.m:
            self.G[:B, k:, :n] = level.A_ineq
            self.h_u[:B, k:] = level.b_ineq


def _stacked(count: int, shape: tuple[int, int], order: str) -> np.ndarray:
    """Zeros of shape ``(count, *shape)`` whose every ``[i]`` is contiguous in ``order``."""
    if order == "C":
        return np.zeros((count, *shape))
    return np.zeros((*shape, count), order="F").transpose(2, 0, 1)


class _Workspace:
    """The QP of one problem's level on decision variables ``z = [x, w]``.

    With ``n`` variables ``x``, ``m`` own inequality rows (slacks ``w``) and ``k`` frozen
    rows ``lo <= F x <= hi`` of the levels above::

        min_z  ½ zᵀ H z + cᵀ z     s.t.  h_l <= G z <= h_u
        H = [[A_eqᵀA_eq + λI, 0], [0, I]]        c = [-A_eqᵀ b_eq, 0]
        G = [[F, 0], [A_ineq, -I]]               h_l = [lo, -inf],  h_u = [hi, b_ineq]

    i.e. ``½(‖w‖² + ‖A_eq x - b_eq‖² + λ‖x‖²)`` up to a constant: the equality slack
    ``A_eq x - b_eq`` is eliminated into the objective. The arrays are problem ``i``'s views of a
    :class:`LevelArrays` (:meth:`bind`). The solver is set up once and then only updated while
    ``key`` (the row counts of this level and of the levels above) is unchanged.
    """

    __slots__ = ("key", "n", "arrays", "H", "c", "G", "h_l", "h_u", "retry_settings",
                 "iterations", "retried", "_ready")

    def __init__(self, arrays: LevelArrays, i: int, retry_settings: Mapping[str, Any] | None):
        self.key, self.n = arrays.key, arrays.n
        self.retry_settings = dict(retry_settings or {})
        self.iterations = 0
        self.retried = False
        self._ready = False
        self.bind(arrays, i)

    def bind(self, arrays: LevelArrays, i: int) -> None:
        """Use problem ``i``'s views of ``arrays`` (of this workspace's ``key``) from now on."""
        if arrays.key != self.key:
            raise ValueError(f"level arrays of shape key {arrays.key} for a workspace of key {self.key}")
        self.arrays = arrays
        self.H, self.c, self.G, self.h_l, self.h_u = arrays.H[i], arrays.c[i], arrays.G[i], arrays.h_l[i], arrays.h_u[i]


class LevelWorkspace(_Workspace):
    """One level's QP (see :class:`_Workspace`) solved by PIQP's ``DenseSolver``."""

    __slots__ = ("solver",)

    #: Memory order of ``H`` and ``G`` that PIQP's ``DenseSolver`` reads without a copy.
    order = "F"

    def __init__(
        self,
        arrays: LevelArrays,
        i: int,
        settings: Mapping[str, Any],
        retry_settings: Mapping[str, Any] | None = None,
    ):
        super().__init__(arrays, i, retry_settings)
        self.solver = _piqp_solver(settings)

    @staticmethod
    def outcome(status: piqp.Status) -> tuple[bool, str]:
        """``(solved, status name)`` of a status returned by :meth:`solve`."""
        return status == piqp.PIQP_SOLVED, status.name

    def solve(self) -> piqp.Status:
        """Run PIQP: ``setup`` the first time or after a failure, ``update`` otherwise.

        A failed attempt is retried once from a fresh ``setup`` with ``retry_settings``
        applied (the solver's own settings are restored afterwards).
        """
        status, self.iterations, self.retried = _run_piqp(self, self.solver, update=self._ready)
        # After a failure PIQP's internal state is not trusted: set up afresh next time.
        self._ready = status == piqp.PIQP_SOLVED
        return status

    @property
    def x(self) -> np.ndarray:
        """The ``x`` part of the last solution."""
        return self.solver.result.x[: self.n]


def _piqp_solver(settings: Mapping[str, Any]) -> piqp.DenseSolver:
    solver = piqp.DenseSolver()
    for name, value in settings.items():
        setattr(solver.settings, name, value)
    return solver


def _run_piqp(ws: _Workspace, s: piqp.DenseSolver, update: bool) -> tuple[piqp.Status, int, bool]:
    """Solve ``ws``'s arrays with ``s`` (``update`` or a fresh ``setup``), retrying once from a fresh
    setup with ``ws.retry_settings`` after a failure. Returns ``(status, iterations, retried)``."""
    if update:
        s.update(P=ws.H, c=ws.c, G=ws.G, h_l=ws.h_l, h_u=ws.h_u)
    else:
        s.setup(ws.H, ws.c, None, None, ws.G, ws.h_l, ws.h_u)
    status = s.solve()
    iterations = s.result.info.iter
    retried = status != piqp.PIQP_SOLVED and bool(ws.retry_settings)
    if retried:
        saved = {name: getattr(s.settings, name) for name in ws.retry_settings}
        for name, value in ws.retry_settings.items():
            setattr(s.settings, name, value)
        s.setup(ws.H, ws.c, None, None, ws.G, ws.h_l, ws.h_u)
        status = s.solve()
        iterations += s.result.info.iter
        for name, value in saved.items():
            setattr(s.settings, name, value)
    return status, iterations, retried


#: DAQP exit flags (``> 0`` is a solution).
DAQP_STATUS = {
    1: "DAQP_OPTIMAL",
    2: "DAQP_SOFT_OPTIMAL",
    -1: "DAQP_INFEASIBLE",
    -2: "DAQP_CYCLING",
    -3: "DAQP_UNBOUNDED",
    -4: "DAQP_ITERLIMIT",
    -5: "DAQP_NONCONVEX",
    -6: "DAQP_OVERDETERMINED_INITIAL",
}


class DaqpWorkspace(_Workspace):
    """One level's QP (see :class:`_Workspace`) solved by DAQP (dual active set), PIQP as fallback.

    The DAQP model is set up once per shape and then updated; an update keeps the previous
    solve's active set as the starting guess (a warm start; the optimum of the strictly convex QP
    does not depend on it). When DAQP fails (rarely, on ill-conditioned stacks with thin frozen
    bands; it reports them infeasible) the same arrays are solved by PIQP with
    ``fallback_settings``, retried once with ``retry_settings`` as in :class:`LevelWorkspace`;
    ``retried`` is then True.
    """

    __slots__ = ("model", "sense", "fallback_settings", "_fallback", "_x")

    #: Memory order of ``H`` and ``G`` that DAQP reads without a copy.
    order = "C"

    def __init__(
        self,
        arrays: LevelArrays,
        i: int,
        settings: Mapping[str, Any],
        retry_settings: Mapping[str, Any] | None = None,
        fallback_settings: Mapping[str, Any] | None = None,
    ):
        import daqp

        super().__init__(arrays, i, retry_settings)
        self.model = daqp.Model()
        self.model.settings = dict(settings)
        self.sense = np.zeros(arrays.k + arrays.m, dtype=np.int32)
        self.fallback_settings = dict(fallback_settings or {})
        self._fallback: piqp.DenseSolver | None = None
        self._x = np.zeros(arrays.n)

    @staticmethod
    def outcome(status) -> tuple[bool, str]:
        """``(solved, status name)``: a DAQP exit flag (``> 0`` solved) or a PIQP status."""
        if isinstance(status, piqp.Status):
            return LevelWorkspace.outcome(status)
        return status > 0, DAQP_STATUS.get(int(status), f"DAQP_EXITFLAG_{int(status)}")

    def solve(self):
        """Run DAQP (``setup`` the first time or after a failure, else ``update``); on failure, PIQP.

        A level without any constraint row (no inequality of its own, nothing frozen above) is set up
        anew every time: DAQP's ``update`` fails on an empty constraint matrix.

        Returns DAQP's exit flag, or PIQP's status when it was used.
        """
        model = self.model
        if self._ready and self.G.shape[0]:
            flag = model.update(H=self.H, f=self.c, A=self.G, bupper=self.h_u, blower=self.h_l)
        else:
            self.sense[:] = 0  # no active set to start from
            flag = model.setup(self.H, self.c, self.G, self.h_u, self.h_l, self.sense)[0]
        self.iterations = 0
        if flag >= 0:
            x, _, flag, info = model.solve()
            self.iterations = info["iterations"]
            if flag > 0:
                self._x = x[: self.n]
        # After a failure DAQP's state (its active set) is not trusted: set up afresh next time.
        self._ready = flag > 0
        self.retried = flag <= 0
        if flag > 0:
            return flag
        if self._fallback is None:
            self._fallback = _piqp_solver(self.fallback_settings)
        status, iterations, _ = _run_piqp(self, self._fallback, update=False)
        self.iterations += iterations
        if status == piqp.PIQP_SOLVED:
            self._x = self._fallback.result.x[: self.n].copy()
        return status

    @property
    def x(self) -> np.ndarray:
        """The ``x`` part of the last solution."""
        return self._x
