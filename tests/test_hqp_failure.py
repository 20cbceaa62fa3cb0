"""Solver failures: never NaN, the last good level's solution, counted and logged."""

import logging

import numpy as np
import piqp
import pytest

from nullspace_rl.hqp import HierarchicalQP, Level
from nullspace_rl.hqp.workspace import LevelWorkspace


def stack(n=3):
    """Limits that bind (PIQP needed at every level), a task, a posture level."""
    # 0.1 <= x_j <= 0.5: x = 0 is outside
    limits = Level(A_ineq=np.vstack([np.eye(n), -np.eye(n)]), b_ineq=np.repeat([0.5, -0.1], n))
    task = Level(A_eq=np.ones((1, n)), b_eq=np.array([3.0]))
    posture = Level(A_eq=np.eye(n), b_eq=np.arange(n, dtype=float))
    return [limits, task, posture]


def fail_at(monkeypatch, level_index, status=piqp.PIQP_UNSOLVED):
    """Make the workspace of one level report ``status`` after solving."""
    original = LevelWorkspace.solve

    def solve(self):
        real = original(self)
        return status if len(self.key) == level_index + 1 else real

    monkeypatch.setattr(LevelWorkspace, "solve", solve)


def test_lower_level_failure_keeps_previous_solution(monkeypatch, caplog):
    levels = stack()
    expected = HierarchicalQP(3).solve(levels[:1]).x
    qp = HierarchicalQP(3)
    fail_at(monkeypatch, 1)
    with caplog.at_level(logging.WARNING, logger="nullspace_rl.hqp.solver"):
        res = qp.solve(levels)
    assert not res.ok and res.failed_level == 1 and res.num_solved == 1
    assert res.status == ("solved", "PIQP_UNSOLVED", "skipped")
    np.testing.assert_array_equal(res.x, expected)
    assert np.isfinite(res.x).all()
    assert res.slacks[0] is not None and res.slacks[1] is None and res.slacks[2] is None
    assert qp.failure_count == 1
    assert len(caplog.records) == 1 and "level 1 of 3 failed" in caplog.records[0].getMessage()
    qp.solve(levels)
    assert qp.failure_count == 2


def test_level_zero_failure_gives_no_solution(monkeypatch):
    qp = HierarchicalQP(3)
    fail_at(monkeypatch, 0, piqp.PIQP_NUMERICS)
    res = qp.solve(stack())
    assert res.x is None and not res.ok and res.failed_level == 0
    assert res.slacks == [None, None, None]
    assert qp.failure_count == 1


def test_failure_below_only_empty_levels_gives_no_solution(monkeypatch):
    """An empty level solves nothing: a failure right below it has no solution to fall back on."""
    qp = HierarchicalQP(3)
    fail_at(monkeypatch, 1, piqp.PIQP_NUMERICS)
    res = qp.solve([Level(), *stack()])
    assert res.x is None and res.failed_level == 1 and res.status[:2] == ("empty", "PIQP_NUMERICS")


def test_non_finite_solution_is_a_failure(monkeypatch):
    qp = HierarchicalQP(3)
    original = LevelWorkspace.x

    def x(self):
        return np.full(self.n, np.nan) if len(self.key) == 3 else original.fget(self)

    monkeypatch.setattr(LevelWorkspace, "x", property(x))
    res = qp.solve(stack())
    assert res.failed_level == 2 and res.status[2] == "non_finite"
    assert np.isfinite(res.x).all()


def test_failures_are_logged_unless_the_caller_logs_them(caplog):
    for log_failures, records in ((True, 1), (False, 0)):
        caplog.clear()
        qp = HierarchicalQP(3, max_iter=1, shortcut=False, log_failures=log_failures)
        with caplog.at_level(logging.WARNING, logger="nullspace_rl.hqp.solver"):
            result = qp.solve(stack())
        assert not result.ok and qp.failure_count == 1 and len(caplog.records) == records


def test_real_iteration_limit(caplog):
    qp = HierarchicalQP(3, max_iter=1, shortcut=False)
    with caplog.at_level(logging.WARNING):
        res = qp.solve(stack())
    assert res.failed_level == 0 and res.x is None
    assert res.status[0] == "PIQP_MAX_ITER_REACHED"
    assert res.iterations[0] == 2  # the attempt and its retry
    assert qp.failure_count == 1 and qp.retry_count == 1
    assert "level 0 of 3 failed" in caplog.text


def test_retry_rescues_a_failed_attempt():
    levels = stack()
    expected = HierarchicalQP(3).solve(levels)
    qp = HierarchicalQP(3, max_iter=1, retry_settings={"max_iter": 100})
    res = qp.solve(levels)
    assert res.ok and qp.failure_count == 0 and qp.retry_count == 3
    np.testing.assert_allclose(res.x, expected.x, atol=1e-9)


def test_solver_recovers_after_failure(monkeypatch):
    levels = stack()
    qp = HierarchicalQP(3)
    with monkeypatch.context() as m:
        fail_at(m, 1)
        assert not qp.solve(levels).ok
    res = qp.solve(levels)
    assert res.ok
    np.testing.assert_allclose(res.x, HierarchicalQP(3).solve(levels).x, atol=1e-9)


@pytest.mark.parametrize("bad", [[1.0, 2.0], "level"])
def test_not_a_level(bad):
    from nullspace_rl.hqp import HQPConfigError

    with pytest.raises(HQPConfigError, match="level 0"):
        HierarchicalQP(2).solve([bad])


# ------------------------------------------------------------------------------------- DAQP backend
def fail_daqp(monkeypatch, exitflag):
    """Make every DAQP solve report ``exitflag`` (after really solving) while ``switch["on"]``."""
    import daqp

    real = daqp.Model
    switch = {"on": True}

    class Failing:
        def __init__(self):
            object.__setattr__(self, "_model", real())

        def __getattr__(self, name):
            return getattr(self._model, name)

        def __setattr__(self, name, value):
            setattr(self._model, name, value)

        def solve(self):
            x, fval, flag, info = self._model.solve()
            return x, fval, exitflag if switch["on"] else flag, info

    monkeypatch.setattr(daqp, "Model", Failing)
    return switch


def test_daqp_failure_falls_back_to_piqp(monkeypatch):
    """A level DAQP fails on is solved by PIQP on the same arrays: same solution, counted as a retry."""
    levels = stack()
    expected = HierarchicalQP(3).solve(levels)
    fail_daqp(monkeypatch, -1)
    qp = HierarchicalQP(3, solver="daqp")
    res = qp.solve(levels)
    assert res.ok and qp.failure_count == 0 and qp.retry_count == 3
    np.testing.assert_allclose(res.x, expected.x, atol=1e-9)


def test_daqp_and_piqp_fallback_failure_is_reported(monkeypatch):
    fail_daqp(monkeypatch, -4)
    qp = HierarchicalQP(3, solver="daqp", max_iter=1, retry_settings={}, shortcut=False)
    res = qp.solve(stack())
    assert res.failed_level == 0 and res.x is None and res.status[0] == "PIQP_MAX_ITER_REACHED"
    assert qp.failure_count == 1


def test_daqp_recovers_after_failure(monkeypatch):
    levels = stack()
    qp = HierarchicalQP(3, solver="daqp", retry_settings={}, max_iter=1)
    switch = fail_daqp(monkeypatch, -2)
    assert not qp.solve(levels).ok and qp.failure_count == 1
    switch["on"] = False
    res = qp.solve(levels)  # set up afresh after the failure
    assert res.ok and all(it > 0 for it in res.iterations)
    again = qp.solve(levels)  # the update path, warm-started from the last active set
    np.testing.assert_allclose(again.x, res.x, atol=1e-12)
    np.testing.assert_allclose(res.x, HierarchicalQP(3).solve(levels).x, atol=1e-6)
