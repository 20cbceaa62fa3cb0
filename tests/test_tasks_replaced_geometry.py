"""Geometric constraints keep their constant maps between calls; a parameter assigned anew (a plane's
normal or offset, a box's corners, a cylinder's centre, axis, radius or height) gives, from the next
call on, the rows of a task built with it."""

from __future__ import annotations

import pytest
import torch

from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import BoxConstraint, CylinderConstraint, PlaneConstraint

F64 = torch.float64


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar3")


def _state(robot):
    g = torch.Generator().manual_seed(7)
    lo, hi = robot.limits.position_lower + 0.1, robot.limits.position_upper - 0.1
    q = lo + (hi - lo) * torch.rand(3, robot.dof, generator=g, dtype=F64)
    qd = 2 * torch.rand(3, robot.dof, generator=g, dtype=F64) - 1
    return robot.state(q, qd)


def _check(robot, task, fresh, **new):
    state = _state(robot)
    before = task.rows(state)
    for name, value in new.items():
        setattr(task, name, value)
    after, expected = task.rows(state), fresh.rows(state)
    torch.testing.assert_close(after.A, expected.A, atol=0, rtol=0)
    torch.testing.assert_close(after.b, expected.b, atol=0, rtol=0)
    assert not (torch.equal(after.A, before.A) and torch.equal(after.b, before.b))


def test_a_planes_new_normal_is_used(robot):
    ee = robot.site("ee")
    _check(robot, PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1), PlaneConstraint(ee, [1.0, 0.0, 0.0], 0.1),
           normal=[1.0, 0.0, 0.0])


def test_a_planes_new_offset_is_used(robot):
    ee = robot.site("ee")
    _check(robot, PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1), PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.3), offset=0.3)


@pytest.mark.parametrize("corner, value", [("lower", [-0.5, -0.4, -0.3]), ("upper", [0.9, 0.8, 0.7])],
                         ids=["lower", "upper"])
def test_a_boxs_new_corner_is_used(robot, corner, value):
    ee = robot.site("ee")
    corners = {"lower": [-1.0, -1.0, -1.0], "upper": [1.0, 1.0, 1.0]}
    _check(robot, BoxConstraint(ee, **corners), BoxConstraint(ee, **{**corners, corner: value}), **{corner: value})


@pytest.mark.parametrize("height", [None, 0.2], ids=["infinite", "finite"])
@pytest.mark.parametrize("name, value", [("center", [0.1, 0.0, 0.2]), ("axis", [1.0, 0.0, 0.0]), ("radius", 0.05)],
                         ids=["center", "axis", "radius"])
def test_a_cylinders_new_centre_axis_or_radius_is_used(robot, height, name, value):
    ee = robot.site("ee")
    params = {"center": [0.3, 0.0, 0.3], "axis": [0.0, 1.0, 0.0], "radius": 0.1, "height": height}
    _check(robot, CylinderConstraint(ee, **params), CylinderConstraint(ee, **{**params, name: value}), **{name: value})


def test_a_cylinders_new_height_is_used(robot):
    ee = robot.site("ee")
    params = {"center": [0.3, -0.5, 0.3], "axis": [0.0, 1.0, 0.0], "radius": 0.1}
    _check(robot, CylinderConstraint(ee, **params, height=0.2), CylinderConstraint(ee, **params, height=0.3),
           height=0.3)
