"""Joint limits: row layout, PD structure, shaping, and feasibility of the six rows of each joint."""

from __future__ import annotations

import pytest
import torch
from test_tasks_harness import ROBOTS, get_robot

from nullspace_rl.tasks import ROW_KINDS, JointLimits

F64 = torch.float64
per_robot = pytest.mark.parametrize("robot_name", ROBOTS)
DT = 0.01


def _states(robot, batch: int, seed: int, beyond: float = 1.0, speed: float = 3.0):
    """Random states, many beyond a position limit (by up to ``beyond`` rad) or the velocity limit."""
    g = torch.Generator().manual_seed(seed)
    lim = robot.limits
    lo, hi = lim.position_lower - beyond, lim.position_upper + beyond
    q = lo + (hi - lo) * torch.rand(batch, robot.dof, generator=g, dtype=F64)
    qd = speed * lim.velocity * (2 * torch.rand(batch, robot.dof, generator=g, dtype=F64) - 1)
    return q, qd


def _intervals(rows):
    """Per joint, the interval ``[L, U]`` of q̈ allowed by ``A q̈ ≤ b`` when every row of ``A`` is ``±e_j``."""
    A, b = rows.A, rows.b
    joint = A.abs().argmax(dim=-1)  # (B, m)
    sign = A.gather(-1, joint[..., None])[..., 0]
    assert torch.all(sign.abs() == 1) and torch.all(A.abs().sum(-1) == 1)
    n = A.shape[-1]
    inf = torch.full(joint.shape[:1] + (n,), torch.inf, dtype=F64)
    upper = inf.scatter_reduce(1, joint, torch.where(sign > 0, b, torch.inf), "amin")
    lower = (-inf).scatter_reduce(1, joint, torch.where(sign < 0, -b, -torch.inf), "amax")
    return lower, upper


@per_robot
def test_layout_and_errors(robot_name):
    robot = get_robot(robot_name)
    n = robot.dof
    task = JointLimits(robot.limits, DT)
    assert task.dim == 6 * n and not task.equality
    assert task.row_labels[0] == "position_upper[0]" and task.row_labels[-1] == f"acceleration_lower[{n - 1}]"
    q, qd = _states(robot, 16, 0)
    state = robot.state(q, qd)
    e = task.error(state)
    lim = robot.limits
    expected = {
        "position_upper": q - lim.position_upper,
        "position_lower": lim.position_lower - q,
        "velocity_upper": qd - lim.velocity,
        "velocity_lower": -qd - lim.velocity,
        "acceleration_upper": torch.zeros_like(q),
        "acceleration_lower": torch.zeros_like(q),
    }
    A = task.rows(state).A
    for kind in ROW_KINDS:
        sl = task.rows_of(kind)
        torch.testing.assert_close(e[:, sl], expected[kind])
        sign = 1.0 if kind.endswith("upper") else -1.0
        torch.testing.assert_close(A[:, sl], sign * torch.eye(n, dtype=F64).expand(16, n, n))


@per_robot
def test_jacobians_match_error_derivatives(robot_name):
    """Position rows: A = ∂e/∂q; velocity rows: A = ∂e/∂q̇ (their error is a velocity)."""
    robot = get_robot(robot_name)
    n = robot.dof
    task = JointLimits(robot.limits, DT)
    q, qd = _states(robot, 4, 1)
    A = task.rows(robot.state(q, qd)).A
    h = 1e-6
    for j in range(n):
        dj = torch.zeros(n, dtype=F64)
        dj[j] = h
        de_dq = (task.error(robot.state(q + dj, qd)) - task.error(robot.state(q - dj, qd))) / (2 * h)
        de_dqd = (task.error(robot.state(q, qd + dj)) - task.error(robot.state(q, qd - dj))) / (2 * h)
        for kind, d in (("position_upper", de_dq), ("position_lower", de_dq), ("velocity_upper", de_dqd), ("velocity_lower", de_dqd)):
            sl = task.rows_of(kind)
            torch.testing.assert_close(d[:, sl], A[:, sl, j], atol=1e-8, rtol=0)


@per_robot
def test_unshaped_bounds_are_the_task_dynamics(robot_name):
    """Inside the limits at moderate speed no bound is shaped: b = −Kp e − Kd ė, b = k_v (q̇_max ∓ q̇)."""
    robot = get_robot(robot_name)
    lim = robot.limits
    kp, kd, kv = 0.5, 0.3, 4.0
    task = JointLimits(lim, DT, kp=kp, kd=kd, velocity_gain=kv)
    g = torch.Generator().manual_seed(2)
    mid, half = (lim.position_upper + lim.position_lower) / 2, (lim.position_upper - lim.position_lower) / 2
    q = mid + 0.5 * half * (2 * torch.rand(32, robot.dof, generator=g, dtype=F64) - 1)
    qd = 0.05 * lim.velocity * (2 * torch.rand(32, robot.dof, generator=g, dtype=F64) - 1)
    state = robot.state(q, qd)
    b, e = task.rows(state).b, task.error(state)
    # A bound is shaped only where it would ask more deceleration than the limit: check none here.
    pu = task.rows_of("position_upper")
    pl = task.rows_of("position_lower")
    assert (-kp * e[:, pu] - kd * qd > -lim.acceleration).all() and (-kp * e[:, pl] + kd * qd > -lim.acceleration).all()
    torch.testing.assert_close(b[:, pu], -kp * e[:, pu] - kd * qd)
    torch.testing.assert_close(b[:, pl], -kp * e[:, pl] - kd * (-qd))
    torch.testing.assert_close(b[:, task.rows_of("velocity_upper")], kv * (lim.velocity - qd))
    torch.testing.assert_close(b[:, task.rows_of("velocity_lower")], kv * (lim.velocity + qd))
    for kind in ("acceleration_upper", "acceleration_lower"):
        torch.testing.assert_close(b[:, task.rows_of(kind)], lim.acceleration.expand(32, -1))


def test_default_velocity_gain_is_one_over_dt():
    robot = get_robot("planar3")
    task = JointLimits(robot.limits, 0.02)
    assert task.velocity_gain == pytest.approx(50.0)
    q = torch.zeros(1, 3, dtype=F64)
    qd = torch.tensor([[2.1, 0.0, -2.1]], dtype=F64)
    b = task.rows(robot.state(q, qd)).b[0, task.rows_of("velocity_upper")]
    torch.testing.assert_close(b, 50.0 * (robot.limits.velocity - qd[0]))


@per_robot
@pytest.mark.parametrize("kp,kd,velocity_gain", [(1.0, 2.0, None), (16.0, 9.0, None), (1.0, 2.0, 2.0)])
def test_six_rows_of_each_joint_are_feasible(robot_name, kp, kd, velocity_gain):
    """For random states, also far beyond position and velocity limits, every joint's rows leave a
    non-empty interval of q̈ inside ±q̈_max; the position/velocity bounds never ask for more than q̈_max."""
    robot = get_robot(robot_name)
    task = JointLimits(robot.limits, DT, kp=kp, kd=kd, velocity_gain=velocity_gain)
    q, qd = _states(robot, 4000, 3, beyond=3.0, speed=3.0)
    rows = task.rows(robot.state(q, qd))
    lower, upper = _intervals(rows)
    assert (lower <= upper).all()
    a = robot.limits.acceleration
    assert (upper >= -a).all() and (lower <= a).all()
    assert (upper <= a).all() and (lower >= -a).all()  # the acceleration rows are part of the stack
    n = robot.dof
    assert (rows.b[:, : 4 * n] >= -a.repeat(4)).all()


def test_velocity_row_wins_when_both_are_violated():
    """Far beyond the upper position limit while moving back faster than q̇_max, the position row
    alone would ask q̈ ≤ −q̈_max and the velocity row q̈ ≥ q̈_max (brake): clipping each row to
    −q̈_max is not enough there; the position bound is relaxed to the velocity row's."""
    robot = get_robot("panda")
    lim = robot.limits
    task = JointLimits(lim, DT, kp=16.0, kd=9.0)
    q = (lim.position_upper + 2.0)[None]
    qd = (-1.1 * lim.velocity)[None]
    a = lim.acceleration
    plain_pos_up = torch.maximum(-16.0 * (q - lim.position_upper) - 9.0 * qd, -a)
    plain_vel_lo = torch.minimum(-task.velocity_gain * (lim.velocity + qd), a)  # q̈ ≥ this
    assert (plain_vel_lo > plain_pos_up).all()  # would be infeasible
    rows = task.rows(robot.state(q, qd))
    lower, upper = _intervals(rows)
    assert (lower <= upper).all()
    torch.testing.assert_close(rows.b[:, task.rows_of("position_upper")], plain_vel_lo)


def test_beyond_a_limit_the_bound_asks_for_the_full_deceleration():
    robot = get_robot("panda")
    task = JointLimits(robot.limits, DT)
    q = (robot.limits.position_upper + 2.5)[None]  # far beyond every upper limit, at rest
    b = task.rows(robot.state(q, torch.zeros_like(q))).b[0]
    torch.testing.assert_close(b[task.rows_of("position_upper")], -robot.limits.acceleration)


def test_greedy_rollout_stays_near_the_limits():
    """Integrating q̈ at the top of each joint's allowed interval (pushing into the upper limits) at
    the control period: positions exceed the limit by at most the PD overshoot after clipping."""
    robot = get_robot("panda")
    lim = robot.limits
    task = JointLimits(lim, DT)
    q = ((lim.position_lower + lim.position_upper) / 2)[None].clone()
    qd = torch.zeros_like(q)
    worst_pos = torch.full_like(q, -torch.inf)
    worst_vel = torch.full_like(q, -torch.inf)
    for _ in range(1500):  # 15 s
        _, upper = _intervals(task.rows(robot.state(q, qd)))
        qd = qd + DT * upper
        q = q + DT * qd
        e = task.error(robot.state(q, qd))
        worst_pos = torch.maximum(worst_pos, e[:, task.rows_of("position_upper")])
        worst_vel = torch.maximum(worst_vel, e[:, task.rows_of("velocity_upper")])
    assert (worst_vel <= 1e-9).all()
    assert (worst_pos <= 0.02).all(), worst_pos
