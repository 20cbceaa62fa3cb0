"""Level.is_empty and HQPBatchResult.ok: a level with rows of one kind only is not empty; a problem
that failed at level 0 is not ok."""

import numpy as np

from nullspace_rl.hqp.level import Level
from nullspace_rl.hqp.result import HQPBatchResult


def test_a_level_with_rows_of_one_kind_only_is_not_empty():
    """``is_empty`` holds for a level without rows only; equality-only and inequality-only levels
    have rows."""
    row, rhs = np.array([[1.0, 0.0]]), np.array([1.0])
    assert Level().is_empty
    assert not Level(A_eq=row, b_eq=rhs).is_empty
    assert not Level(A_ineq=row, b_ineq=rhs).is_empty


def test_a_batch_problem_that_failed_at_level_0_is_not_ok():
    """``ok`` is True exactly for the problems whose ``failed_level`` is -1 (0 is the first level)."""
    res = HQPBatchResult(
        x=np.zeros((3, 2)), has_x=np.array([True, False, True]), slacks=[np.zeros((3, 1)), np.zeros((3, 1))],
        failed_level=np.array([-1, 0, 1]), status=(("solved", "solved"), ("FAIL", "skipped"), ("solved", "FAIL")),
        iterations=np.zeros((3, 2), dtype=np.int64),
    )
    assert res.ok.tolist() == [True, False, False]
    assert [res.element(i).ok for i in range(3)] == res.ok.tolist()
