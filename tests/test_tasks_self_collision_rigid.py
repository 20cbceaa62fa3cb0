"""SelfCollisionConstraint refuses a sphere on a link rigidly fixed to the point's (no joint between
them), as it refuses one on the point's own link: their distance never changes."""

from __future__ import annotations

import pytest
import torch

from nullspace_rl.control import ControllerConfigError, HierarchicalController
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import LinkSphere, SelfCollisionConstraint, TaskConfigError

# Two hinges; the hand is fixed to l2 without a joint and carries the end effector.
XML = """
<mujoco>
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom size="0.05"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <geom size="0.05"/>
        <body name="hand" pos="0.3 0 0">
          <geom size="0.02"/>
          <site name="ee" pos="0.05 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
MATCH = (r"spheres\[1\] is on link 'l2', which the same joints move as point 0's link 'hand' \(no joint "
         r"between them\): their distance never changes")


def _state(robot):
    return robot.state(torch.tensor([[0.3, 1.2]], dtype=torch.float64), torch.tensor([[0.5, -0.4]], dtype=torch.float64))


def test_a_sphere_on_a_link_rigidly_fixed_to_the_points_is_refused():
    """By the task at its first rows or errors, by a controller when it is made."""
    robot = Robot.from_mjcf(XML, end_effector="ee")
    assert robot.link_names[-1] == "hand"
    task = SelfCollisionConstraint(robot.site("ee"), [LinkSphere("l1", [0.0, 0.0, 0.0], 0.05),
                                                      LinkSphere("l2", [0.1, 0.0, 0.0], 0.05)])
    with pytest.raises(TaskConfigError, match=MATCH):
        task.rows(_state(robot))
    with pytest.raises(TaskConfigError, match=MATCH):
        task.error(_state(robot))
    with pytest.raises(ControllerConfigError, match=r"level 0, task 'self_collision': " + MATCH):
        HierarchicalController(robot, [[task]], dt=0.01)


def test_a_sphere_on_a_link_a_joint_moves_relative_to_the_point_is_kept():
    """l1's sphere: j2 lies between it and the hand, so its distance changes and its row acts."""
    robot = Robot.from_mjcf(XML, end_effector="ee")
    task = SelfCollisionConstraint(robot.site("ee"), [LinkSphere("l1", [0.0, 0.0, 0.0], 0.05)])
    rows = task.rows(_state(robot))
    assert rows.A.shape == (1, 1, 2) and float(rows.A[0, 0, 1].abs()) > 1e-3
    task.spheres = [LinkSphere("l2", [0.1, 0.0, 0.0], 0.05)]  # assigned later: refused at the next use
    with pytest.raises(TaskConfigError, match=r"spheres\[0\] is on link 'l2', which the same joints move"):
        task.rows(_state(robot))
