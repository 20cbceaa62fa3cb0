"""HierarchicalQP.solve_batch: B problems at once, each solved exactly as solve() solves it alone."""

import logging

import numpy as np
import pytest

from hqp_backends import fail_problem, make_qp  # noqa: F401  (make_qp: fixture)

from nullspace_rl.hqp import HierarchicalQP, HQPConfigError, Level, LevelBatch

# (m_ineq, m_eq) per level: limits first, then tasks, as the controller's stacks are.
SHAPES = [
    [(6, 0), (0, 2), (0, 3)],
    [(4, 0), (5, 0), (0, 3), (0, 3)],
    [(3, 1), (0, 0), (2, 2), (0, 3)],
]


def random_batch(rng, shape, B, n=3):
    """``B`` random problems of the row counts ``shape``: ``(levels as LevelBatch, per problem its Levels)``.

    Inequality bounds straddle 0, so that in one batch ``x = 0`` is feasible for some problems and not for
    others; the first problem has a repeated row and the last a zero row (degenerate, as limits at a corner are).
    """
    batches, problems = [], [[] for _ in range(B)]
    for m_ineq, m_eq in shape:
        arrays = {}
        if m_ineq:
            A = rng.standard_normal((B, m_ineq, n))
            b = rng.uniform(-0.3, 1.0, (B, m_ineq))
            if m_ineq > 1:
                A[0, 1], b[0, 1] = A[0, 0], b[0, 0]
                A[-1, 1] = 0.0
            arrays.update(A_ineq=A, b_ineq=b)
        if m_eq:
            arrays.update(A_eq=rng.standard_normal((B, m_eq, n)), b_eq=rng.standard_normal((B, m_eq)))
        level = LevelBatch(**arrays)
        batches.append(level)
        for i in range(B):
            problems[i].append(Level(**{name: a[i] for name, a in arrays.items()}))
    return batches, problems


def assert_same(batch_result, i, alone):
    """Problem ``i`` of a batch result is ``alone`` (a solve() result) to the last bit."""
    one = batch_result.element(i)
    assert (one.ok, one.failed_level, one.status, one.iterations) == (
        alone.ok, alone.failed_level, alone.status, alone.iterations)
    np.testing.assert_array_equal(one.x, alone.x)
    for a, b in zip(one.slacks, alone.slacks, strict=True):
        if b is None:
            assert a is None
        else:
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("shape", SHAPES)
def test_each_problem_is_solved_as_solve_solves_it(make_qp, shape, monkeypatch):
    """Three calls in a row (solvers set up, then updated): every problem bit for bit as its own solver
    solving it alone."""
    rng = np.random.default_rng(len(shape))
    B = 6
    qp, alone = make_qp(3), [make_qp(3) for _ in range(B)]
    solved_by_qp = []  # (problem, level) of every backend solve of the batch
    workspace = qp._workspace
    monkeypatch.setattr(qp, "_workspace", lambda i, p, *args: solved_by_qp.append((i, p)) or workspace(i, p, *args))
    for _ in range(3):
        batch, problems = random_batch(rng, shape, B)
        result = qp.solve_batch(batch)
        assert result.x.shape == (B, 3) and result.ok.all() and result.has_x.all()
        for i, levels in enumerate(problems):
            assert_same(result, i, alone[i].solve(levels))
    if shape[0][1] == 0:  # an inequality level on top: the shortcut x = 0 held for some problems, not for others
        assert 0 < sum(p == 0 for _, p in solved_by_qp) < 3 * B


def test_batch_of_one_is_solve():
    rng = np.random.default_rng(3)
    batch, problems = random_batch(rng, SHAPES[0], 1)
    assert_same(HierarchicalQP(3).solve_batch(batch), 0, HierarchicalQP(3).solve(problems[0]))


def test_a_failed_problem_keeps_its_higher_levels_and_leaves_the_others_alone(monkeypatch, caplog):
    rng = np.random.default_rng(5)
    B = 4
    # every level needs PIQP: no shortcut
    qp, alone = HierarchicalQP(3, shortcut=False), [HierarchicalQP(3, shortcut=False) for _ in range(B)]
    batch, problems = random_batch(rng, SHAPES[1], B)
    fail_problem(monkeypatch, qp, element=2, level=2)
    with caplog.at_level(logging.WARNING, logger="nullspace_rl.hqp.solver"):
        result = qp.solve_batch(batch)
    assert result.ok.tolist() == [True, True, False, True] and result.failed_level.tolist() == [-1, -1, 2, -1]
    for i in (0, 1, 3):
        assert_same(result, i, alone[i].solve(problems[i]))
    top = alone[2].solve(problems[2][:2])
    failed = result.element(2)
    assert failed.status == ("solved", "solved", "PIQP_NUMERICS", "skipped")
    np.testing.assert_array_equal(failed.x, top.x)
    assert failed.slacks[2] is None and failed.slacks[3] is None
    assert np.isnan(result.slacks[2][2]).all() and np.isnan(result.slacks[3][2]).all()
    assert result.has_x.all() and qp.failure_count == 1
    assert [r.getMessage() for r in caplog.records] == [
        "hierarchical QP: level 2 of 4 failed (PIQP_NUMERICS after %d iterations) in problem 2 of 4; failure 1"
        % result.iterations[2, 2]]


@pytest.mark.parametrize("shortcut", [True, False])
def test_a_non_finite_solution_fails_its_problem_only(make_qp, shortcut, monkeypatch):
    """A NaN solution reported as solved fails that problem at that level ("non_finite"); the batch's
    other problems are solved as alone, with or without the shortcut (rows it leaves unsolved)."""
    rng = np.random.default_rng(8)
    B = 4
    qp, alone = make_qp(3, shortcut=shortcut, log_failures=False), [make_qp(3, shortcut=shortcut) for _ in range(B)]
    batch, problems = random_batch(rng, SHAPES[1], B)
    fail_problem(monkeypatch, qp, element=1, level=2, non_finite=True)
    result = qp.solve_batch(batch)
    assert result.failed_level.tolist() == [-1, 2, -1, -1]
    assert result.element(1).status == ("solved", "solved", "non_finite", "skipped")
    np.testing.assert_array_equal(result.element(1).x, alone[1].solve(problems[1][:2]).x)
    for i in (0, 2, 3):
        assert_same(result, i, alone[i].solve(problems[i]))


def test_batches_of_another_size_keep_each_positions_solver(make_qp):
    """Batches of 3, 1 (a single problem), 2 and 4 on one HierarchicalQP (smaller ones on the arrays of
    the largest before, a larger one on new arrays): each problem as solved by a solver of its own
    that saw the problems of its batch position before (set up once, then updated)."""
    rng = np.random.default_rng(9)
    qp, alone = make_qp(3, shortcut=False), [make_qp(3, shortcut=False) for _ in range(4)]
    for B in (3, 1, 2, 4):
        batch, problems = random_batch(rng, SHAPES[0], B)
        result = qp.solve(problems[0]) if B == 1 else qp.solve_batch(batch)
        for i in range(B):
            expected = alone[i].solve(problems[i])
            if B == 1:
                np.testing.assert_array_equal(result.x, expected.x)
                assert result.iterations == expected.iterations
            else:
                assert_same(result, i, expected)


def test_a_problem_failing_at_level_zero_has_no_solution(monkeypatch):
    rng = np.random.default_rng(6)
    qp = HierarchicalQP(3, shortcut=False, log_failures=False)
    batch, _ = random_batch(rng, SHAPES[0], 3)
    fail_problem(monkeypatch, qp, element=0, level=0)
    result = qp.solve_batch(batch)
    assert result.has_x.tolist() == [False, True, True] and result.failed_level.tolist() == [0, -1, -1]
    assert np.isnan(result.x[0]).all() and np.isfinite(result.x[1:]).all()
    assert result.element(0).x is None and result.element(0).slacks == [None, None, None]


def test_a_batch_of_no_problems_is_refused():
    with pytest.raises(HQPConfigError, match="the levels hold 0 problems"):
        HierarchicalQP(3).solve_batch([LevelBatch(A_eq=np.ones((0, 1, 3)), b_eq=np.ones((0, 1)))])


def test_levels_without_rows_need_the_batch_size():
    qp = HierarchicalQP(2)
    with pytest.raises(HQPConfigError, match="no level has rows; give batch_size"):
        qp.solve_batch([LevelBatch(), LevelBatch()])
    result = qp.solve_batch([LevelBatch()], batch_size=3)
    np.testing.assert_array_equal(result.x, np.zeros((3, 2)))
    assert result.status == (("empty",),) * 3


@pytest.mark.parametrize(
    "levels, batch_size, match",
    [
        ([LevelBatch(A_eq=np.ones((2, 1, 3)), b_eq=np.ones((2, 1))),
          LevelBatch(A_eq=np.ones((3, 1, 3)), b_eq=np.ones((3, 1)))], None, r"level 1: batch size 3, expected 2"),
        ([LevelBatch(A_eq=np.ones((2, 1, 3)), b_eq=np.ones((2, 1)))], 4, r"level 0: batch size 2, expected 4"),
        ([LevelBatch(A_ineq=np.ones((2, 1, 4)), b_ineq=np.ones((2, 1)))], None,
         r"level 0: A_ineq has 4 columns, expected n=3"),
        ([Level(A_eq=np.ones((1, 3)), b_eq=np.ones(1))], None, r"level 0: expected a LevelBatch, got Level"),
        ([LevelBatch(A_eq=np.ones((2, 1, 3)), b_eq=np.ones((2, 1)))], 0, r"batch_size must be a positive integer"),
    ],
)
def test_bad_batches_are_refused(levels, batch_size, match):
    with pytest.raises(HQPConfigError, match=match):
        HierarchicalQP(3).solve_batch(levels, batch_size=batch_size)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(A_eq=np.ones((1, 3)), b_eq=np.ones(1)), r"A_eq must be 3-D, got shape \(1, 3\)"),
        (dict(A_eq=np.ones((2, 1, 3)), b_eq=np.ones(2)), r"b_eq must be 2-D"),
        (dict(A_eq=np.ones((2, 1, 3)), b_eq=np.ones((3, 1))), r"b_eq has 3 batch elements but A_eq has 2"),
        (dict(A_eq=np.ones((2, 1, 3)), b_eq=np.ones((2, 2))), r"b_eq has length 2 but A_eq has 1 rows"),
        (dict(A_ineq=np.ones((2, 1, 3)), b_ineq=np.ones((2, 1)), A_eq=np.ones((3, 1, 3)), b_eq=np.ones((3, 1))),
         r"A_ineq has 2 batch elements but A_eq has 3"),
        (dict(A_ineq=np.full((1, 1, 2), np.nan), b_ineq=np.ones((1, 1))), r"A_ineq contains NaN"),
        (dict(A_ineq=np.ones((1, 1, 2))), r"A_ineq given without b_ineq"),
    ],
)
def test_bad_level_batches_are_refused(kwargs, match):
    with pytest.raises(HQPConfigError, match=match):
        LevelBatch(**kwargs)


def test_a_level_batch_is_checked_and_copied_read_only():
    A = np.ones((2, 1, 3))
    level = LevelBatch(A_ineq=A, b_ineq=np.zeros((2, 1)))
    A[0, 0, 0] = 5.0
    assert level.A_ineq[0, 0, 0] == 1.0 and (level.batch_size, level.m_ineq, level.m_eq) == (2, 1, 0)
    with pytest.raises(ValueError):
        level.A_ineq[0, 0, 0] = 2.0
    one = level.element(1)
    assert (one.m_ineq, one.m_eq) == (1, 0) and one.A_ineq.shape == (1, 3)
    assert Level(A_eq=np.eye(3), b_eq=np.ones(3)).batch().batch_size == 1 and LevelBatch().is_empty
