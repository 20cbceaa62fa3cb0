"""Sphere tasks rebuild their tables when their points or spheres are assigned anew (a sphere
obstacle given more points, a self-collision task given other spheres), and a joint-limit task takes
only a whole limits record."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from nullspace_rl.robot import load_robot
from nullspace_rl.robot.types import PointRef
from nullspace_rl.tasks import JointLimits, LinkSphere, SelfCollisionConstraint, SphereConstraint, TaskConfigError
from nullspace_rl.tasks.geometry import PointSet

F64 = torch.float64


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar3")


def random_state(robot, seed=11):
    """Two states of ``robot``: q uniform in [−1.5, 1.5], q̇ in [−1, 1], drawn from ``seed``."""
    g = torch.Generator().manual_seed(seed)
    q = 3.0 * torch.rand(2, robot.dof, generator=g, dtype=F64) - 1.5
    qd = 2 * torch.rand(2, robot.dof, generator=g, dtype=F64) - 1
    return robot.state(q, qd)


def _same_rows(a, b):
    torch.testing.assert_close(a.A, b.A, atol=0, rtol=0)
    torch.testing.assert_close(a.b, b.b, atol=0, rtol=0)


def test_a_sphere_obstacle_given_more_points_has_rows_for_each(robot):
    ee = robot.site("ee")
    elbow = PointRef("link2", torch.tensor([0.1, 0.0, 0.0], dtype=F64))
    task = SphereConstraint(ee, [[0.3, 0.0, 0.3], [0.0, 0.0, 0.5]], 0.1)
    state = random_state(robot)
    assert task.rows(state).b.shape[-1] == 2
    task.points = PointSet([ee, elbow])
    rows = task.rows(state)
    assert task.dim == 4 and rows.b.shape[-1] == 4
    _same_rows(rows, SphereConstraint([ee, elbow], [[0.3, 0.0, 0.3], [0.0, 0.0, 0.5]], 0.1).rows(state))


def test_a_self_collision_task_given_other_spheres_uses_them(robot):
    ee = robot.site("ee")
    task = SelfCollisionConstraint(ee, [LinkSphere("link1", torch.tensor([0.1, 0.0, 0.0], dtype=F64), 0.05)])
    state = random_state(robot)
    before = task.rows(state)
    new = [LinkSphere("base", torch.tensor([0.0, 0.0, 0.1], dtype=F64), 0.08)]
    task.spheres = new
    rows = task.rows(state)
    _same_rows(rows, SelfCollisionConstraint(ee, new).rows(state))
    assert not torch.equal(rows.b, before.b)


def test_a_limits_record_missing_a_field_is_refused(robot):
    lim = robot.limits
    partial = SimpleNamespace(position_lower=lim.position_lower, position_upper=lim.position_upper,
                              velocity=lim.velocity)  # no acceleration
    with pytest.raises(TaskConfigError, match=r"limits must be a JointLimits record with fields"):
        JointLimits(partial, 0.01)
    task = JointLimits(lim, 0.01)
    with pytest.raises(TaskConfigError, match=r"limits must be a JointLimits record with fields"):
        task.limits = partial


def test_a_joint_whose_lower_limit_equals_its_upper_one_is_refused(robot):
    lim = robot.limits
    upper = lim.position_upper.clone()
    upper[1] = lim.position_lower[1]
    pinched = type(lim)(lim.position_lower, upper, lim.velocity, lim.acceleration)
    with pytest.raises(TaskConfigError, match=r"position_lower must be < limits.position_upper; not for joints \[1\]"):
        JointLimits(pinched, 0.01)


def test_a_joint_limit_tasks_new_position_gain_is_used(robot):
    """kp assigned after a call gives the position rows of a task built with it."""
    state = random_state(robot)
    task = JointLimits(robot.limits, 0.01, kp=1.0, kd=2.0)
    before = task.rows(state).b
    task.kp = 16.0
    rows = task.rows(state)
    _same_rows(rows, JointLimits(robot.limits, 0.01, kp=16.0, kd=2.0).rows(state))
    assert not torch.equal(rows.b, before)
