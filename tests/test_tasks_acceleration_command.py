"""The RL task: solving its rows gives the commanded task-space acceleration."""

from __future__ import annotations

import pytest
import torch
from test_tasks_harness import get_robot, random_state

from nullspace_rl.tasks import AccelerationCommand, CommandError

F64 = torch.float64
CASES = [("planar3", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), ("panda", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])]


@pytest.mark.parametrize("robot_name,axes", CASES)
def test_solving_the_rows_gives_the_commanded_acceleration(robot_name, axes):
    robot = get_robot(robot_name)
    ee = robot.site("ee")
    task = AccelerationCommand(ee, axes)
    S = torch.tensor(axes, dtype=F64)
    d = S.shape[0]
    q, qd = random_state(robot, 5, seed=10)
    g = torch.Generator().manual_seed(11)
    a = 2 * torch.rand(5, d, generator=g, dtype=F64) - 1
    task.set_command(a)
    state = robot.state(q, qd)
    rows = task.rows(state)
    assert rows.equality and rows.A.shape == (5, d, robot.dof) and rows.b.shape == (5, d)
    qdd = (torch.linalg.pinv(rows.A) @ rows.b[..., None])[..., 0]  # least-squares (minimum-norm) solution
    # Via the kinematics: p̈ = J q̈ + J̇ q̇.
    pk = state.points([ee.link], ee.offset[None])
    pdd = (pk.jacobian[:, 0] @ qdd[..., None])[..., 0] + pk.bias_acceleration[:, 0]
    torch.testing.assert_close(pdd @ S.T, a)
    # Independently, by finite differences in time along q(t) = q + t q̇ + t²/2 q̈.
    h = 1e-3
    ts = torch.tensor([-2 * h, -h, 0.0, h, 2 * h], dtype=F64)
    qs = q[None] + ts[:, None, None] * qd[None] + 0.5 * ts[:, None, None] ** 2 * qdd[None]
    p = robot.state(qs.reshape(-1, robot.dof), qd.repeat(5, 1)).points([ee.link], ee.offset[None]).position
    p = p.reshape(5, 5, 3)
    pdd_fd = (-p[0] + 16 * p[1] - 30 * p[2] + 16 * p[3] - p[4]) / (12 * h**2)
    torch.testing.assert_close(pdd_fd @ S.T, a, atol=1e-6, rtol=0)


def test_unbatched_command_is_shared_by_the_batch():
    robot = get_robot("planar3")
    task = AccelerationCommand(robot.site("ee"), [[1.0, 0, 0], [0, 1.0, 0]])
    q, qd = random_state(robot, 3, seed=12)
    a = torch.tensor([0.3, -0.2], dtype=F64)
    task.set_command(a)
    state = robot.state(q, qd)
    b1 = task.rows(state).b
    task.set_command(a.expand(3, 2))
    torch.testing.assert_close(task.rows(state).b, b1)
    k = task.kinematics(state)
    torch.testing.assert_close(b1, a - k.bias)


def test_error_is_empty():
    robot = get_robot("panda")
    task = AccelerationCommand(robot.site("ee"), torch.eye(3, dtype=F64))
    q, qd = random_state(robot, 4, seed=13)
    assert task.error(robot.state(q, qd)).shape == (4, 0)
    assert task.dim == 3


def test_command_validation():
    robot = get_robot("planar3")
    task = AccelerationCommand(robot.site("ee"), [[1.0, 0, 0], [0, 1.0, 0]])
    q, qd = random_state(robot, 3, seed=14)
    state = robot.state(q, qd)
    with pytest.raises(CommandError, match="set_command"):
        task.rows(state)
    with pytest.raises(CommandError, match="float64"):
        task.set_command(torch.zeros(3, 2, dtype=torch.float32))
    with pytest.raises(CommandError, match="torch.Tensor"):
        task.set_command([0.0, 0.0])
    with pytest.raises(CommandError, match=r"shape \(B, 2\) or \(2,\)"):
        task.set_command(torch.zeros(3, 3, dtype=F64))
    with pytest.raises(CommandError, match=r"shape \(B, 2\) or \(2,\)"):
        task.set_command(torch.zeros(1, 3, 2, dtype=F64))
    with pytest.raises(CommandError, match="finite"):
        task.set_command(torch.tensor([0.0, float("nan")], dtype=F64))
    task.set_command(torch.zeros(4, 2, dtype=F64))
    with pytest.raises(CommandError, match="batch size 4 but the state has 3"):
        task.rows(state)
    task.set_command(torch.zeros(2, dtype=F64))
    task.rows(state)
    task.clear_command()
    with pytest.raises(CommandError, match="set_command"):
        task.rows(state)
