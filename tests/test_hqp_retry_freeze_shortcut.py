"""Hierarchical QP promises checked against hand-computed values: a retry's settings apply to the
retry only, a problem that failed in a batch runs no solver on its lower levels, the frozen rows'
bounds (vacuous ones on zero rows), and the closed-form shortcut's own tests."""

import numpy as np

from hqp_backends import fail_problem

from nullspace_rl.hqp import HierarchicalQP, Level, LevelBatch
from nullspace_rl.hqp.frozen import freeze
from nullspace_rl.hqp.unconstrained import is_feasible, unconstrained_optimum


def box_and_task(n=3):
    """0.1 <= x_j <= 0.5, then sum(x) = 3 (out of reach: x_j = 0.5 is the best)."""
    limits = Level(A_ineq=np.vstack([np.eye(n), -np.eye(n)]), b_ineq=np.repeat([0.5, -0.1], n))
    task = Level(A_eq=np.ones((1, n)), b_eq=np.array([3.0]))
    return [limits, task]


def test_retry_settings_do_not_outlive_the_retry():
    """With max_iter=1 every level's first attempt fails and the retry (max_iter=100) rescues it. The
    retry's settings are undone afterwards, so the next solve's first attempts fail again and need the
    retry again: two levels, two retries per solve. The answer is the hand solution x_j = 0.5."""
    qp = HierarchicalQP(3, max_iter=1, retry_settings={"max_iter": 100}, shortcut=False)
    for solves in (1, 2, 3):
        res = qp.solve(box_and_task())
        assert res.ok
        assert qp.retry_count == 2 * solves
        assert all(it > 1 for it in res.iterations)  # the capped attempt (1) plus the retry's
        np.testing.assert_allclose(res.x, 0.5, atol=1e-4)


def test_a_failed_problem_runs_no_solver_below_its_failed_level(monkeypatch):
    """Problem 0 of a batch of 2 fails at level 0: its level 1 is "skipped" with 0 iterations, its
    failure stays at level 0, and problem 1 gets the hand solution x = (-3, -1): level 0 wants x <= -1,
    level 1 then x_0 <= -3 (both need a QP: x = 0 violates them; the shortcut is on)."""
    n, B = 2, 2
    top = LevelBatch(A_ineq=np.broadcast_to(np.eye(n), (B, n, n)).copy(), b_ineq=np.full((B, n), -1.0))
    low = LevelBatch(A_ineq=np.tile([[[1.0, 0.0]]], (B, 1, 1)), b_ineq=np.full((B, 1), -3.0))
    qp = HierarchicalQP(n, log_failures=False)
    assert qp.shortcut
    fail_problem(monkeypatch, qp, element=0, level=0)
    res = qp.solve_batch([top, low])
    assert res.failed_level.tolist() == [0, -1]
    assert res.element(0).status == ("PIQP_NUMERICS", "skipped")
    assert res.iterations[0, 1] == 0 and res.iterations[1, 1] > 0
    np.testing.assert_allclose(res.x[1], [-3.0, -1.0], atol=1e-3)
    assert qp.failure_count == 1


def test_freeze_bounds_by_hand():
    """freeze(): slack max(0, A x* - b) and A x* - b; inequality bound max(A x*, b) + band * s and
    equality band A x* ± band * s with s = max(1, |b|, |A x*|); a zero row gets the vacuous bound 1."""
    lv = Level(A_ineq=np.array([[1.0, 0.0], [0.0, 0.0]]), b_ineq=np.array([0.5, -2.0]),
               A_eq=np.array([[0.0, 0.0], [2.0, 0.0]]), b_eq=np.array([0.3, 4.0])).batch()
    x = np.array([[1.0, 0.0]])
    slack, blocks = freeze(lv, x, inequality_band=1e-6, equality_band=1e-5)
    np.testing.assert_allclose(slack, [[0.5, 2.0, -0.3, -2.0]], rtol=0, atol=1e-15)
    (F1, lo1, hi1), (F2, lo2, hi2) = blocks
    assert lo1 == -np.inf
    np.testing.assert_allclose(hi1, [[1.0 + 1e-6, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(lo2, [[-1.0, 2.0 - 4e-5]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(hi2, [[1.0, 2.0 + 4e-5]], rtol=0, atol=1e-15)


def test_is_feasible_checks_both_sides_of_a_frozen_band():
    """A two-sided frozen block 0.5 <= x_0 <= 1: x_0 = 0 is below it (infeasible), 0.7 inside, 1.2 above."""
    level = Level().batch()
    F = np.array([[[1.0, 0.0]]] * 3)
    lo, hi = np.full((3, 1), 0.5), np.full((3, 1), 1.0)
    x = np.array([[0.0, 0.0], [0.7, 0.0], [1.2, 0.0]])
    assert is_feasible(x, level, [(F, lo, hi)]).tolist() == [False, True, False]


def test_unconstrained_optimum_refuses_an_overflowing_minimiser():
    """(A^T A + λ)^-1 A^T b with A = 1e-4, b = 1e308, λ = 5e-5 is 2e308: beyond float64, so not found."""
    level = Level(A_eq=np.array([[1e-4]]), b_eq=np.array([1e308])).batch()
    with np.errstate(over="ignore"):
        _, found = unconstrained_optimum(level, 1, 5e-5)
    assert found.tolist() == [False]


def test_unconstrained_optimum_without_equalities_or_damping_is_not_unique():
    """Without equality rows and with λ = 0 every x minimises the objective: no closed-form optimum
    (found all False), where λ > 0 makes x = 0 the unique one (found None: every problem)."""
    level = Level(A_ineq=np.array([[1.0, 1.0]]), b_ineq=np.array([1.0])).batch()
    _, found = unconstrained_optimum(level, 2, 0.0)
    assert found is not None and found.tolist() == [False]
    x, found = unconstrained_optimum(level, 2, 5e-5)
    assert found is None and np.array_equal(x, np.zeros((1, 2)))
