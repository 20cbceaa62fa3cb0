"""PIQP solver and preallocated QP arrays for one level, reused across calls of equal shape."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import piqp

from .frozen import FrozenBlock
from .level import Level


class LevelWorkspace:
    """The QP of one level in PIQP form, on decision variables ``z = [x, w]``.

    With ``n`` variables ``x``, ``m`` own inequality rows (slacks ``w``) and ``k`` frozen
    rows ``lo <= F x <= hi`` of the levels above::

        min_z  ½ zᵀ H z + cᵀ z     s.t.  h_l <= G z <= h_u
        H = [[A_eqᵀA_eq + λI, 0], [0, I]]        c = [-A_eqᵀ b_eq, 0]
        G = [[F, 0], [A_ineq, -I]]               h_l = [lo, -inf],  h_u = [hi, b_ineq]

    i.e. ``½(‖w‖² + ‖A_eq x - b_eq‖² + λ‖x‖²)`` up to a constant: the equality slack
    ``A_eq x - b_eq`` is eliminated into the objective. The PIQP solver is set up once and
    then only updated while ``key`` (the row counts of this level and of the levels above)
    is unchanged; the arrays are allocated once per key and overwritten in place.
    """

    __slots__ = ("key", "n", "m", "k", "H", "c", "G", "h_l", "h_u", "solver", "retry_settings",
                 "iterations", "retried", "_ready")

    def __init__(
        self,
        n: int,
        m: int,
        k: int,
        key: Any,
        settings: Mapping[str, Any],
        retry_settings: Mapping[str, Any] | None = None,
    ):
        self.key, self.n, self.m, self.k = key, n, m, k
        self.retry_settings = dict(retry_settings or {})
        self.iterations = 0
        self.retried = False
        nz = n + m
        self.H = np.zeros((nz, nz), order="F")
        self.H[n:, n:] = np.eye(m)
        self.c = np.zeros(nz)
        self.G = np.zeros((k + m, nz), order="F")
        self.G[k:, n:] = -np.eye(m)
        self.h_l = np.full(k + m, -np.inf)
        self.h_u = np.zeros(k + m)
        self.solver = piqp.DenseSolver()
        for name, value in settings.items():
            setattr(self.solver.settings, name, value)
        self._ready = False

    def load(self, level: Level, frozen: Sequence[FrozenBlock], regularization: float) -> None:
        """Write this call's data into the preallocated arrays (shapes must match ``key``)."""
        n, k, c = self.n, self.k, self.c
        if level.m_eq:
            Hxx = level.A_eq.T @ level.A_eq
            np.matmul(level.b_eq, level.A_eq, out=c[:n])
            np.negative(c[:n], out=c[:n])
        else:
            Hxx = np.zeros((n, n))
            c[:n] = 0.0
        Hxx.flat[:: n + 1] += regularization
        self.H[:n, :n] = Hxx
        r = 0
        for F, lo, hi in frozen:
            r1 = r + F.shape[0]
            self.G[r:r1, :n] = F
            self.h_l[r:r1] = lo
            self.h_u[r:r1] = hi
            r = r1
        if self.m:
            self.G[k:, :n] = level.A_ineq
            self.h_u[k:] = level.b_ineq

    def solve(self) -> piqp.Status:
        """Run PIQP: ``setup`` the first time or after a failure, ``update`` otherwise.

        A failed attempt is retried once from a fresh ``setup`` with ``retry_settings``
        applied (the solver's own settings are restored afterwards).
        """
        s = self.solver
        if self._ready:
            s.update(P=self.H, c=self.c, G=self.G, h_l=self.h_l, h_u=self.h_u)
        else:
            s.setup(self.H, self.c, None, None, self.G, self.h_l, self.h_u)
        status = s.solve()
        self.iterations = s.result.info.iter
        self.retried = status != piqp.PIQP_SOLVED and bool(self.retry_settings)
        if self.retried:
            saved = {name: getattr(s.settings, name) for name in self.retry_settings}
            for name, value in self.retry_settings.items():
                setattr(s.settings, name, value)
            s.setup(self.H, self.c, None, None, self.G, self.h_l, self.h_u)
            status = s.solve()
            self.iterations += s.result.info.iter
            for name, value in saved.items():
                setattr(s.settings, name, value)
        # After a failure PIQP's internal state is not trusted: set up afresh next time.
        self._ready = status == piqp.PIQP_SOLVED
        return status

    @property
    def x(self) -> np.ndarray:
        """The ``x`` part of the last solution."""
        return self.solver.result.x[: self.n]
