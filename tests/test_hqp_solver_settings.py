"""HierarchicalQP's settings at the edges of their ranges: the smallest problem, zero bands and
regularization accepted, tolerances that must be positive refused at zero; its attributes checked at
every assignment and used by the next solve; backend settings that are not a mapping of names."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_backends import make_qp  # noqa: F401  (fixture)

from nullspace_rl.hqp import HierarchicalQP, HQPConfigError, Level


def test_a_problem_of_one_variable_is_accepted_and_solved():
    qp = HierarchicalQP(1)
    res = qp.solve([Level(A_eq=np.array([[2.0]]), b_eq=np.array([4.0]))])
    assert qp.n == 1 and res.ok
    np.testing.assert_allclose(res.x, [4.0 * 2.0 / (4.0 + 5e-5)], rtol=1e-9)


@pytest.mark.parametrize("n", [0, -1, 1.0, True])
def test_no_variables_or_a_count_that_is_not_an_integer_is_refused(n):
    with pytest.raises(HQPConfigError, match=r"n must be a positive integer"):
        HierarchicalQP(n)


@pytest.mark.parametrize("name", ["eps_abs", "eps_rel"])
def test_a_zero_tolerance_is_refused(name):
    with pytest.raises(HQPConfigError, match=rf"{name} must be a finite number > 0, got 0.0"):
        HierarchicalQP(2, **{name: 0.0})


@pytest.mark.parametrize("name", ["regularization", "equality_band", "inequality_band"])
def test_zero_regularization_and_bands_are_accepted(name):
    assert getattr(HierarchicalQP(2, **{name: 0.0}), name) == 0.0


def test_below_a_frozen_equality_level_the_closed_form_is_not_tried():
    """Level 1 repeats level 0's row and adds one: its unconstrained minimiser lies inside level 0's
    frozen band, yet once a level with equality rows is frozen the level goes to the solver."""
    qp = HierarchicalQP(2)
    res = qp.solve([Level(A_eq=np.array([[1.0, 0.0]]), b_eq=np.array([1.0])),
                    Level(A_eq=np.eye(2), b_eq=np.array([1.0, 2.0]))])
    assert res.ok and res.iterations[0] == 0 and res.iterations[1] > 0
    np.testing.assert_allclose(res.x, [1.0, 2.0], atol=1e-3)


def test_a_zero_daqp_tolerance_is_accepted_and_a_negative_one_refused():
    """DAQP's ``*_tol`` settings must not be below 0; 0 itself is a tolerance."""
    pytest.importorskip("daqp")
    qp = HierarchicalQP(2, solver="daqp", solver_settings={"primal_tol": 0.0})
    assert qp.settings["primal_tol"] == 0.0
    with pytest.raises(HQPConfigError, match=r"primal_tol=-1e-09 \(a tolerance, >= 0\)"):
        HierarchicalQP(2, solver="daqp", solver_settings={"primal_tol": -1e-9})


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("regularization", float("nan"), r"regularization must be a finite number >= 0, got nan"),
        ("regularization", -1e-3, r"regularization must be a finite number >= 0, got -0.001"),
        ("regularization", True, r"regularization must be a finite number >= 0, got True"),
        ("equality_band", "1e-5", r"equality_band must be a finite number >= 0, got '1e-5'"),
        ("inequality_band", np.inf, r"inequality_band must be a finite number >= 0, got inf"),
        ("shortcut", "no", r"shortcut must be True or False, got 'no'"),
        ("log_failures", 0, r"log_failures must be True or False, got 0"),
    ],
)
def test_an_attribute_is_checked_at_every_assignment_as_the_constructor_checks_it(name, value, message):
    qp = HierarchicalQP(3)
    kept = getattr(qp, name)
    with pytest.raises(HQPConfigError, match=message):
        setattr(qp, name, value)
    assert getattr(qp, name) == kept


def test_assigned_values_are_stored_as_the_constructor_stores_them():
    qp = HierarchicalQP(3)
    qp.regularization, qp.equality_band, qp.inequality_band = 1, np.float32(0.5), np.int64(0)
    qp.shortcut, qp.log_failures = np.False_, np.True_
    assert [type(v) for v in (qp.regularization, qp.equality_band, qp.inequality_band)] == [float] * 3
    assert (qp.regularization, qp.equality_band, qp.inequality_band) == (1.0, 0.5, 0.0)
    assert qp.shortcut is False and qp.log_failures is True


def test_n_is_read_only():
    """The levels' solvers are sized for n: assigning it is refused, the solver keeps working."""
    qp = HierarchicalQP(3)
    assert qp.solve([Level(A_ineq=np.eye(3)[:1], b_ineq=np.array([-1.0]))]).ok
    with pytest.raises(AttributeError, match=r"n is read-only \(it is 3, assigned 4\).*another HierarchicalQP"):
        qp.n = 4
    assert qp.n == 3 and qp.solve([Level(A_ineq=np.eye(3)[:1], b_ineq=np.array([-2.0]))]).ok


def _stack_that_uses_every_value():
    """x0 <= -1, then x1 = 0.5, then x = (1, 2, 1): level 2 pushes against both frozen rows, and λ
    shrinks its x2."""
    return [Level(A_ineq=np.array([[1.0, 0.0, 0.0]]), b_ineq=np.array([-1.0])),
            Level(A_eq=np.array([[0.0, 1.0, 0.0]]), b_eq=np.array([0.5])),
            Level(A_eq=np.eye(3), b_eq=np.array([1.0, 2.0, 1.0]))]


@pytest.mark.parametrize(("name", "value"), [("regularization", 1e-2), ("regularization", 0.0),
                                             ("equality_band", 1e-3), ("inequality_band", 1e-3)])
def test_a_solve_after_an_assignment_uses_the_new_value(make_qp, name, value):
    """The kept solvers are updated with every solve's arrays, λ and the frozen bands included: a
    solve after the change is the one of a new HierarchicalQP with the new value."""
    qp = make_qp(3)
    before = qp.solve(_stack_that_uses_every_value())
    kept = list(qp._workspaces[0])
    setattr(qp, name, value)
    after = qp.solve(_stack_that_uses_every_value())
    fresh = make_qp(3, **{name: value}).solve(_stack_that_uses_every_value())
    assert before.ok and after.ok and fresh.ok
    assert all(a is b for a, b in zip(qp._workspaces[0], kept))  # the same solvers, updated
    assert np.abs(after.x - before.x).max() > 1e-5
    np.testing.assert_allclose(after.x, fresh.x, rtol=0, atol=1e-12 if qp.solver == "daqp" else 1e-9)


def test_assigned_values_survive_pickling_and_the_copies_check_theirs():
    import copy
    import pickle

    qp = HierarchicalQP(3, solver="daqp")
    qp.solve(_stack_that_uses_every_value())
    qp.regularization, qp.shortcut = 1e-2, False
    expected = qp.solve(_stack_that_uses_every_value()).x
    for clone in (pickle.loads(pickle.dumps(qp)), copy.deepcopy(qp)):
        assert (clone.n, clone.regularization, clone.shortcut) == (3, 1e-2, False)
        np.testing.assert_allclose(clone.solve(_stack_that_uses_every_value()).x, expected, rtol=0, atol=1e-12)
        with pytest.raises(HQPConfigError, match="equality_band"):
            clone.equality_band = -1.0
        with pytest.raises(AttributeError, match="read-only"):
            clone.n = 2
    assert qp.regularization == 1e-2 and qp.equality_band == 1e-5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(solver_settings=[("max_iter", 5)]),
         r"solver_settings must be a mapping .*, got list \[\('max_iter', 5\)\]"),
        (dict(retry_settings=[("tau", 0.9)]), r"retry_settings must be a mapping .*, got list"),
        (dict(retry_settings=[]), r"retry_settings must be a mapping .*, got list \[\]"),
        (dict(solver_settings="max_iter=5"), r"solver_settings must be a mapping .*, got str"),
        (dict(solver_settings={1: 5}), r"solver_settings: a setting's name must be a string, got 1 \(int\)"),
        (dict(retry_settings={b"tau": 0.9}),
         r"retry_settings: a setting's name must be a string, got b'tau' \(bytes\)"),
        (dict(solver="daqp", solver_settings={("iter_limit",): 5}),
         r"solver_settings: a setting's name must be a string"),
    ],
)
def test_settings_that_are_not_a_mapping_of_names_are_refused(kwargs, message):
    with pytest.raises(HQPConfigError, match=message):
        HierarchicalQP(3, **kwargs)


def test_settings_may_be_any_mapping():
    from types import MappingProxyType

    qp = HierarchicalQP(3, solver_settings=MappingProxyType({"max_iter": 50}), retry_settings=MappingProxyType({}))
    assert qp.settings["max_iter"] == 50 and dict(qp.retry_settings) == {}
