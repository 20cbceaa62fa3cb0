"""A level's QP workspace: the memory order of each problem's arrays (what the backend reads without
a copy), DAQP's exit flags as statuses, and PIQP's retry only after a failed attempt."""

from __future__ import annotations

import numpy as np
import pytest

from nullspace_rl.hqp import HierarchicalQP, Level
from nullspace_rl.hqp.workspace import DaqpWorkspace, LevelArrays, LevelWorkspace
from test_hqp_failure import fail_daqp


@pytest.mark.parametrize("order, flag", [("F", "F_CONTIGUOUS"), ("C", "C_CONTIGUOUS")])
def test_each_problems_matrices_are_contiguous_in_the_order_asked(order, flag):
    arrays = LevelArrays(3, 2, 2, 1, key=((2, 0),), order=order)
    for i in range(3):
        assert arrays.H[i].flags[flag] and arrays.G[i].flags[flag]
    assert arrays.H.shape == (3, 4, 4) and arrays.G.shape == (3, 3, 4)


def test_the_backends_read_their_own_memory_order():
    assert LevelWorkspace.order == "F" and DaqpWorkspace.order == "C"


@pytest.mark.parametrize("flag, name", [(-1, "DAQP_INFEASIBLE"), (-2, "DAQP_CYCLING"), (-3, "DAQP_UNBOUNDED"),
                                        (-4, "DAQP_ITERLIMIT"), (-5, "DAQP_NONCONVEX"),
                                        (-6, "DAQP_OVERDETERMINED_INITIAL"), (-9, "DAQP_EXITFLAG_-9")])
def test_a_daqp_failure_flag_is_a_failure_named_by_its_status(flag, name):
    assert DaqpWorkspace.outcome(flag) == (False, name)


@pytest.mark.parametrize("flag, name", [(1, "DAQP_OPTIMAL"), (2, "DAQP_SOFT_OPTIMAL")])
def test_a_positive_daqp_flag_is_a_solution(flag, name):
    assert DaqpWorkspace.outcome(flag) == (True, name)


def test_a_zero_daqp_flag_is_not_a_solution():
    assert DaqpWorkspace.outcome(0)[0] is False


def test_a_solve_that_succeeds_is_not_retried():
    """With the default retry settings, levels PIQP solves at once (first from a fresh setup, then by
    an update) count no retry."""
    qp = HierarchicalQP(2, shortcut=False)
    levels = [Level(A_ineq=np.array([[1.0, 0.0]]), b_ineq=np.array([-1.0])),
              Level(A_eq=np.eye(2), b_eq=np.array([0.5, 0.5]))]
    first = qp.solve(levels)
    assert first.ok and qp.retry_count == 0
    again = qp.solve(levels)
    assert again.ok and qp.retry_count == 0


def test_a_level_solved_by_the_piqp_fallback_counts_both_solvers_iterations(monkeypatch):
    levels = [Level(A_ineq=np.array([[1.0, 0.0], [0.0, 1.0]]), b_ineq=np.array([-1.0, -2.0])),
              Level(A_eq=np.eye(2), b_eq=np.array([0.5, 0.5]))]
    piqp_only = HierarchicalQP(2, shortcut=False).solve(levels)
    fail_daqp(monkeypatch, -1)
    res = HierarchicalQP(2, solver="daqp", shortcut=False).solve(levels)
    assert res.ok and piqp_only.ok
    for p in range(2):
        assert res.iterations[p] >= piqp_only.iterations[p] > 0
