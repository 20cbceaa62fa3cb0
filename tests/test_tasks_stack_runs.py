"""TaskStack's rows are the concatenation of its tasks' own rows, also for a run of infinite
cylinders whose radius was assigned anew and for a state without memoized point data."""

from __future__ import annotations

import pytest
import torch

from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import CylinderConstraint, PlaneConstraint, TaskStack
from test_tasks_replaced_spheres_and_limits import random_state


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar3")


def _concatenated(tasks, state):
    rows = [t.rows(state) for t in tasks]
    return torch.cat([r.A for r in rows], 1), torch.cat([r.b for r in rows], 1)


def test_a_run_of_infinite_cylinders_uses_a_radius_assigned_anew(robot):
    ee = robot.site("ee")
    tasks = [CylinderConstraint(ee, [0.3, 0.0, 0.3], [0.0, 1.0, 0.0], 0.1),
             CylinderConstraint(ee, [-0.2, 0.0, 0.4], [0.0, 1.0, 0.0], 0.15)]
    stack, state = TaskStack(tasks), random_state(robot, seed=5)
    stack.rows(state)
    tasks[1].radius = 0.3
    A, b, counts = stack.rows(state)
    A_ref, b_ref = _concatenated(tasks, state)
    assert counts == [1, 1]
    torch.testing.assert_close(A, A_ref)
    torch.testing.assert_close(b, b_ref)


class _PointsOnlyState:
    """A state with the robot but without memoized point data: tasks read ``points()``."""

    def __init__(self, state):
        self._state, self.robot, self.q, self.qd = state, state.robot, state.q, state.qd

    def points(self, links, offsets):
        return self._state.points(links, offsets)


def test_a_state_without_point_data_gets_each_tasks_own_rows(robot):
    """Called twice (the second time from the kept plan), the rows are the tasks' own."""
    ee = robot.site("ee")
    tasks = [PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1), PlaneConstraint(ee, [1.0, 0.0, 0.0], -0.5)]
    stack, state = TaskStack(tasks), _PointsOnlyState(random_state(robot, seed=5))
    A_ref, b_ref = _concatenated(tasks, state)
    for _ in range(2):
        A, b, counts = stack.rows(state)
        assert counts == [1, 1]
        torch.testing.assert_close(A, A_ref)
        torch.testing.assert_close(b, b_ref)


def test_one_stack_serves_states_with_and_without_point_data_in_turn(robot):
    """The runs fused for a kinematic state are not reused for a state that has no point data, nor
    the reverse."""
    ee = robot.site("ee")
    tasks = [PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1), PlaneConstraint(ee, [1.0, 0.0, 0.0], -0.5)]
    stack, full = TaskStack(tasks), random_state(robot, seed=5)
    A_ref, b_ref = _concatenated(tasks, full)
    for state in (full, _PointsOnlyState(full), full):
        A, b, _ = stack.rows(state)
        torch.testing.assert_close(A, A_ref)
        torch.testing.assert_close(b, b_ref)
