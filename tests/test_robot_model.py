"""Robot models: shipped assets, limits, the MJCF→pytorch-kinematics adapter, scenes and bad input."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from nullspace_rl.robot import JointLimits, PointRef, Robot, RobotModelError, asset_path, load_robot
from nullspace_rl.robot import mjcf_chain

PANDA_RESET = (0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84)

ARM_XML = """
<mujoco>
  <worldbody>
    <body name="l1"><joint name="j1" type="{jtype}"/><geom size="0.05"/>
      <body name="l2" pos="0.3 0 0"><joint name="j2"/><geom size="0.05"/><site name="s" pos="0.2 0 0"/></body>
    </body>
  </worldbody>
</mujoco>
"""


def _f64(*shape):
    return torch.zeros(*shape, dtype=torch.float64)


# ------------------------------------------------------------------------------------------ assets
def test_planar3_asset():
    robot = load_robot("planar3")
    assert robot.dof == 3
    assert robot.joint_names == ("joint1", "joint2", "joint3")
    assert robot.link_names == ("base", "link1", "link2", "link3")
    assert robot.end_effector.link == "link3"
    torch.testing.assert_close(robot.end_effector.offset, torch.tensor([0.2, 0.0, 0.0], dtype=torch.float64))
    lim = robot.limits
    torch.testing.assert_close(lim.position_lower, torch.full((3,), -2.0, dtype=torch.float64))
    torch.testing.assert_close(lim.position_upper, torch.full((3,), 2.0, dtype=torch.float64))
    torch.testing.assert_close(lim.velocity, torch.full((3,), 2.175, dtype=torch.float64))
    torch.testing.assert_close(lim.acceleration, torch.full((3,), 10.0, dtype=torch.float64))
    for field in lim._fields:
        torch.testing.assert_close(getattr(load_robot("planar3", limits="controller").limits, field), getattr(lim, field))
    # at q = 0 the links point along the accumulated zero offsets pi/4, pi/8, 0; the arm stays in z = 0
    p = robot.state(_f64(3)).points(["link1", "link2", "link3"], [[0.5, 0, 0], [0.3, 0, 0], [0.2, 0, 0]]).position[0]
    a1, a2 = math.pi / 4, math.pi / 8
    e1 = torch.tensor([0.5 * math.cos(a1), 0.5 * math.sin(a1), 0.0], dtype=torch.float64)
    e2 = e1 + torch.tensor([0.3 * math.cos(a2), 0.3 * math.sin(a2), 0.0], dtype=torch.float64)
    e3 = e2 + torch.tensor([0.2, 0.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(p, torch.stack([e1, e2, e3]), atol=1e-12, rtol=0)
    q = torch.rand(16, 3, dtype=torch.float64) * 4 - 2
    assert torch.all(robot.state(q).points([robot.end_effector]).position[..., 2].abs() < 1e-12)
    # velocity actuators, one per joint, ctrlrange = velocity limit
    m = robot.model
    assert m.nu == 3 and np.allclose(m.actuator_ctrlrange, [[-2.175, 2.175]] * 3)
    assert np.allclose(m.jnt_range, [[-2, 2]] * 3) and m.jnt_limited.all()


def test_panda_asset_limits():
    hw = load_robot("panda")
    ctrl = load_robot("panda", limits="controller")
    assert hw.dof == 7 and hw.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    assert hw.link_names == ("base",) + tuple(f"link{i}" for i in range(1, 8)) + ("hand",)
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    torch.testing.assert_close(hw.limits.position_upper, t([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]))
    torch.testing.assert_close(hw.limits.position_lower, t([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]))
    torch.testing.assert_close(hw.limits.velocity, t([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]))
    torch.testing.assert_close(hw.limits.acceleration, t([15, 7.5, 10, 12.5, 15, 20, 20]))
    torch.testing.assert_close(ctrl.limits.position_lower, t([-1.5, -1.6, -2.8, -3.0, -2.8, 0.1, -2.8]))
    torch.testing.assert_close(ctrl.limits.position_upper, t([1.5, 1.6, 2.8, -0.15, 2.8, 3.6, 2.8]))
    torch.testing.assert_close(ctrl.limits.velocity, torch.full((7,), 2.0, dtype=torch.float64))
    torch.testing.assert_close(ctrl.limits.acceleration, torch.full((7,), 1.0, dtype=torch.float64))
    m = hw.model
    assert np.allclose(m.jnt_range[:, 0], hw.limits.position_lower.numpy())
    assert np.allclose(m.actuator_ctrlrange[:, 1], hw.limits.velocity.numpy())
    assert all(m.body_gravcomp[m.body(f"link{i}").id] == 1 for i in range(1, 8))


def test_joints_outside_their_position_limits():
    """The controller limits of the Panda: the bounds themselves are inside, a joint just beyond one
    and a NaN joint are outside."""
    limits = load_robot("panda", limits="controller").limits
    q = [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84]
    assert limits.joints_outside(q) == []
    assert limits.joints_outside(limits.position_lower) == [] and limits.joints_outside(limits.position_upper) == []
    assert limits.joints_outside([1.5001, -1.17, 0.0, -0.1, 0.0, 1.82, float("nan")]) == [0, 3, 6]
    with pytest.raises(ValueError, match=r"q must have shape \(7,\), got \(3,\)"):
        limits.joints_outside([0.0, 0.0, 0.0])


def test_panda_kinematics_from_franka_dh():
    """At q = 0 the flange is at (a7, 0, d1 + d3 + d5 − d_flange) = (0.088, 0, 0.926); ee 0.1 m further."""
    robot = load_robot("panda")
    state = robot.state(_f64(7))
    flange = state.points([robot.site("flange")]).position[0, 0]
    ee = state.points([robot.end_effector]).position[0, 0]
    torch.testing.assert_close(flange, torch.tensor([0.088, 0, 0.926], dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(ee, torch.tensor([0.088, 0, 0.826], dtype=torch.float64), atol=1e-12, rtol=0)
    # at q = 0 the flange frame is diag(1, -1, -1) (z pointing down); the hand is turned by -pi/4 about z
    rot = state.frame("hand").rotation[0]
    c = math.cos(math.pi / 4)
    flange_rot = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    rz = torch.tensor([[c, c, 0], [-c, c, 0], [0, 0, 1]], dtype=torch.float64)  # RotZ(-pi/4)
    expected = flange_rot @ rz
    torch.testing.assert_close(rot, expected, atol=1e-12, rtol=0)


def test_panda_reset_pose_end_effector():
    """The reference: the reset pose puts the end-effector point at about (0.25, 0, 0.38) in the base frame."""
    robot = load_robot("panda")
    ee = robot.state(torch.tensor(PANDA_RESET, dtype=torch.float64)).points([robot.end_effector]).position[0, 0]
    torch.testing.assert_close(ee, torch.tensor([0.25, 0.0, 0.38], dtype=torch.float64), atol=5e-3, rtol=0)


def test_velocity_actuators_track_commands():
    for name, q0 in (("planar3", (0.3, -0.8, -1.3)), ("panda", PANDA_RESET)):
        m = mujoco.MjModel.from_xml_path(asset_path(name))
        d = mujoco.MjData(m)
        d.qpos[:] = q0
        cmd = np.linspace(-0.5, 0.5, m.nu)
        for _ in range(25):  # 50 ms
            d.ctrl[:] = cmd
            mujoco.mj_step(m, d)
        np.testing.assert_allclose(d.qvel, cmd, atol=5e-3)


# ----------------------------------------------------------------------------------------- adapter
def test_stock_pytorch_kinematics_loader_fails_and_ours_works():
    xml = ARM_XML.format(jtype="hinge")
    try:
        pk.build_chain_from_mjcf(xml)
    except KeyError:
        pass  # the bug our adapter exists for (pytorch-kinematics 0.10 with mujoco 4.x)
    else:
        pytest.skip("this pytorch-kinematics/mujoco pair no longer has the joint-type KeyError")
    chain = mjcf_chain.build_chain_from_mjcf(xml)
    assert chain.get_joint_parameter_names() == ["j1", "j2"]
    tf = chain.forward_kinematics(torch.tensor([[0.3, -0.2]], dtype=torch.float64))["l2"]
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:] = [0.3, -0.2]
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(tf.get_matrix()[0, :3, 3].numpy(), d.body("l2").xpos, atol=1e-12)
    robot = Robot.from_mjcf(xml, end_effector="s")
    assert robot.joint_names == ("j1", "j2")


def test_slide_joint_maps_to_prismatic():
    chain = mjcf_chain.build_chain_from_mjcf(ARM_XML.format(jtype="slide"))
    assert [j.joint_type for j in chain.get_joints()] == ["prismatic", "revolute"]


@pytest.mark.parametrize("jtype", ["ball", "free"])
def test_ball_and_free_joints_in_chain_refused(jtype):
    xml = ARM_XML.format(jtype=jtype)
    if jtype == "free":
        xml = xml.replace('<joint name="j1" type="free"/>', '<freejoint name="j1"/>')
    with pytest.raises(RobotModelError, match=rf"'j1'.*{jtype} joint"):
        Robot.from_mjcf(xml, end_effector="s")
    with pytest.raises(RobotModelError, match=f"{jtype} joint"):
        mjcf_chain.build_chain_from_mjcf(xml)


def test_mocap_body_in_chain_refused():
    xml = '<mujoco><worldbody><body name="m" mocap="true"><site name="s"/></body></worldbody></mujoco>'
    with pytest.raises(RobotModelError, match="mocap"):
        Robot.from_mjcf(xml, end_effector="s")


SCENE_XML = """
<mujoco model="scene">
  <option integrator="implicitfast"/>
  <compiler angle="radian"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="object" pos="0.5 0.5 0.5"><freejoint/><geom size="0.03"/></body>
    <body name="cabinet" pos="0 -0.4 0" euler="0 0 3.14159"><geom type="box" size="0.3 0.2 0.4" pos="0 0 0.4"/>
      <site name="cabinet_site"/></body>
    <body name="table" pos="0 0.425 0.3"><geom type="box" size="0.4 0.4 0.3" pos="0 0 -0.3"/></body>
  </worldbody>
</mujoco>
"""


def _panda_scene() -> mujoco.MjModel:
    """The Panda on a table next to a cabinet, with a book rigidly held by the hand: as an env builds it."""
    scene = mujoco.MjSpec.from_string(SCENE_XML)
    panda = mujoco.MjSpec.from_file(asset_path("panda"))
    hand = panda.body("hand")
    book = hand.add_body(name="book", pos=[0, 0, 0.18], quat=[0.7071067811865476, 0, 0, 0.7071067811865476])
    book.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.016, 0.07, 0.1])
    for i, (y, z) in enumerate([(0.07, 0.1), (0.07, -0.1), (-0.07, 0.1), (-0.07, -0.1)]):
        book.add_site(name=f"corner{i}", pos=[0, y, z])
    frame = scene.body("table").add_frame(pos=[0, 0, 0], quat=[0.7071067811865476, 0, 0, 0.7071067811865476])
    frame.attach_body(panda.body("base"), "panda/", "")
    return scene.compile()


def test_robot_in_a_scene():
    model = _panda_scene()
    robot = Robot.from_model(model, end_effector="panda/ee", limits="controller")
    assert robot.joint_names == tuple(f"panda/joint{i}" for i in range(1, 8))
    assert robot.link_names[0] == "table" and robot.link_names[-1] == "panda/hand"
    assert list(robot.qpos_indices) == list(range(7, 14))  # after the free joint's 7 qpos
    assert list(robot.qvel_indices) == list(range(6, 13))
    torch.testing.assert_close(robot.limits.velocity, torch.full((7,), 2.0, dtype=torch.float64))
    corners = [robot.site(f"panda/corner{i}") for i in range(4)]
    assert all(c.link == "panda/hand" for c in corners)
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.limits.position_lower.numpy(), robot.limits.position_upper.numpy(), (5, 7))
    qd = rng.uniform(-1, 1, (5, 7))
    pts = robot.state(q, qd).points(corners + [robot.end_effector])
    data = mujoco.MjData(model)
    for b in range(5):
        data.qpos[robot.qpos_indices] = q[b]
        data.qvel[robot.qvel_indices] = qd[b]
        mujoco.mj_forward(model, data)
        for k, name in enumerate([f"panda/corner{i}" for i in range(4)] + ["panda/ee"]):
            sid = model.site(name).id
            jacp = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            np.testing.assert_allclose(pts.position[b, k].numpy(), data.site_xpos[sid], atol=1e-8, rtol=0)
            np.testing.assert_allclose(pts.jacobian[b, k].numpy(), jacp[:, robot.qvel_indices], atol=1e-8, rtol=0)
    # a site on a body that is not attached to the chain is refused, naming the links
    with pytest.raises(RobotModelError, match=r"cabinet_site.*cabinet.*links: \['table'"):
        robot.site("cabinet_site")
    # a name that is not a string is refused (MuJoCo's name lookup crashes the interpreter on None)
    with pytest.raises(RobotModelError, match="site must be a name .a string., got None"):
        robot.site(None)
    with pytest.raises(RobotModelError, match="end effector must be a name .a string., got None"):
        Robot.from_model(model, end_effector=None)


def test_moved_base_through_model_body_pos():
    model = mujoco.MjModel.from_xml_path(asset_path("panda"))
    model.body_pos[model.body("base").id] = [0.1, 0.2, 0.7]
    robot = Robot.from_model(model)
    q = torch.tensor(PANDA_RESET, dtype=torch.float64)
    ee = robot.state(q).points([robot.end_effector]).position[0, 0]
    ref = load_robot("panda").state(q).points(["hand"], [[0, 0, 0.1]]).position[0, 0]
    torch.testing.assert_close(ee, ref + torch.tensor([0.1, 0.2, 0.7], dtype=torch.float64), atol=1e-12, rtol=0)


def test_joint_subset_locks_the_others_at_qpos0():
    model = mujoco.MjModel.from_xml_path(asset_path("panda"))
    names = ("joint1", "joint2", "joint4", "joint6")
    robot = Robot.from_model(model, joint_names=names)
    assert robot.joint_names == names and robot.dof == 4
    assert list(robot.qpos_indices) == [0, 1, 3, 5]
    q = np.array([0.3, -0.5, -1.5, 1.2])
    qd = np.array([0.2, -0.4, 0.5, 0.1])
    pts = robot.state(q, qd).points([robot.end_effector])
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[robot.qpos_indices] = q
    data.qvel[robot.qvel_indices] = qd
    mujoco.mj_forward(model, data)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, model.site("ee").id)
    np.testing.assert_allclose(pts.position[0, 0].numpy(), data.site("ee").xpos, atol=1e-10)
    np.testing.assert_allclose(pts.jacobian[0, 0].numpy(), jacp[:, robot.qvel_indices], atol=1e-10)
    with pytest.raises(RobotModelError, match=r"chain order"):
        Robot.from_model(model, joint_names=("joint2", "joint1"))
    with pytest.raises(RobotModelError, match=r"\['nope'\].*chain joints: \['joint1'"):
        Robot.from_model(model, joint_names=("joint1", "nope"))


def test_end_effector_as_body_and_explicit_limits():
    robot = load_robot("panda", end_effector="link7")
    assert robot.end_effector == PointRef("link7", robot.end_effector.offset)
    assert torch.count_nonzero(robot.end_effector.offset) == 0
    assert robot.link_names[-1] == "link7" and robot.dof == 7
    lim = JointLimits(*(torch.arange(3, dtype=torch.float64) + i for i in range(4)))
    robot = Robot.from_mjcf(asset_path("planar3"), limits=lim)
    torch.testing.assert_close(robot.limits.velocity, lim.velocity)


# -------------------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.mark.parametrize("shape", [(7 + 1,), (2, 6), (2, 3, 7), ()])
def test_bad_q_shape(panda, shape):
    with pytest.raises(ValueError, match=r"q must have shape \(B, 7\) or \(7,\)"):
        panda.state(torch.zeros(shape, dtype=torch.float64))


def test_batch_mismatch(panda):
    with pytest.raises(ValueError, match=r"q and qd must have the same shape.*\(3, 7\).*\(2, 7\)"):
        panda.state(_f64(3, 7), _f64(2, 7))
    with pytest.raises(ValueError, match=r"qd must have shape"):
        panda.state(_f64(3, 7), _f64(3, 6))


@pytest.mark.parametrize("arg", ["q", "qd"])
@pytest.mark.parametrize("value", [torch.zeros(2, 7, dtype=torch.float32), np.zeros((2, 7), np.float32),
                                   torch.zeros(2, 7, dtype=torch.long), np.zeros((2, 7), np.int64)])
def test_non_float64_refused(panda, arg, value):
    kwargs = {"q": _f64(2, 7), "qd": _f64(2, 7)}
    kwargs[arg] = value
    with pytest.raises(TypeError, match=rf"^{arg} must be float64"):
        panda.state(**kwargs)


def test_numpy_and_lists_accepted(panda):
    a = panda.state(np.zeros(7), [0.1] * 7).points([panda.end_effector])
    b = panda.state(_f64(7), torch.full((7,), 0.1, dtype=torch.float64)).points([panda.end_effector])
    torch.testing.assert_close(a.velocity, b.velocity, atol=0, rtol=0)


@pytest.mark.parametrize("arg", ["q", "qd"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_refused(panda, arg, bad):
    kwargs = {"q": _f64(2, 7), "qd": _f64(2, 7)}
    kwargs[arg][1, 3] = bad
    with pytest.raises(ValueError, match=rf"^{arg} contains NaN or inf"):
        panda.state(**kwargs)


def test_unknown_names(panda):
    state = panda.state(_f64(7))
    with pytest.raises(RobotModelError, match=r"unknown link 'link9'; links: \['base', 'link1'.*'hand'\]"):
        state.points(["link1", "link9"], np.zeros((2, 3)))
    with pytest.raises(RobotModelError, match=r"unknown link 'elbow'; links: \["):
        state.frame("elbow")
    with pytest.raises(RobotModelError, match=r"no site named 'tcp'; sites: \['flange', 'ee'\]"):
        panda.site("tcp")
    with pytest.raises(RobotModelError, match=r"out of range"):
        state.points(torch.tensor([0, 99]), np.zeros((2, 3)))
    with pytest.raises(RobotModelError, match=r"end effector 'tcp' is neither a site nor a body.*sites: \['flange', 'ee'\].*'hand'"):
        Robot.from_mjcf(asset_path("panda"), end_effector="tcp")
    with pytest.raises(RobotModelError, match=r"limit set 'safe' is incomplete.*'joint1:safe:range'"):
        load_robot("panda", limits="safe")
    with pytest.raises(RobotModelError, match=r"no shipped robot named 'ur5'; available: \['planar3', 'panda'\]"):
        load_robot("ur5")


def test_bad_offsets(panda):
    state = panda.state(_f64(4, 7))
    with pytest.raises(ValueError, match=r"offsets must have shape \(K, 3\) = \(2, 3\) or \(B, K, 3\) = \(B, 2, 3\), got \(3, 3\)"):
        state.points(["link1", "hand"], np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"got \(4, 3, 3\)"):
        state.points(["link1", "hand"], np.zeros((4, 3, 3)))
    with pytest.raises(ValueError, match=r"per-batch offsets are for batch 2, the state has batch 4"):
        state.points(["link1", "hand"], np.zeros((2, 2, 3)))
    with pytest.raises(TypeError, match=r"^offsets must be float64"):
        state.points(["link1", "hand"], np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match=r"offsets contain NaN or inf"):
        state.points(["link1", "hand"], np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match=r"offsets must be None when links are PointRefs"):
        state.points([panda.end_effector], np.zeros((1, 3)))
    with pytest.raises(TypeError, match=r"1-D long tensor"):
        state.points(torch.tensor([0.0, 1.0]), np.zeros((2, 3)))


def test_bad_explicit_limits():
    with pytest.raises(RobotModelError, match=r"limits.velocity must have shape \(3,\)"):
        Robot.from_mjcf(asset_path("planar3"), limits=JointLimits(_f64(3), _f64(3), _f64(2), _f64(3)))
    with pytest.raises(TypeError, match="limits must be"):
        Robot.from_mjcf(asset_path("planar3"), limits=3)


_GOOD_LIMITS = dict(
    position_lower=torch.full((3,), -1.0, dtype=torch.float64),
    position_upper=torch.full((3,), 1.0, dtype=torch.float64),
    velocity=torch.full((3,), 2.0, dtype=torch.float64),
    acceleration=torch.full((3,), 3.0, dtype=torch.float64),
)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("position_lower", [-1.0, 1.5, -1.0], r"^limits\.position_lower > position_upper for joints \['joint2'\]"),
        ("velocity", [2.0, 2.0, -2.0], r"^limits\.velocity must be >= 0, is negative for joints \['joint3'\]"),
        ("acceleration", [-3.0, 3.0, 3.0], r"^limits\.acceleration must be >= 0, is negative for joints \['joint1'\]"),
        ("acceleration", [3.0, math.nan, 3.0], r"^limits\.acceleration is NaN for joints \['joint2'\]"),
        ("position_upper", [math.nan, 1.0, 1.0], r"^limits\.position_upper is NaN for joints \['joint1'\]"),
    ],
)
def test_explicit_limits_are_checked_like_limit_sets(field, value, message):
    bad = JointLimits(**{**_GOOD_LIMITS, field: torch.tensor(value, dtype=torch.float64)})
    with pytest.raises(RobotModelError, match=message):
        load_robot("planar3", limits=bad)
    load_robot("planar3", limits=JointLimits(**_GOOD_LIMITS))


@pytest.mark.parametrize(
    "numeric, data, message",
    [
        ("joint2:controller:range", [1.0, -1.0], r"^limit set 'controller': position_lower > position_upper for joints \['joint2'\]"),
        ("joint3:controller:velocity_limit", [math.nan], r"^limit set 'controller': velocity is NaN for joints \['joint3'\]"),
        ("joint1:controller:acceleration_limit", [-1.0], r"^limit set 'controller': acceleration must be >= 0"),
    ],
)
def test_inconsistent_limit_set_names_the_field(numeric, data, message):
    model = mujoco.MjModel.from_xml_path(asset_path("panda"))
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, numeric)
    adr = int(model.numeric_adr[nid])
    model.numeric_data[adr : adr + len(data)] = data
    with pytest.raises(RobotModelError, match=message):
        Robot.from_model(model, limits="controller")


def test_chain_inconsistencies_raise_robot_model_error(monkeypatch):
    """Checks on the built chain raise RobotModelError (not assert, which ``python -O`` drops)."""
    robot = load_robot("planar3")
    robot._joint_ids = robot._joint_ids[::-1]
    with pytest.raises(RobotModelError, match="not in chain order"):
        robot._build_tables()
    from nullspace_rl.robot import model as model_module

    full_chain = model_module.serial_chain_from_model
    monkeypatch.setattr(model_module, "serial_chain_from_model", lambda m, body, joints: full_chain(m, body))
    with pytest.raises(RobotModelError, match=r"chain joints \['joint1', 'joint2', 'joint3'\] differ"):
        Robot.from_mjcf(asset_path("planar3"), joint_names=["joint1", "joint3"])


def test_a_link_is_a_name_or_an_integer_index():
    from nullspace_rl.robot import RobotModelError

    robot = load_robot("planar3")
    assert torch.equal(robot.state(_f64(3)).points([3]).position, robot.state(_f64(3)).points(["link3"]).position)
    for bad in (2.7, True, "link9"):
        with pytest.raises(RobotModelError, match=r"a link is a name or an integer index|unknown link"):
            robot.state(_f64(3)).points([bad])
