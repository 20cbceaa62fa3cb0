"""Validation of Level and HierarchicalQP inputs: every mistake raises HQPConfigError naming it."""

import numpy as np
import pytest

from nullspace_rl.hqp import HierarchicalQP, HQPConfigError, Level, LevelBatch


def test_error_is_value_error():
    assert issubclass(HQPConfigError, ValueError)


def test_valid_level_is_copied_read_only():
    A = np.ones((2, 3))
    level = Level(A_ineq=A, b_ineq=np.zeros(2), A_eq=np.eye(3), b_eq=np.zeros(3))
    A[0, 0] = 5.0
    assert level.A_ineq[0, 0] == 1.0
    assert (level.m_ineq, level.m_eq, level.is_empty) == (2, 3, False)
    with pytest.raises(ValueError):
        level.A_ineq[0, 0] = 2.0


def test_empty_levels():
    assert Level().is_empty
    assert Level(A_eq=np.zeros((0, 3)), b_eq=np.zeros(0)).is_empty


def test_float32_is_accepted_as_float64():
    level = Level(A_eq=np.eye(2, dtype=np.float32), b_eq=np.ones(2, dtype=np.float32))
    assert level.A_eq.dtype == np.float64 and level.b_eq.dtype == np.float64


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(A_ineq=np.eye(2)), ["A_ineq", "without", "b_ineq"]),
        (dict(b_eq=np.ones(2)), ["b_eq", "without", "A_eq"]),
        (dict(A_eq=np.ones(3), b_eq=np.ones(3)), ["A_eq", "2-D"]),
        (dict(A_ineq=np.eye(2), b_ineq=np.ones((2, 1))), ["b_ineq", "1-D"]),
        (dict(A_eq=np.eye(2), b_eq=np.ones(3)), ["b_eq", "length 3", "2 rows"]),
        (dict(A_eq=np.eye(2, dtype=int), b_eq=np.ones(2)), ["A_eq", "dtype"]),
        (dict(A_eq=np.eye(2), b_eq=np.ones(2, dtype=complex)), ["b_eq", "dtype"]),
        (dict(A_ineq=np.eye(2), b_ineq=np.array([True, False])), ["b_ineq", "dtype"]),
        (dict(A_ineq=np.array([[1.0, np.nan]]), b_ineq=np.ones(1)), ["A_ineq", "NaN"]),
        (dict(A_eq=np.eye(2), b_eq=np.array([1.0, np.inf])), ["b_eq", "inf"]),
        (dict(A_eq=[[1.0, 2.0], [1.0]], b_eq=np.ones(2)), ["A_eq", "not an array of numbers"]),
    ],
)
def test_bad_level_raises(kwargs, words):
    with pytest.raises(HQPConfigError) as info:
        Level(**kwargs)
    for word in words:
        assert word in str(info.value)


def test_column_mismatch_names_level_and_argument():
    qp = HierarchicalQP(3)
    good = Level(A_ineq=np.ones((1, 3)), b_ineq=np.ones(1))
    bad = Level(A_eq=np.ones((2, 4)), b_eq=np.ones(2))
    with pytest.raises(HQPConfigError, match=r"level 1: A_eq has 4 columns, expected n=3"):
        qp.solve([good, bad])
    # rows of another width are refused even when there are none
    with pytest.raises(HQPConfigError, match=r"level 0: A_eq has 5 columns, expected n=3"):
        qp.solve([Level(A_eq=np.zeros((0, 5)), b_eq=np.zeros(0)), good])
    with pytest.raises(HQPConfigError, match=r"level 0: A_ineq has 5 columns, expected n=3"):
        qp.solve_batch([LevelBatch(A_ineq=np.zeros((2, 0, 5)), b_ineq=np.zeros((2, 0)),
                                   A_eq=np.ones((2, 1, 3)), b_eq=np.ones((2, 1)))])
    assert qp.solve([Level(A_eq=np.zeros((0, 3)), b_eq=np.zeros(0)), good]).ok
    with pytest.raises(HQPConfigError, match=r"level 0: expected a Level"):
        qp.solve([(np.ones((1, 3)), np.ones(1))])


def test_given_daqp_settings_are_kept():
    qp = HierarchicalQP(3, solver="daqp", solver_settings={"iter_limit": 500, "eps_prox": 0.0, "primal_tol": 1e-9})
    assert qp.settings["iter_limit"] == 500 and qp.settings["primal_tol"] == 1e-9
    assert qp.solve([Level(A_eq=np.eye(3), b_eq=np.ones(3))]).ok


def test_levels_may_come_from_a_generator():
    levels = [Level(A_ineq=np.array([[1.0, 0.0]]), b_ineq=np.array([0.5])), Level(A_eq=np.eye(2), b_eq=np.ones(2))]
    qp = HierarchicalQP(2)
    listed = qp.solve(levels)
    generated = HierarchicalQP(2).solve(level for level in levels)
    assert generated.status == listed.status == ("solved", "solved")
    np.testing.assert_array_equal(generated.x, listed.x)
    batched = HierarchicalQP(2).solve_batch(level.batch() for level in levels)
    np.testing.assert_array_equal(batched.x[0], listed.x)


def test_rows_whose_squares_overflow_are_refused():
    """A_eqᵀA_eq of finite rows can overflow; solving on it reported a violated level as solved.
    A row whose own squared norm overflows is refused where the level is made: with DAQP, level 0's
    ``x0 + x1 = 1`` written with entries of 1.3e154 came out as ``x0 + x1 = 5``, marked solved."""
    with pytest.raises(HQPConfigError, match=r"Level: the squared norm of an A_eq row overflows float64"):
        Level(A_eq=np.diag([1e160, 1.0]), b_eq=np.ones(2))
    v = 1.3e154
    with pytest.raises(HQPConfigError, match=r"LevelBatch: the squared norm of an A_eq row overflows float64"):
        LevelBatch(A_eq=np.array([[[v, v]]]), b_eq=np.array([[v]]))
    level = Level(A_eq=np.array([[1.2e154, 0.0], [1.2e154, 0.0]]), b_eq=np.ones(2))  # each row's square is finite
    for solver in ("piqp", "daqp"):
        with pytest.raises(HQPConfigError, match=r"level 0: A_eqᵀA_eq or A_eqᵀb_eq overflows float64"):
            HierarchicalQP(2, solver=solver).solve([level])


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_inequality_rows_whose_squared_norms_overflow_are_refused(solver):
    """DAQP returned x0 = 0.99995 marked solved for x0 <= -1 written with entries of 1e155."""
    s = 1e155
    with pytest.raises(HQPConfigError, match=r"Level: the squared norm of an A_ineq row overflows float64"):
        Level(A_ineq=np.array([[s, 0.0, 0.0]]), b_ineq=np.array([-s]))
    with pytest.raises(HQPConfigError, match=r"LevelBatch: the squared norm of an A_ineq row overflows float64"):
        LevelBatch(A_ineq=np.array([[[1.0, 0.0, 0.0]], [[0.0, s, s]]]), b_ineq=np.zeros((2, 1)))
    if solver == "daqp":  # just inside float64 DAQP solves it, and the row holds (PIQP's iterations fail on such scales)
        s = 1e150
        top = Level(A_ineq=np.array([[s, 0.0, 0.0]]), b_ineq=np.array([-s]))
        result = HierarchicalQP(3, solver=solver).solve([top, Level(A_eq=np.eye(3), b_eq=np.ones(3))])
        assert result.ok and result.x[0] <= -1.0 + 1e-6


def test_a_far_bound_written_as_no_bound_fails_with_piqp_and_is_never_returned_as_solved():
    """docs/controller.md: bounds spanning many orders of magnitude on one level."""
    top = Level(A_ineq=np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), b_ineq=np.array([-1.0, 1e8]))
    levels = [top, Level(A_eq=np.eye(3), b_eq=np.ones(3))]
    piqp = HierarchicalQP(3, log_failures=False).solve(levels)
    assert not piqp.ok and piqp.status == ("PIQP_MAX_ITER_REACHED", "skipped") and piqp.x is None
    daqp = HierarchicalQP(3, solver="daqp").solve(levels)
    assert daqp.ok and daqp.x[0] <= -1.0 + 1e-4  # met up to the λ trade-off (docs/controller.md)


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_rows_too_large_on_a_lower_level_are_refused_before_any_solve(solver):
    qp = HierarchicalQP(3, solver=solver)
    top = Level(A_ineq=np.array([[1.0, 0.0, 0.0]]), b_ineq=np.array([-1.0]))
    with pytest.raises(HQPConfigError, match=r"level 1: A_eqᵀA_eq"):
        qp.solve([top, Level(A_eq=np.array([[1.2e154, 0.0, 0.0], [1.2e154, 0.0, 0.0]]), b_eq=np.ones(2))])
    assert qp._workspaces == [[]]  # no level's solver was set up


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(n=0), "n"),
        (dict(n=2.0), "n"),
        (dict(n=3, regularization=-1e-3), "regularization"),
        (dict(n=3, regularization=np.nan), "regularization"),
        (dict(n=3, equality_band=-1.0), "equality_band"),
        (dict(n=3, inequality_band=-1.0), "inequality_band"),
        (dict(n=3, eps_abs=0.0), "eps_abs"),
        (dict(n=3, max_iter=0), "max_iter"),
        (dict(n=3, solver_settings={"no_such_setting": 1}), "no_such_setting"),
        (dict(n=3, retry_settings={"tau": "fast"}), "tau"),
        (dict(n=3, solver="osqp"), "solver"),
        (dict(n=3, solver="daqp", solver_settings={"tau": 0.9}), "tau"),
        (dict(n=3, solver="daqp", solver_settings={"primal_tol": "tight"}), "primal_tol"),
        (dict(n=3, solver="daqp", solver_settings={"primal_tol": np.nan}), "primal_tol"),
        # DAQP takes these without complaint: an infinite primal_tol reports violated rows as solved
        (dict(n=3, solver="daqp", solver_settings={"primal_tol": np.inf}), "primal_tol=inf.*not a finite number"),
        (dict(n=3, solver="daqp", solver_settings={"dual_tol": -1.0}), "dual_tol=-1.0.*tolerance"),
        (dict(n=3, solver="daqp", solver_settings={"iter_limit": 2.5}), "iter_limit=2.5.*whole numbers"),
        (dict(n=3, solver="daqp", solver_settings={"iter_limit": np.inf}), "iter_limit=inf"),
        (dict(n=3, eps_abs=np.inf), "eps_abs"),
        (dict(n=3, eps_rel="1e-9"), "eps_rel"),
        (dict(n=3, regularization=True), "regularization"),
        # PIQP accepts these on assignment and reports them invalid only when solving.
        (dict(n=3, solver_settings={"max_iter": 0}), "max_iter=0.*refuses"),
        (dict(n=3, solver_settings={"eps_abs": -1.0}), "eps_abs=-1.0.*refuses"),
        (dict(n=3, solver_settings={"eps_abs": np.inf}), "eps_abs=inf.*not finite"),
        (dict(n=3, retry_settings={"tau": 2.0}), "retry_settings: tau=2.0"),
        (dict(n=3, log_failures="no"), "log_failures must be True or False"),
        (dict(n=3, shortcut="no"), "shortcut must be True or False, got 'no'"),
    ],
)
def test_bad_solver_parameters_raise(kwargs, word):
    with pytest.raises(HQPConfigError, match=word):
        HierarchicalQP(**kwargs)


def test_level_without_copies_is_a_read_only_view():
    A, b = np.ones((2, 3)), np.zeros(2)
    level = Level(A_ineq=A, b_ineq=b, copy=False)
    assert np.shares_memory(level.A_ineq, A) and np.shares_memory(level.b_ineq, b)
    with pytest.raises(ValueError):
        level.A_ineq[0, 0] = 2.0
    A[0, 0] = 5.0  # the caller's array stays writable (and the level sees the change)
    assert level.A_ineq[0, 0] == 5.0
    assert Level(A_eq=np.eye(2, dtype=np.float32), b_eq=np.ones(2), copy=False).A_eq.dtype == np.float64
    with pytest.raises(HQPConfigError, match="NaN"):
        Level(A_eq=np.array([[np.nan]]), b_eq=np.ones(1), copy=False)


def test_unvalidated_level_takes_the_arrays_as_given():
    A, b = np.eye(2), np.ones(2)
    level = Level(A_eq=A, b_eq=b, copy=False, validate=False)
    assert level.A_eq is A and level.b_eq is b
    assert (level.m_ineq, level.m_eq) == (0, 2)
    assert Level(validate=False).is_empty


def test_backend_and_settings_are_fixed_at_construction():
    """The levels' solvers are set up with them once: a later change could not reach them."""
    qp = HierarchicalQP(3, solver_settings={"max_iter": 50})
    assert qp.solver == "piqp" and qp.settings["max_iter"] == 50 and qp.fallback_settings is None
    with pytest.raises(TypeError):
        qp.settings["max_iter"] = 1
    with pytest.raises(TypeError):
        qp.retry_settings["max_iter"] = 1
    for name in ("solver", "settings", "retry_settings"):
        with pytest.raises(AttributeError):
            setattr(qp, name, {})
    assert HierarchicalQP(3, solver="daqp").fallback_settings["max_iter"] == 100


def _copies(obj):
    import copy
    import pickle

    return {"copy": copy.copy(obj), "deepcopy": copy.deepcopy(obj), "pickle": pickle.loads(pickle.dumps(obj))}


def test_copies_of_a_level_keep_its_arrays_read_only():
    level = Level(A_ineq=np.ones((2, 3)), b_ineq=np.zeros(2), A_eq=np.eye(3), b_eq=np.arange(3.0))
    for how, clone in _copies(level).items():
        for name in ("A_ineq", "b_ineq", "A_eq", "b_eq"):
            array = getattr(clone, name)
            np.testing.assert_array_equal(array, getattr(level, name))
            assert not array.flags.writeable, (how, name)
            with pytest.raises(ValueError):
                array[0] = 1.0
        assert (clone.m_ineq, clone.m_eq) == (2, 3)
    empty = _copies(Level())["deepcopy"]
    assert empty.is_empty and not empty.A_eq.flags.writeable and not empty.b_ineq.flags.writeable


def test_copies_of_a_level_batch_keep_its_arrays_read_only():
    batch = LevelBatch(A_eq=np.ones((2, 1, 3)), b_eq=np.zeros((2, 1)))
    for how, clone in _copies(batch).items():
        assert (clone.batch_size, clone.m_ineq, clone.m_eq) == (2, 0, 1)
        assert clone.A_ineq is None and clone.b_ineq is None
        for name in ("A_eq", "b_eq"):
            np.testing.assert_array_equal(getattr(clone, name), getattr(batch, name))
            assert not getattr(clone, name).flags.writeable, (how, name)


def test_a_copy_of_an_unvalidated_level_keeps_writeable_arrays_writeable():
    """``validate=False`` takes the arrays as given: a copy's are read-only only where the level's are."""
    frozen = np.ones(2)
    frozen.flags.writeable = False
    level = Level(A_eq=np.eye(2), b_eq=frozen, copy=False, validate=False)
    clone = _copies(level)["deepcopy"]
    assert clone.A_eq.flags.writeable and not clone.b_eq.flags.writeable
