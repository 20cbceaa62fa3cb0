"""The fast serial FK path is pytorch-kinematics' FK, and both backends give the same kinematics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nullspace_rl.robot import PointSet, Robot, RobotModelError, asset_path, load_robot
from nullspace_rl.robot.serial_fk import SerialFK

from test_robot_kinematics import GENERIC_XML  # noqa: E402  (pytest puts tests/ on sys.path)

MODELS = {
    "planar3": lambda fk: load_robot("planar3", fk=fk),
    "panda": lambda fk: load_robot("panda", fk=fk),
    "panda_subset": lambda fk: Robot.from_mjcf(
        asset_path("panda"), joint_names=("joint2", "joint3", "joint5", "joint7"), fk=fk
    ),
    "generic": lambda fk: Robot.from_mjcf(GENERIC_XML, end_effector="tip", fk=fk),
}


@pytest.fixture(scope="module", params=sorted(MODELS))
def pair(request) -> tuple[Robot, Robot]:
    make = MODELS[request.param]
    return make("fast"), make("pytorch_kinematics")


def _q(robot: Robot, batch: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q = (torch.rand(batch, robot.dof, generator=g, dtype=torch.float64) * 2 - 1) * 2.5
    qd = (torch.rand(batch, robot.dof, generator=g, dtype=torch.float64) * 2 - 1) * 1.5
    return q, qd


def test_serial_fk_equals_pytorch_kinematics_fk(pair):
    """Every link frame and every joint frame, against chain.forward_kinematics_tensor."""
    fast, _ = pair
    chain = fast.chain
    names = [chain.idx_to_frame[i] for i in range(len(chain.idx_to_frame))]
    fk = SerialFK(chain, names)
    q, _ = _q(fast, 64, 0)
    reference = chain.forward_kinematics_tensor(q).transpose(0, 1)  # (B, F, 4, 4)
    frames, joints = fk(q)
    torch.testing.assert_close(frames, reference, atol=1e-12, rtol=0)
    joint_frames = [chain.frame_to_idx[n] for n in names if chain.find_frame(n).joint.joint_type != "fixed"]
    torch.testing.assert_close(joints, reference[:, joint_frames], atol=1e-12, rtol=0)


def test_backends_give_the_same_kinematics(pair):
    fast, ref = pair
    q, qd = _q(fast, 16, 1)
    links = list(fast.link_names)
    offsets = torch.randn(len(links), 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 0.2
    a, b = fast.state(q, qd), ref.state(q, qd)
    pa, pb = a.points(links, offsets), b.points(links, offsets)
    for field in pa._fields:
        torch.testing.assert_close(getattr(pa, field), getattr(pb, field), atol=1e-12, rtol=0)
    for link in links:
        fa, fb = a.frame(link), b.frame(link)
        for field in fa._fields:
            torch.testing.assert_close(getattr(fa, field), getattr(fb, field), atol=1e-12, rtol=0)


def test_one_batched_fk_call_per_state(monkeypatch):
    robot = load_robot("panda", fk="pytorch_kinematics")
    calls = []
    original = robot.chain.forward_kinematics_tensor
    monkeypatch.setattr(robot.chain, "forward_kinematics_tensor", lambda q: calls.append(q.shape) or original(q))
    state = robot.state(*_q(robot, 8, 3))
    state.points(list(robot.link_names))
    state.points([robot.end_effector])
    state.frame("hand")
    assert calls == [(8, 7)]


def test_point_set_equals_names_and_is_reusable():
    robot = load_robot("panda")
    links = ["hand", "link7", "link4", "base"]
    offsets = torch.tensor([[0, 0, 0.1], [0.01, 0.02, 0.03], [0.0, 0.1, 0.0], [0.1, 0, 0]], dtype=torch.float64)
    ps = robot.point_set(links, offsets)
    assert isinstance(ps, PointSet) and ps.links == tuple(links)
    assert ps.dofs.tolist() == [7, 7, 4, 0]
    for seed in range(3):
        state = robot.state(*_q(robot, 4, seed))
        a, b = state.points(ps), state.points(links, offsets)
        for field in a._fields:
            torch.testing.assert_close(getattr(a, field), getattr(b, field), atol=0, rtol=0)
    refs = robot.point_set([robot.end_effector, robot.site("flange")])
    assert refs.links == ("hand", "hand")
    with pytest.raises(ValueError, match="offsets must be None when links is a PointSet"):
        robot.point_set(ps, offsets)
    with pytest.raises(RobotModelError, match="built by another robot"):
        load_robot("planar3").state(np.zeros(3)).points(ps)


def test_base_link_has_zero_jacobian():
    robot = load_robot("panda")
    pts = robot.state(*_q(robot, 2, 4)).points(["base"], np.array([[0.1, 0.2, 0.3]]))
    assert torch.count_nonzero(pts.jacobian) == 0
    assert torch.count_nonzero(pts.velocity) == 0 and torch.count_nonzero(pts.bias_acceleration) == 0


def test_unknown_fk_backend():
    with pytest.raises(ValueError, match=r"fk must be one of \('fast', 'pytorch_kinematics'\), got 'magic'"):
        load_robot("planar3", fk="magic")
