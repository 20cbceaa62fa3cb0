"""Limits of unlimited joints, limit and index bounds at their edges, end effectors and sites that
are not on the chain."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from nullspace_rl.robot import JointLimits, Robot, RobotModelError, load_robot
from nullspace_rl.robot import mjcf_chain

# Two hinges, the first limited and the second not; a finger on a slide joint below the last link.
XML = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1" range="-1 1" limited="true"/>
      <geom size="0.05"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <geom size="0.05"/>
        <site name="ee" pos="0.2 0 0"/>
        <body name="finger" pos="0.25 0 0">
          <joint name="slide" type="slide" axis="1 0 0" range="0 0.04" limited="true"/>
          <geom size="0.01"/>
          <site name="finger_tip" pos="0.01 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _f64(values):
    return torch.tensor(values, dtype=torch.float64)


def test_hardware_limits_of_an_unlimited_joint_are_infinite():
    robot = Robot.from_mjcf(XML, end_effector="ee")
    assert robot.joint_names == ("j1", "j2")
    assert robot.limits.position_lower.tolist() == [-1.0, -np.inf]
    assert robot.limits.position_upper.tolist() == [1.0, np.inf]


def test_limits_at_the_edges_of_their_checks_are_accepted():
    """position_lower == position_upper (a joint held in place) and zero velocity or acceleration
    bounds are valid (the checks are lower ≤ upper and ≥ 0)."""
    limits = JointLimits(position_lower=_f64([-1.0, 0.5, -1.0]), position_upper=_f64([1.0, 0.5, 1.0]),
                         velocity=_f64([2.0, 0.0, 2.0]), acceleration=_f64([0.0, 3.0, 3.0]))
    robot = load_robot("planar3", limits=limits)
    assert robot.limits.position_lower[1] == robot.limits.position_upper[1] == 0.5
    assert robot.limits.velocity[1] == 0.0 and robot.limits.acceleration[0] == 0.0


def test_the_world_body_is_not_an_end_effector():
    model = mujoco.MjModel.from_xml_string(XML)
    with pytest.raises(RobotModelError, match="end effector 'world' is neither a site nor a body"):
        Robot.from_model(model, end_effector="world")


def test_a_site_of_the_world_body_is_not_an_end_effector():
    model = mujoco.MjModel.from_xml_string(XML.replace("<worldbody>", '<worldbody><site name="fixed"/>'))
    with pytest.raises(RobotModelError, match="end effector 'fixed' is a site of the world body, which no joint moves"):
        Robot.from_model(model, end_effector="fixed")


def test_a_state_made_in_inference_mode_is_not_shared_outside_it():
    """The last state is kept for a call at the same q, but its tensors made in inference mode could
    not take part in autograd: outside inference mode the call computes a state of its own."""
    robot = load_robot("planar3")
    q = torch.tensor([0.3, -0.8, -1.3], dtype=torch.float64)
    with torch.inference_mode():
        inside = robot.state(q)
        assert robot.state(q) is inside
    outside = robot.state(q)
    assert outside is not inside and not outside.link_transforms.is_inference()
    offset = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(outside.points(["link3"], offset).position.sum(), offset)
    rotation = outside.link_transforms[0, robot.link_names.index("link3"), :3, :3]  # p = R·offset + t
    torch.testing.assert_close(g[0], rotation.T @ torch.ones(3, dtype=torch.float64))
    with torch.inference_mode():
        assert robot.state(q) is outside  # a state made outside serves inside too


def test_a_site_on_a_jointed_body_below_a_link_is_refused():
    """The finger moves on its own slide joint, which is not a joint of the chain to 'ee': its site is
    not a fixed point of link l2."""
    robot = Robot.from_mjcf(XML, end_effector="ee")
    with pytest.raises(RobotModelError, match="site 'finger_tip' is on body 'finger', which is neither a link"):
        robot.site("finger_tip")


def test_link_and_object_indices_one_past_the_end_are_refused():
    robot = load_robot("planar3")
    n_links = len(robot.link_names)
    with pytest.raises(RobotModelError, match=rf"link indices \[{n_links}\] out of range"):
        robot.point_set(torch.tensor([n_links]))
    robot.point_set(torch.tensor([n_links - 1]))  # the last one is fine
    model = robot.model
    with pytest.raises(RobotModelError, match=rf"body id {model.nbody} out of range \[0, {model.nbody}\)"):
        mjcf_chain.chain_from_model(model, bodies=[model.nbody])
    with pytest.raises(RobotModelError, match=rf"joint id {model.njnt} out of range \[0, {model.njnt}\)"):
        mjcf_chain.chain_from_model(model, joints=[model.njnt])


def test_a_joint_state_of_the_wrong_size_is_named_with_its_own_shape():
    robot = load_robot("planar3")
    with pytest.raises(ValueError, match=r"q must have shape \(B, 3\) or \(3,\), got \(4,\)"):
        robot.state(torch.zeros(4, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"got \(2, 2, 3\)"):
        robot.state(torch.zeros(2, 2, 3, dtype=torch.float64))


def test_joint_names_given_as_one_string_are_refused():
    with pytest.raises(RobotModelError, match="joint_names must be a list of joint names, got the string 'j1'"):
        Robot.from_mjcf(XML, end_effector="ee", joint_names="j1")


# The middle body and its joint have no name: they go by body2 and joint1, as link_names lists them.
NAMELESS = """
<mujoco>
  <worldbody>
    <body name="a">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom size="0.05"/>
      <body pos="0.3 0 0">
        <joint type="hinge" axis="0 0 1"/>
        <geom size="0.05"/>
        <body name="tip" pos="0.3 0 0">
          <joint name="j3" type="hinge" axis="0 0 1"/>
          <geom size="0.05"/>
          <site name="ee" pos="0.1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_a_nameless_body_is_an_end_effector_by_the_name_link_names_gives_it():
    robot = Robot.from_mjcf(NAMELESS, end_effector="ee")
    assert robot.link_names == ("a", "body2", "tip") and robot.joint_names == ("j1", "joint1", "j3")
    middle = Robot.from_mjcf(NAMELESS, end_effector="body2", joint_names=["j1", "joint1"])
    assert middle.link_names == ("a", "body2") and middle.end_effector.link == "body2"
    model = mujoco.MjModel.from_xml_string(NAMELESS)
    data = mujoco.MjData(model)
    data.qpos[:] = [0.4, -0.7, 0.2]
    mujoco.mj_forward(model, data)
    state = middle.state(torch.tensor([0.4, -0.7], dtype=torch.float64))
    torch.testing.assert_close(state.points([middle.end_effector.link], torch.zeros(1, 3, dtype=torch.float64))[0][0, 0],
                               torch.tensor(data.xpos[2], dtype=torch.float64), atol=1e-12, rtol=0)
    with pytest.raises(RobotModelError, match=r"neither a site nor a body of the model; sites: \['ee'\]; "
                                              r"bodies: \['a', 'body2', 'tip'\]"):
        Robot.from_mjcf(NAMELESS, end_effector="body9")


@pytest.mark.parametrize("taken, match", [
    (('name="tip"', 'name="body2"'), r"body 2 has no name, and 'body2', the name it goes by, is another body's"),
    (('name="j3"', 'name="joint1"'), r"joint 1 has no name, and 'joint1', the name it goes by, is another joint's"),
])
def test_a_nameless_body_or_joint_whose_generated_name_another_has_is_refused_naming_it(taken, match):
    """Before, the two shared one frame name of the chain, and the error blamed the joint axes or the
    joint order."""
    with pytest.raises(RobotModelError, match=match + ": give (body 2|joint 1) a name in the model"):
        Robot.from_mjcf(NAMELESS.replace(*taken), end_effector="ee")
