"""Strict-priority hierarchical QP on plain numpy arrays (paper Sec. III, eq. 5-7).

Each level holds rows ``A_ineq x <= b_ineq`` and ``A_eq x = b_eq``; levels are solved in
priority order, each in the set left optimal by the levels above::

    from nullspace_rl.hqp import HierarchicalQP, Level

    qp = HierarchicalQP(n=3)
    res = qp.solve([Level(A_ineq=G, b_ineq=h), Level(A_eq=J, b_eq=e)])
    if res.ok:
        qdd = res.x

:meth:`HierarchicalQP.solve_batch` solves ``B`` such stacks of equal row counts at once
(:class:`LevelBatch`: the rows with a leading batch axis), each problem as ``solve`` would.

Only numpy, PIQP and DAQP are used; nothing here knows about robots.
"""

from .errors import HQPConfigError
from .level import Level, LevelBatch
from .result import HQPBatchResult, HQPResult
from .solver import SOLVERS, HierarchicalQP

__all__ = ["SOLVERS", "HierarchicalQP", "HQPBatchResult", "HQPConfigError", "HQPResult", "Level", "LevelBatch"]
