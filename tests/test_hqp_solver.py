"""Mathematics of HierarchicalQP: closed forms, strict priority, degenerate stacks, solver reuse."""

import numpy as np
import pytest

from hqp_backends import make_qp  # noqa: F401  (fixture)

from nullspace_rl.hqp import HierarchicalQP, HQPResult, Level

LAM = 5e-5


def random_level(rng, n, kind):
    """A random level: 'ineq', 'eq', 'mixed', 'conflict' (inequalities infeasible on their own) or 'empty'."""
    if kind == "empty":
        return Level()
    m = int(rng.integers(1, n + 2))
    A = rng.standard_normal((m, n))
    if kind == "ineq":
        return Level(A_ineq=A, b_ineq=rng.uniform(-1.0, 1.0, m))
    if kind == "eq":
        return Level(A_eq=A, b_eq=rng.standard_normal(m))
    if kind == "conflict":
        a = rng.standard_normal((1, n))
        return Level(A_ineq=np.vstack([a, -a, A]), b_ineq=np.concatenate([[-1.0, -1.0], rng.uniform(0, 1, m)]))
    return Level(A_ineq=A, b_ineq=rng.uniform(-1.0, 1.0, m),
                 A_eq=rng.standard_normal((1, n)), b_eq=rng.standard_normal(1))


def random_stack(rng, n):
    kinds = ["ineq", "eq", "mixed", "conflict", "empty"]
    levels = [random_level(rng, n, rng.choice(["ineq", "mixed", "conflict"]))]
    for _ in range(rng.integers(1, 4)):
        levels.append(random_level(rng, n, rng.choice(kinds, p=[0.25, 0.35, 0.2, 0.15, 0.05])))
    return levels


def test_single_equality_level_is_damped_pseudo_inverse(make_qp):
    rng = np.random.default_rng(0)
    for n, m in [(3, 2), (7, 3), (7, 7), (3, 5)]:
        for _ in range(10):
            A, b = rng.standard_normal((m, n)), rng.standard_normal(m)
            expected = np.linalg.solve(A.T @ A + LAM * np.eye(n), A.T @ b)
            # both forms of the damped pseudo-inverse agree
            np.testing.assert_allclose(A.T @ np.linalg.solve(A @ A.T + LAM * np.eye(m), b), expected, atol=1e-8)
            for shortcut in (True, False):
                res = make_qp(n, regularization=LAM, shortcut=shortcut).solve([Level(A_eq=A, b_eq=b)])
                assert res.ok
                np.testing.assert_allclose(res.x, expected, atol=1e-6 * max(1.0, np.abs(expected).max()))
                np.testing.assert_allclose(res.slacks[0], A @ res.x - b, atol=1e-12)


def test_equality_level_below_inactive_limits_is_damped_pseudo_inverse(make_qp):
    # far-away limits frozen above the task, both levels solved by PIQP (no shortcut)
    rng = np.random.default_rng(1)
    n = 7
    limits = Level(A_ineq=np.vstack([np.eye(n), -np.eye(n)]), b_ineq=np.full(2 * n, 100.0))
    A, b = rng.standard_normal((3, n)), rng.standard_normal(3)
    res = make_qp(n, shortcut=False).solve([limits, Level(A_eq=A, b_eq=b)])
    expected = np.linalg.solve(A.T @ A + LAM * np.eye(n), A.T @ b)
    np.testing.assert_allclose(res.x, expected, atol=1e-6)
    assert all(it > 0 for it in res.iterations)


def band_scale(A, b, x):
    """Per-row scale of the frozen bands: max(1, |b|, |A x|)."""
    return np.maximum(np.maximum(np.abs(b), np.abs(A @ x)), 1.0)


@pytest.mark.parametrize("shortcut", [True, False])
@pytest.mark.parametrize("n", [3, 7])
def test_strict_priority_on_random_stacks(n, shortcut, make_qp):
    rng = np.random.default_rng(10 + n)
    for _ in range(100):
        levels = random_stack(rng, n)
        qp = make_qp(n, shortcut=shortcut)
        full = qp.solve(levels)
        assert full.ok, full.status
        assert len(full.slacks) == len(levels)
        for p in range(len(levels) - 1):
            level = levels[p]
            alone = make_qp(n, shortcut=shortcut).solve(levels[: p + 1])
            # the same level-p optimum, whatever comes below
            np.testing.assert_allclose(full.slacks[p], alone.slacks[p], atol=1e-9)
            # the final solution keeps every row of level p at its optimal slack, up to the band
            w_star, x_star, x = alone.slacks[p], alone.x, full.x
            if level.m_ineq:
                A, b = level.A_ineq, level.b_ineq
                allowed = b + w_star[: level.m_ineq] + qp.inequality_band * band_scale(A, b, x_star)
                assert (A @ x <= allowed + 1e-9).all()
            if level.m_eq:
                A, b = level.A_eq, level.b_eq
                allowed = qp.equality_band * band_scale(A, b, x_star)
                assert (np.abs(A @ x - A @ x_star) <= allowed + 1e-9).all()
            # so appending lower levels never worsens its slack beyond the bands
            w_final = np.linalg.norm(level.residual(x))
            bands = np.concatenate(
                [qp.inequality_band * band_scale(level.A_ineq, level.b_ineq, x_star) if level.m_ineq else [],
                 qp.equality_band * band_scale(level.A_eq, level.b_eq, x_star) if level.m_eq else []]
            )
            assert w_final <= np.linalg.norm(w_star) + np.linalg.norm(bands) + 1e-9, (p, w_final, w_star)


@pytest.mark.parametrize("n", [3, 7])
def test_shortcut_and_piqp_agree(n, make_qp):
    rng = np.random.default_rng(20 + n)
    with_shortcut, without = make_qp(n), make_qp(n, shortcut=False)
    used = 0
    for i in range(60):
        levels = random_stack(rng, n)
        if i % 2:  # limits that x = 0 satisfies, as away from the limits
            levels[0] = Level(A_ineq=rng.standard_normal((2 * n, n)), b_ineq=rng.uniform(0.1, 1.0, 2 * n))
        a, b = with_shortcut.solve(levels), without.solve(levels)
        assert a.ok and b.ok
        used += sum(it == 0 and st == "solved" for it, st in zip(a.iterations, a.status))
        np.testing.assert_allclose(a.x, b.x, atol=1e-5 * (1.0 + np.abs(b.x).max()))
    assert used > 10  # the shortcut was exercised


@pytest.mark.parametrize("target", [1e-4, 1e-2])
def test_shortcut_is_not_taken_just_outside_a_frozen_bound(target):
    """Level 1 wants x₀ = target, just above level 0's bound x₀ ≤ 0: its unconstrained optimum breaks
    the frozen row by ``target``, so the level goes to the solver and keeps x₀ within the band."""
    qp = HierarchicalQP(3)
    e0 = np.eye(3)[:1]
    res = qp.solve([Level(A_ineq=e0, b_ineq=np.zeros(1)), Level(A_eq=e0, b_eq=np.array([target]))])
    assert res.iterations[1] > 0
    assert res.x[0] <= qp.inequality_band + 1e-9


def test_result_fields(make_qp):
    res = make_qp(2).solve([Level(A_eq=np.eye(2), b_eq=np.ones(2)), Level()])
    assert isinstance(res, HQPResult)
    assert res.ok and res.failed_level is None and res.num_solved == 2
    assert res.status == ("solved", "empty")
    assert res.x.shape == (2,) and res.slacks[1].shape == (0,)


def test_level_infeasible_on_its_own(make_qp):
    # level 0: x0 <= 1, feasible; level 1: x1 >= 3 and x1 <= 2 cannot both hold
    limits = Level(A_ineq=np.array([[1.0, 0.0]]), b_ineq=np.array([1.0]))
    conflict = Level(A_ineq=np.array([[0.0, -1.0], [0.0, 1.0], [-1.0, 0.0]]), b_ineq=np.array([-3.0, 2.0, -5.0]))
    res = make_qp(2).solve([limits, conflict])
    assert res.ok
    np.testing.assert_allclose(res.slacks[0], 0.0, atol=1e-9)
    w = res.slacks[1]
    np.testing.assert_allclose(w[:2], [0.5, 0.5], atol=1e-4)  # split evenly: x1 = 2.5
    assert w[2] > 3.9  # -x0 <= -5 blocked by x0 <= 1 above
    assert res.x[0] <= 1.0 + 1e-5
    np.testing.assert_allclose(res.x[1], 2.5, atol=1e-4)


def test_frozen_bounds_without_interior(make_qp):
    # level 0 pins x0 between x0 <= 1 and -x0 <= -1; two more levels below it
    n = 3
    pin = Level(A_ineq=np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), b_ineq=np.array([1.0, -1.0]))
    task = Level(A_eq=np.array([[1.0, 1.0, 0.0]]), b_eq=np.array([4.0]))
    posture = Level(A_eq=np.eye(n), b_eq=np.array([-2.0, 0.5, 7.0]))
    for shortcut in (True, False):
        res = make_qp(n, shortcut=shortcut).solve([pin, task, posture])
        assert res.ok, res.status
        # λ in level 0 lets x0 give way by about λ: x0 = 1/(1+λ)
        np.testing.assert_allclose(res.x[0], 1.0, atol=2e-4)
        np.testing.assert_allclose(res.x[0] + res.x[1], 4.0, atol=2e-4)
        np.testing.assert_allclose(res.x[2], 7.0, atol=1e-3)
        assert np.linalg.norm(res.slacks[0]) < 1e-4


@pytest.mark.parametrize("shortcut", [True, False])
def test_rank_deficient_rows(shortcut, make_qp):
    n = 3
    qp = make_qp(n, shortcut=shortcut)
    # duplicate equality rows with conflicting targets: least squares takes the mean
    dup = Level(A_eq=np.array([[1.0, 0, 0], [1.0, 0, 0]]), b_eq=np.array([1.0, 3.0]))
    res = qp.solve([dup])
    np.testing.assert_allclose(res.x, [2.0 / (1 + LAM / 2), 0, 0], atol=1e-5)
    # zero rows: singular Jacobian; a zero equality row keeps slack -b, a zero inequality row max(0, -b)
    zero = Level(A_ineq=np.zeros((2, n)), b_ineq=np.array([1.0, -0.5]),
                 A_eq=np.zeros((2, n)), b_eq=np.array([0.3, 0.0]))
    task = Level(A_eq=np.array([[0.0, 1.0, 1.0]]), b_eq=np.array([2.0]))
    res = qp.solve([zero, task])
    assert res.ok, res.status
    np.testing.assert_allclose(res.slacks[0], [0.0, 0.5, -0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(res.x, [0.0, 1.0, 1.0], atol=1e-4)
    # a rank-one Jacobian at level 0 leaves two directions for the level below
    J = np.outer([1.0, 2.0], [1.0, -1.0, 0.5])
    res = qp.solve([Level(A_eq=J, b_eq=np.array([1.0, 2.0])), Level(A_eq=np.eye(n), b_eq=np.ones(n))])
    assert res.ok
    np.testing.assert_allclose(J @ res.x, [1.0, 2.0], atol=1e-4)


def test_empty_levels(make_qp):
    n = 3
    qp = make_qp(n)
    res = qp.solve([Level(), Level(), Level()])
    assert res.ok and res.status == ("empty",) * 3
    np.testing.assert_array_equal(res.x, np.zeros(n))
    assert all(w.shape == (0,) for w in res.slacks)
    res = qp.solve([])
    assert res.ok and res.slacks == [] and res.x.shape == (n,)
    task = Level(A_eq=np.eye(n), b_eq=np.arange(3.0))
    res = qp.solve([Level(), task, Level()])
    assert res.ok and res.status == ("empty", "solved", "empty")
    np.testing.assert_allclose(res.x, np.arange(3.0), atol=1e-3)


@pytest.mark.parametrize("shortcut", [True, False])
def test_equality_level_conflicting_with_higher_inequality(shortcut, make_qp):
    limit = Level(A_ineq=np.array([[1.0, 0.0]]), b_ineq=np.array([0.5]))
    task = Level(A_eq=np.array([[1.0, 0.0], [0.0, 1.0]]), b_eq=np.array([2.0, -1.0]))
    res = make_qp(2, shortcut=shortcut).solve([limit, task])
    assert res.ok
    assert res.x[0] <= 0.5 + 2e-6
    np.testing.assert_allclose(res.x, [0.5, -1.0], atol=1e-4)
    np.testing.assert_allclose(res.slacks[1], [-1.5, 0.0], atol=1e-4)


@pytest.mark.parametrize("n", [3, 7])
def test_update_path_matches_fresh_setup(n, make_qp):
    rng = np.random.default_rng(42 + n)
    qp = make_qp(n, shortcut=False)
    sizes = [(25, 0), (0, 2 if n == 3 else 3), (0, n)]
    first_workspaces = None
    for _ in range(15):
        levels = []
        for m_ineq, m_eq in sizes:
            kw = {}
            if m_ineq:
                kw.update(A_ineq=rng.standard_normal((m_ineq, n)), b_ineq=rng.uniform(-0.5, 1.0, m_ineq))
            if m_eq:
                kw.update(A_eq=rng.standard_normal((m_eq, n)), b_eq=3 * rng.standard_normal(m_eq))
            levels.append(Level(**kw))
        reused = qp.solve(levels)
        fresh = make_qp(n, shortcut=False).solve(levels)
        assert reused.ok and fresh.ok
        np.testing.assert_allclose(reused.x, fresh.x, atol=1e-9)
        for a, b in zip(reused.slacks, fresh.slacks):
            np.testing.assert_allclose(a, b, atol=1e-9)
        if first_workspaces is None:
            first_workspaces = list(qp._workspaces[0])
        assert all(a is b for a, b in zip(qp._workspaces[0], first_workspaces))  # same solvers, updated
    # a change of shape sets up a new solver and is still right
    levels[1] = Level(A_eq=rng.standard_normal((1, n)), b_eq=rng.standard_normal(1))
    reused, fresh = qp.solve(levels), make_qp(n, shortcut=False).solve(levels)
    assert qp._workspaces[0][1] is not first_workspaces[1]
    np.testing.assert_allclose(reused.x, fresh.x, atol=1e-9)


def test_a_solver_that_has_solved_can_be_pickled_and_copied(make_qp):
    """Its levels' PIQP and DAQP objects cannot be pickled: a copy sets them up afresh and solves alike."""
    import copy
    import pickle

    rng = np.random.default_rng(7)
    qp = make_qp(4, shortcut=False)
    levels = random_stack(rng, 4)
    first = qp.solve(levels)
    assert first.ok and qp._workspaces
    for clone in (pickle.loads(pickle.dumps(qp)), copy.deepcopy(qp)):
        assert clone.solver == qp.solver and clone.settings == qp.settings
        again = clone.solve(levels)
        assert again.ok
        np.testing.assert_allclose(again.x, first.x, atol=1e-9)
    assert qp.solve(levels).ok  # the original keeps its own solvers


def test_a_level_without_constraint_rows_solves_again_and_again(make_qp):
    """Equality rows only, nothing above: the solver's update path has no constraint matrix."""
    rng = np.random.default_rng(11)
    qp = make_qp(3, shortcut=False)
    for _ in range(3):
        A, b = rng.standard_normal((2, 3)), rng.standard_normal(2)
        res = qp.solve([Level(A_eq=A, b_eq=b)])
        assert res.ok
        expected = np.linalg.solve(A.T @ A + LAM * np.eye(3), A.T @ b)
        np.testing.assert_allclose(res.x, expected, atol=1e-6)


def test_without_regularization_a_rank_deficient_level_is_not_taken_in_closed_form():
    """With λ = 0 a rank-deficient A_eq makes A_eqᵀA_eq singular; in floating point its solve
    mostly succeeds anyway, with a huge arbitrary x: the shortcut must leave such levels to the QP."""
    from nullspace_rl.hqp.unconstrained import unconstrained_optimum

    rng = np.random.default_rng(2)
    for _ in range(200):
        A = rng.standard_normal((2, 1)) @ rng.standard_normal((1, 3))  # rank 1
        level = Level(A_eq=A, b_eq=rng.standard_normal(2))
        _, found = unconstrained_optimum(level.batch(), 3, 0.0)
        assert not found.any()
    x, found = unconstrained_optimum(Level(A_eq=np.eye(3), b_eq=np.ones(3)).batch(), 3, 0.0)
    assert found.all() and np.allclose(x, 1.0)
    shortcut = HierarchicalQP(3, regularization=0.0).solve([level])
    direct = HierarchicalQP(3, regularization=0.0, shortcut=False).solve([level])
    assert shortcut.ok and direct.ok
    np.testing.assert_allclose(shortcut.x, direct.x, atol=1e-6)
    assert np.linalg.norm(shortcut.x) < 10 * np.linalg.norm(np.linalg.pinv(A) @ level.b_eq)
