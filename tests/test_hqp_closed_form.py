"""The closed-form minimiser of a level (:func:`~nullspace_rl.hqp.unconstrained.unconstrained_optimum`):
exact per problem of a batch when another problem's matrix is singular, and refused when the matrix
is too close to singular to trust (λ = 0, condition number above 1e12)."""

from __future__ import annotations

import numpy as np

from nullspace_rl.hqp.level import LevelBatch
from nullspace_rl.hqp.unconstrained import unconstrained_optimum


def test_a_singular_problem_in_a_batch_leaves_the_others_solved_exactly():
    """Without damping, problem 0's ``A_eqᵀA_eq`` is singular (one row, two variables): it is not
    found, and problems 1 and 2 get their exact minimisers."""
    A = np.array([[[1.0, 1.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 2.0]], [[1.0, 0.0], [0.0, 1.0]]])
    b = np.array([[1.0, 0.0], [1.0, 4.0], [3.0, -1.0]])
    x, found = unconstrained_optimum(LevelBatch(A_eq=A, b_eq=b), 2, 0.0)
    assert found.tolist() == [False, True, True]
    np.testing.assert_allclose(x[1:], [[1.0, 2.0], [3.0, -1.0]], rtol=1e-14, atol=1e-14)


def test_a_matrix_just_above_the_singular_condition_is_not_taken_in_closed_form():
    """λ = 0: ``A_eqᵀA_eq`` of condition number 1.5e12 counts as singular, 1e11 does not."""
    def rows(cond):
        return np.diag([1.0, 1.0 / np.sqrt(cond)])

    A = np.stack([rows(1.5e12), rows(1e11)])
    b = np.ones((2, 2))
    assert np.linalg.cond(A[0].T @ A[0]) > 1.2e12 and np.linalg.cond(A[1].T @ A[1]) < 2e11
    _, found = unconstrained_optimum(LevelBatch(A_eq=A, b_eq=b), 2, 0.0)
    assert found.tolist() == [False, True]


def test_feasibility_includes_the_boundary_of_every_row():
    """``A_ineq x <= b_ineq`` and ``lo <= F x <= hi`` hold with equality on the boundary."""
    from nullspace_rl.hqp.unconstrained import is_feasible

    x = np.array([[1.0, -2.0], [1.0, -2.0]])
    own = LevelBatch(A_ineq=np.array([[[1.0, 0.0]], [[1.0, 0.0]]]), b_ineq=np.array([[1.0], [0.5]]))
    assert is_feasible(x, own, []).tolist() == [True, False]
    F = np.array([[[0.0, 1.0]], [[0.0, 1.0]]])
    upper = (F, -np.inf, np.array([[-2.0], [-2.5]]))
    assert is_feasible(x, LevelBatch(), [upper]).tolist() == [True, False]
    band = (F, np.array([[-2.0], [-1.5]]), np.array([[0.0], [0.0]]))
    assert is_feasible(x, LevelBatch(), [band]).tolist() == [True, False]


def test_a_level_whose_minimiser_lies_on_its_own_bound_needs_no_qp():
    """``x = 0`` (the minimiser of λ‖x‖²) meets ``x₀ <= 0`` with equality: the level is solved in closed
    form, PIQP is not called (0 iterations)."""
    from nullspace_rl.hqp import HierarchicalQP, Level

    res = HierarchicalQP(2).solve([Level(A_ineq=np.array([[1.0, 0.0]]), b_ineq=np.zeros(1))])
    assert res.iterations == (0,)
    np.testing.assert_array_equal(res.x, np.zeros(2))
