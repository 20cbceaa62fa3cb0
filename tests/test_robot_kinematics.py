"""Kinematics of nullspace_rl.robot against MuJoCo itself, finite differences and pytorch-kinematics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from nullspace_rl.robot import KinematicState, Robot, load_robot

N_CONFIGS = 24
TOL = 1e-8

# A test chain exercising what the shipped arms do not: hinge anchors away from the body origin, a body
# with two joints (hinge + slide), a slide joint, non-unit and oblique axes, fixed bodies inside the
# chain, a rotated base, sites on a fixed child body, a free-floating body elsewhere in the scene, and
# joint references (``ref``: MuJoCo moves a joint by qpos − ref), also on joints that "generic_locked"
# locks (at their ref, where MuJoCo's pose is the model's own).
GENERIC_XML = """
<mujoco model="generic">
  <compiler angle="radian"/>
  <worldbody>
    <body name="floater" pos="1 1 1"><freejoint name="float"/><geom size="0.05"/></body>
    <body name="base" pos="0.1 -0.2 0.3" quat="0.9 0.1 -0.3 0.2">
      <geom size="0.05"/>
      <body name="a" pos="0 0 0.2" euler="0.3 -0.2 0.5">
        <joint name="ja" type="hinge" axis="0 1 1" pos="0.05 0.02 -0.1" ref="0.4"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
        <body name="b" pos="0.3 0 0">
          <joint name="jb1" type="hinge" axis="1 0 0" pos="0 0.03 0" ref="-0.6"/>
          <joint name="jb2" type="slide" axis="0.2 0.3 1" ref="0.05"/>
          <geom type="capsule" fromto="0 0 0 0 0.25 0" size="0.02"/>
          <body name="fixed" pos="0 0.25 0" euler="0.1 0.2 0.3">
            <geom size="0.02"/>
            <body name="c" pos="0.1 0 0.05" quat="0.5 0.5 0.5 0.5">
              <joint name="jc" type="slide" axis="1 1 0"/>
              <geom size="0.02"/>
              <body name="d" pos="0 0 0.1">
                <joint name="jd" type="hinge" axis="0 0 1" pos="0.01 0.0 0.02" ref="-0.3"/>
                <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.015"/>
                <site name="tip" pos="0.15 0.01 -0.02"/>
                <body name="tool" pos="0.05 0.02 0.0" euler="0.4 0 0.2">
                  <geom size="0.01"/>
                  <site name="tool_site" pos="0.02 0.03 0.04"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _generic_robot():
    return Robot.from_mjcf(GENERIC_XML, end_effector="tip")


ROBOTS = {
    "planar3": lambda: load_robot("planar3"),
    "panda": lambda: load_robot("panda"),
    "generic": _generic_robot,
    "generic_locked": lambda: Robot.from_mjcf(GENERIC_XML, end_effector="tip", joint_names=["ja", "jc", "jd"]),
}
END_EFFECTOR_SITE = {"planar3": "ee", "panda": "ee", "generic": "tip", "generic_locked": "tip"}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request) -> Robot:
    robot = ROBOTS[request.param]()
    robot.test_name = request.param
    return robot


def _random_states(robot: Robot, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.limits.position_lower.numpy(), -2.5)
    hi = np.minimum(robot.limits.position_upper.numpy(), 2.5)
    q = rng.uniform(lo, hi, size=(n, robot.dof))
    qd = rng.uniform(-1.5, 1.5, size=(n, robot.dof))
    return q, qd


def _mj_data(robot: Robot, q: np.ndarray, qd: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(robot.model)
    data.qpos[robot.qpos_indices] = q
    data.qvel[robot.qvel_indices] = qd
    mujoco.mj_forward(robot.model, data)
    return data


def _body_points(robot: Robot, rng: np.random.Generator, k: int) -> tuple[list[str], np.ndarray]:
    links = [robot.link_names[i] for i in rng.integers(0, len(robot.link_names), size=k)]
    return links, rng.normal(scale=0.2, size=(k, 3))


def test_points_match_mujoco(robot):
    """FK, J (positional), J̇q̇ and ṗ of random points on random links vs mj_jac / mj_jacDot."""
    model = robot.model
    q, qd = _random_states(robot, N_CONFIGS)
    rng = np.random.default_rng(1)
    links, offsets = _body_points(robot, rng, 6)
    state = robot.state(torch.from_numpy(q), torch.from_numpy(qd))
    pts = state.points(links, torch.from_numpy(offsets))
    assert pts.position.shape == (N_CONFIGS, 6, 3)
    assert pts.jacobian.shape == (N_CONFIGS, 6, 3, robot.dof)
    for b in range(N_CONFIGS):
        data = _mj_data(robot, q[b], qd[b])
        for k, (link, offset) in enumerate(zip(links, offsets)):
            body = model.body(link).id
            p = data.xpos[body] + data.xmat[body].reshape(3, 3) @ offset
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jac(model, data, jacp, jacr, p, body)
            jdp, jdr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacDot(model, data, jdp, jdr, p, body)
            cols = robot.qvel_indices
            np.testing.assert_allclose(pts.position[b, k].numpy(), p, atol=TOL, rtol=0)
            np.testing.assert_allclose(pts.jacobian[b, k].numpy(), jacp[:, cols], atol=TOL, rtol=0)
            np.testing.assert_allclose(pts.velocity[b, k].numpy(), jacp @ data.qvel, atol=TOL, rtol=0)
            np.testing.assert_allclose(pts.bias_acceleration[b, k].numpy(), jdp @ data.qvel, atol=TOL, rtol=0)


def test_sites_match_mujoco(robot):
    """Sites of the model (on chain links or on bodies fixed to them) vs data.site_xpos and mj_jacSite."""
    model = robot.model
    names = [model.site(i).name for i in range(model.nsite)]
    refs = [robot.site(n) for n in names]
    q, qd = _random_states(robot, N_CONFIGS, seed=2)
    state = robot.state(q, qd)
    pts = state.points(refs)
    for b in range(N_CONFIGS):
        data = _mj_data(robot, q[b], qd[b])
        for k, name in enumerate(names):
            sid = model.site(name).id
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jacp, jacr, sid)
            np.testing.assert_allclose(pts.position[b, k].numpy(), data.site_xpos[sid], atol=TOL, rtol=0)
            np.testing.assert_allclose(pts.jacobian[b, k].numpy(), jacp[:, robot.qvel_indices], atol=TOL, rtol=0)


def test_end_effector_is_the_ee_site(robot):
    model = robot.model
    q, qd = _random_states(robot, 4, seed=3)
    pts = robot.state(q, qd).points([robot.end_effector])
    name = END_EFFECTOR_SITE[robot.test_name]
    for b in range(4):
        data = _mj_data(robot, q[b], qd[b])
        np.testing.assert_allclose(pts.position[b, 0].numpy(), data.site(name).xpos, atol=TOL, rtol=0)


def test_frames_match_mujoco(robot):
    """Rotation, ω, J_ω and J̇_ω q̇ of every link vs xmat, mj_objectVelocity, mj_jacBody, mj_jacDot."""
    model = robot.model
    q, qd = _random_states(robot, N_CONFIGS, seed=4)
    state = robot.state(q, qd)
    frames = {link: state.frame(link) for link in robot.link_names}
    for b in range(N_CONFIGS):
        data = _mj_data(robot, q[b], qd[b])
        for link, fr in frames.items():
            body = model.body(link).id
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacBody(model, data, jacp, jacr, body)
            jdp, jdr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacDot(model, data, jdp, jdr, data.xpos[body], body)
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
            np.testing.assert_allclose(fr.rotation[b].numpy(), data.xmat[body].reshape(3, 3), atol=TOL, rtol=0)
            np.testing.assert_allclose(fr.angular_jacobian[b].numpy(), jacr[:, robot.qvel_indices], atol=TOL, rtol=0)
            np.testing.assert_allclose(fr.angular_velocity[b].numpy(), vel[:3], atol=TOL, rtol=0)
            np.testing.assert_allclose(fr.angular_bias_acceleration[b].numpy(), jdr @ data.qvel, atol=TOL, rtol=0)


def test_bias_acceleration_matches_finite_differences(robot):
    """J̇q̇ ≈ (J(q + h q̇) − J(q − h q̇)) q̇ / 2h, positional and angular (independent of MuJoCo)."""
    q, qd = _random_states(robot, N_CONFIGS, seed=5)
    rng = np.random.default_rng(6)
    links, offsets = _body_points(robot, rng, 5)
    q, qd, offsets = torch.from_numpy(q), torch.from_numpy(qd), torch.from_numpy(offsets)
    h = 1e-5
    here = robot.state(q, qd)
    plus, minus = robot.state(q + h * qd), robot.state(q - h * qd)
    pts, pp, pm = (s.points(links, offsets) for s in (here, plus, minus))
    fd = torch.einsum("bkin,bn->bki", pp.jacobian - pm.jacobian, qd) / (2 * h)
    torch.testing.assert_close(pts.bias_acceleration, fd, atol=1e-7, rtol=0)
    # ṗ is the time derivative of p along q̇
    fd_vel = (pp.position - pm.position) / (2 * h)
    torch.testing.assert_close(pts.velocity, fd_vel, atol=1e-7, rtol=0)
    for link in robot.link_names:
        f, fp, fm = here.frame(link), plus.frame(link), minus.frame(link)
        fd_ang = torch.einsum("bin,bn->bi", fp.angular_jacobian - fm.angular_jacobian, qd) / (2 * h)
        torch.testing.assert_close(f.angular_bias_acceleration, fd_ang, atol=1e-7, rtol=0)


def test_jacobian_agrees_with_pytorch_kinematics(robot):
    """Cross-check of the adapter: pk's own SerialChain.jacobian at the end effector equals ours."""
    q, qd = _random_states(robot, N_CONFIGS, seed=7)
    q = torch.from_numpy(q)
    pts = robot.state(q).points([robot.end_effector])
    frame = robot.state(q).frame(robot.end_effector.link)
    jac_pk = robot.chain.jacobian(q, locations=robot.end_effector.offset.expand(N_CONFIGS, 3))
    torch.testing.assert_close(jac_pk[:, :3], pts.jacobian[:, 0], atol=TOL, rtol=0)
    torch.testing.assert_close(jac_pk[:, 3:], frame.angular_jacobian, atol=TOL, rtol=0)


def test_batch_equals_single_calls(robot):
    q, qd = _random_states(robot, 64, seed=8)
    rng = np.random.default_rng(9)
    links, offsets = _body_points(robot, rng, 4)
    batched = robot.state(q, qd).points(links, offsets)
    for b in range(64):
        single = robot.state(q[b], qd[b]).points(links, offsets)
        for field in batched._fields:
            torch.testing.assert_close(getattr(batched, field)[b : b + 1], getattr(single, field), atol=1e-13, rtol=0)


def test_per_batch_offsets_equal_shared_offsets(robot):
    q, qd = _random_states(robot, 8, seed=10)
    rng = np.random.default_rng(11)
    links, offsets = _body_points(robot, rng, 3)
    state = robot.state(q, qd)
    shared = state.points(links, offsets)
    per_batch = state.points(links, np.broadcast_to(offsets, (8, 3, 3)).copy())
    for field in shared._fields:
        torch.testing.assert_close(getattr(shared, field), getattr(per_batch, field), atol=0, rtol=0)
    # different offsets per batch element: each row equals a shared-offset call with that row's offsets
    varying = rng.normal(scale=0.1, size=(8, 3, 3))
    pts = state.points(robot.link_indices(links), varying)
    for b in range(8):
        ref = state.points(links, varying[b])
        torch.testing.assert_close(pts.position[b], ref.position[b], atol=1e-14, rtol=0)
        torch.testing.assert_close(pts.bias_acceleration[b], ref.bias_acceleration[b], atol=1e-14, rtol=0)


def test_link_origins_and_transforms(robot):
    q, qd = _random_states(robot, 3, seed=12)
    state = robot.state(q, qd)
    pts = state.points(list(robot.link_names))  # offsets None = link origins
    transforms = state.link_transforms
    assert transforms.shape == (3, len(robot.link_names), 4, 4)
    torch.testing.assert_close(pts.position, transforms[..., :3, 3], atol=0, rtol=0)
    for b in range(3):
        data = _mj_data(robot, q[b], qd[b])
        for k, link in enumerate(robot.link_names):
            np.testing.assert_allclose(pts.position[b, k].numpy(), data.body(link).xpos, atol=TOL, rtol=0)


def test_zero_velocity_default():
    robot = load_robot("panda")
    q = torch.zeros(2, 7, dtype=torch.float64)
    state = robot.state(q)
    pts = state.points([robot.end_effector])
    assert torch.count_nonzero(state.qd) == 0
    assert torch.count_nonzero(pts.velocity) == 0 and torch.count_nonzero(pts.bias_acceleration) == 0


def test_state_at_the_same_joint_state_is_kept():
    """The last state is returned again at equal q, q̇ (values, not identity); anything else, a new one."""
    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=torch.float64)
    qd = torch.tensor([[0.1, 0.0, -0.2]], dtype=torch.float64)
    first = robot.state(q, qd)
    assert robot.state(q.clone(), qd.clone()) is first
    q[0, 0] = 0.31  # in place: the kept copy is not the caller's tensor
    moved = robot.state(q, qd)
    assert moved is not first and float(first.q[0, 0]) == 0.3
    torch.testing.assert_close(moved.q, q, atol=0, rtol=0)
    assert robot.state(q, qd + 1e-12) is not moved
    assert robot.state(q.expand(2, 3), qd.expand(2, 3)) is not moved  # another batch shape
    tracked = q.clone().requires_grad_(True)
    assert robot.state(tracked, qd) is not robot.state(tracked, qd)  # autograd: never shared


def _fields_equal(a, b) -> None:
    for field in a._fields:
        torch.testing.assert_close(getattr(a, field), getattr(b, field), atol=0, rtol=0)


def test_point_data_is_the_points_side_by_side(robot):
    q, qd = _random_states(robot, 5, seed=13)
    links, offsets = _body_points(robot, np.random.default_rng(14), 4)
    state = robot.state(q, qd)
    ps = robot.point_set(links, offsets)
    ref = state.points(ps)
    data = state.point_data(ps)
    n = robot.dof
    assert data.shape == (5, 4, 3, n + 3)
    torch.testing.assert_close(data[..., :n], ref.jacobian, atol=0, rtol=0)
    for col, field in enumerate(("position", "velocity", "bias_acceleration")):
        torch.testing.assert_close(data[..., n + col], getattr(ref, field), atol=0, rtol=0)
    assert state.point_data(ps) is data  # once per state and point set
    _fields_equal(state.points(ps), ref)  # now views of the same numbers
    with pytest.raises(ValueError, match="PointSet"):
        state.point_data(links)


def test_positions_alone_are_the_point_data_positions(robot):
    q, qd = _random_states(robot, 5, seed=17)
    links, offsets = _body_points(robot, np.random.default_rng(18), 4)
    ps = robot.point_set(links, offsets)
    state = robot.state(q, qd)
    p = state.positions(ps)
    assert not state._data  # positions alone: no point data formed
    assert state.positions(ps) is p  # once per state and point set
    reference = robot.state(q, qd).point_data(ps)[..., -3]
    torch.testing.assert_close(p, reference, atol=0, rtol=0)
    evaluated = robot.state(q + 0.1, qd)
    data = evaluated.point_data(ps)
    assert evaluated.positions(ps).data_ptr() == data[..., -3].data_ptr()  # served from the point data
    with pytest.raises(ValueError, match="PointSet"):
        state.positions(links)
    other = robot.point_set(links, np.broadcast_to(offsets, (3, *offsets.shape)).copy())
    with pytest.raises(ValueError, match="per-batch"):
        state.positions(other)


def test_prefetched_union_serves_each_set_as_a_slice(robot):
    q, qd = _random_states(robot, 6, seed=15)
    rng = np.random.default_rng(16)
    ee = robot.site(END_EFFECTOR_SITE[robot.test_name])
    links, offsets = _body_points(robot, rng, 3)
    sets = [
        robot.point_set([ee]),
        robot.point_set(links, offsets),
        robot.point_set([ee.link, links[1]], np.stack([ee.offset.numpy(), offsets[1]])),  # repeats: not a range
        robot.point_set([ee]),  # the same point again, another set
    ]
    union = robot.point_union(sets)
    assert len(union.points.links) == 4  # ee once, the three body points once
    assert union.members[id(sets[3])][1] == slice(0, 1)
    qt, qdt = torch.from_numpy(q), torch.from_numpy(qd)
    plain = KinematicState(robot, qt, qdt, *robot.transforms(qt))  # its own state, not the one Robot.state keeps
    state = robot.state(q, qd)
    assert state is not plain
    state.prefetch(union)
    for ps in sets:
        torch.testing.assert_close(state.point_data(ps), plain.point_data(ps), atol=1e-15, rtol=0)
        ref, served = plain.points(ps), state.points(ps)
        for field in ref._fields:
            torch.testing.assert_close(getattr(served, field), getattr(ref, field), atol=1e-15, rtol=0)
    with pytest.raises(TypeError, match="PointSet"):
        robot.point_union([links])
    with pytest.raises(ValueError, match="per-batch"):
        robot.point_union([robot.point_set(links, np.broadcast_to(offsets, (6, 3, 3)).copy())])
    other = load_robot("planar3") if robot.test_name != "planar3" else load_robot("panda")
    with pytest.raises(ValueError, match="another robot"):
        other.state(np.zeros(other.dof)).prefetch(union)


def test_state_keeps_copies_of_q_and_qd_except_under_autograd():
    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=torch.float64)
    qd = torch.tensor([[0.1, 0.0, -0.2]], dtype=torch.float64)
    state = robot.state(q, qd)
    assert state.q is not q and state.qd is not qd
    q += 1.0
    qd += 1.0
    assert float(state.q[0, 0]) == 0.3 and float(state.qd[0, 0]) == 0.1
    tracked_q = q.clone().requires_grad_(True)
    tracked_qd = qd.clone()
    state = robot.state(tracked_q, tracked_qd)
    assert state.q is tracked_q and state.qd is tracked_qd
    state.points([robot.end_effector]).position.sum().backward()
    assert tracked_q.grad is not None
