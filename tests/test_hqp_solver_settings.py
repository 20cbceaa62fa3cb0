"""HierarchicalQP's settings at the edges of their ranges: the smallest problem, zero bands and
regularization accepted, tolerances that must be positive refused at zero."""

from __future__ import annotations

import numpy as np
import pytest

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
