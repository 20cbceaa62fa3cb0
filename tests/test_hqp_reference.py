"""Each level's optimal objective against an independent formulation solved by qpsolvers.

The reference keeps both slacks as variables (``A_eq x - w_eq = b_eq``), writes the frozen
rows of the higher levels itself (from the documented bands) and is solved by active-set
solvers (DAQP, quadprog): it shares no code with HierarchicalQP. Both are given the same
higher-level optima ``x_i*``, since the frozen set depends on them and its multipliers
can be large, which would amplify solver-tolerance differences in ``x_i*``.
"""

import numpy as np
import pytest

qpsolvers = pytest.importorskip("qpsolvers")

from hqp_backends import make_qp  # noqa: E402,F401  (fixture)

from nullspace_rl.hqp import Level  # noqa: E402

LAM, EQ_BAND, INEQ_BAND = 5e-5, 1e-5, 1e-6
# DAQP accepts 1e-6 constraint violations by default: too loose next to multipliers of ~100.
SETTINGS = {"daqp": {"primal_tol": 1e-12, "dual_tol": 1e-12}}


def reference_objective(levels, p, x_above, n, solver):
    """Optimal ½(‖w‖² + λ‖x‖²) of level p, or None if the solver gives up.

    min ½(‖w‖² + λ‖x‖²)  s.t.  A_ineq x - w_ineq <= b_ineq,  A_eq x - w_eq = b_eq  and, for
    every higher level i with optimum x_i*, with s = max(1, |b|, |A x_i*|) per row:
    A_ineq_i x <= max(A_ineq_i x_i*, b_ineq_i) + INEQ_BAND·s,  |A_eq_i (x - x_i*)| <= EQ_BAND·s.
    """
    G_rows, h_rows = [np.zeros((0, n))], [np.zeros(0)]
    for level, xi in zip(levels[:p], x_above):
        for A, b, band, two_sided in ((level.A_ineq, level.b_ineq, INEQ_BAND, False),
                                      (level.A_eq, level.b_eq, EQ_BAND, True)):
            if not len(b):
                continue
            Ax = A @ xi
            s = band * np.maximum(np.maximum(np.abs(b), np.abs(Ax)), 1.0)
            if two_sided:
                G_rows += [A, -A]
                h_rows += [Ax + s, -Ax + s]
            else:
                G_rows.append(A)
                h_rows.append(np.maximum(Ax, b) + s)
    level = levels[p]
    mi, me = level.m_ineq, level.m_eq
    G_f, h_f = np.vstack(G_rows), np.concatenate(h_rows)
    P = np.diag(np.concatenate([np.full(n, LAM), np.ones(mi + me)]))
    G = np.vstack([np.hstack([G_f, np.zeros((len(h_f), mi + me))]),
                   np.hstack([level.A_ineq.reshape(mi, n), -np.eye(mi), np.zeros((mi, me))])])
    h = np.concatenate([h_f, level.b_ineq])
    A = np.hstack([level.A_eq.reshape(me, n), np.zeros((me, mi)), -np.eye(me)])
    z = qpsolvers.solve_qp(P, np.zeros(n + mi + me), G if len(h) else None, h if len(h) else None,
                           A if me else None, level.b_eq if me else None, solver=solver, **SETTINGS.get(solver, {}))
    if z is None:
        return None
    return 0.5 * (z[n:] @ z[n:] + LAM * z[:n] @ z[:n])


def random_levels(rng, n):
    """Limits (some infeasible at x = 0, some pairs in conflict), a task, a mixed level, a posture level."""
    m0 = 2 * n
    limits = Level(A_ineq=rng.standard_normal((m0, n)), b_ineq=rng.uniform(-0.5, 1.0, m0))
    task = Level(A_eq=rng.standard_normal((1, n)), b_eq=3 * rng.standard_normal(1))
    mixed = Level(A_ineq=rng.standard_normal((2, n)), b_ineq=rng.uniform(-1.0, 1.0, 2),
                  A_eq=rng.standard_normal((1, n)), b_eq=rng.standard_normal(1))
    posture = Level(A_eq=np.eye(n), b_eq=rng.standard_normal(n))
    return [limits, task, mixed, posture]


@pytest.mark.parametrize("solver", [s for s in ("daqp", "quadprog") if s in qpsolvers.available_solvers])
@pytest.mark.parametrize("n", [3, 7])
def test_level_objectives_match_reference(n, solver, make_qp):
    rng = np.random.default_rng(100 + n)
    compared = 0
    for _ in range(25):
        levels = random_levels(rng, n)
        x_opt = []
        for p in range(len(levels)):
            qp = make_qp(n, regularization=LAM, equality_band=EQ_BAND, inequality_band=INEQ_BAND)
            res = qp.solve(levels[: p + 1])
            assert res.ok, res.status
            ours = 0.5 * (res.slacks[p] @ res.slacks[p] + LAM * res.x @ res.x)
            ref = reference_objective(levels, p, x_opt, n, solver)
            x_opt.append(res.x)
            if ref is None:
                continue
            assert abs(ours - ref) <= 1e-7 * (1.0 + ref), (p, ours, ref)
            compared += 1
    assert compared >= 90
