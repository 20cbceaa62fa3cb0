"""Shared helpers of the task tests (no tests here).

- :func:`get_robot`: the project's robots (``planar3``, ``panda`` with the controller limits), and
  :class:`PointSpace`, a stand-in whose joint vector is a point's position (geometry alone).
- :func:`check_task_kinematics`: a task's ``J_e``, ``ė`` and ``J̇_e q̇`` against finite differences of
  its own ``error(q)``, and its rows against the PD law.
"""

from __future__ import annotations

import functools

import pytest
import torch

from nullspace_rl.robot.types import JointLimits, PointKinematics, PointRef

F64 = torch.float64

ROBOTS = ("planar3", "panda")


class PointSpace:
    """A "robot" whose joint vector is the position of its single point: ``p = q + offset``.

    ``J = I`` and ``J̇ q̇ = 0``, so tasks on it exercise their geometry alone (in point space).
    """

    dof = 3
    link_names = ("point",)

    def __init__(self):
        big = torch.full((3,), 10.0, dtype=F64)
        self.limits = JointLimits(-big, big, big, big)

    def site(self, name: str) -> PointRef:
        return PointRef("point", torch.zeros(3, dtype=F64))

    def state(self, q: torch.Tensor, qd: torch.Tensor):
        return _PointSpaceState(q, qd)


class _PointSpaceState:
    def __init__(self, q: torch.Tensor, qd: torch.Tensor):
        self.q, self.qd = q, qd

    def points(self, links, offsets) -> PointKinematics:
        bsz, k = self.q.shape[0], len(links)
        position = self.q[:, None] + offsets
        jac = torch.eye(3, dtype=F64).expand(bsz, k, 3, 3)
        return PointKinematics(position, self.qd[:, None].expand(bsz, k, 3), jac, torch.zeros_like(position))


@functools.cache
def _load(name: str):
    if name == "point_space":
        return PointSpace()
    robot_mod = pytest.importorskip("nullspace_rl.robot")
    if not hasattr(robot_mod, "load_robot"):
        pytest.skip("nullspace_rl.robot.load_robot is not available")
    if name == "panda":
        return robot_mod.load_robot("panda", limits="controller")
    return robot_mod.load_robot(name)


def get_robot(name: str):
    """The robot called ``name`` (cached); skips the test if the robot package is missing."""
    return _load(name)


def random_state(robot, batch: int, seed: int, margin: float = 0.1, speed: float = 1.0):
    """Random ``q`` inside the position limits (``margin`` rad inside) and ``q̇`` in ``±speed``."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.limits.position_lower + margin, robot.limits.position_upper - margin
    q = lo + (hi - lo) * torch.rand(batch, robot.dof, generator=g, dtype=torch.float64)
    qd = speed * (2 * torch.rand(batch, robot.dof, generator=g, dtype=torch.float64) - 1)
    return q, qd


def ee_position(robot, q: torch.Tensor) -> torch.Tensor:
    """World position of the ``ee`` site, ``(B, 3)``."""
    ee = robot.site("ee")
    st = robot.state(q, torch.zeros_like(q))
    return st.points([ee.link], ee.offset[None].to(q)).position[:, 0]


# Finite-difference stencils (float64): central differences with steps chosen so that truncation and
# round-off errors are both far below the tolerances.
H_Q = 1e-5
H_T = 1e-3


def error_along(task, robot, q: torch.Tensor, qd: torch.Tensor, dq: torch.Tensor, steps) -> torch.Tensor:
    """``task.error`` at ``q + t·dq`` for each ``t`` of ``steps``: ``(len(steps), B, m)``, one batched call."""
    ts = torch.as_tensor(steps, dtype=torch.float64)
    qs = (q[None] + ts[:, None, None] * dq[None]).reshape(-1, q.shape[-1])
    qds = qd.repeat(len(steps), 1)
    e = task.error(robot.state(qs, qds))
    return e.reshape(len(steps), q.shape[0], -1)


def fd_jacobian(task, robot, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
    """``∂e/∂q`` by central differences: ``(B, m, n)``."""
    bsz, n = q.shape
    eye = torch.eye(n, dtype=q.dtype)
    # All 2n perturbed configurations in one batch: (2n·B, n).
    qs = torch.cat([q[None] + H_Q * eye[:, None], q[None] - H_Q * eye[:, None]]).reshape(-1, n)
    e = task.error(robot.state(qs, qd.repeat(2 * n, 1))).reshape(2, n, bsz, -1)
    return ((e[0] - e[1]) / (2 * H_Q)).permute(1, 2, 0)


def fd_time_derivatives(task, robot, q: torch.Tensor, qd: torch.Tensor):
    """``ė`` and ``ë`` at ``t = 0`` along ``q(t) = q + t q̇`` (``q̈ = 0``), 5-point stencils."""
    e = error_along(task, robot, q, qd, qd, [-2 * H_T, -H_T, 0.0, H_T, 2 * H_T])
    first = (e[0] - 8 * e[1] + 8 * e[3] - e[4]) / (12 * H_T)
    second = (-e[0] + 16 * e[1] - 30 * e[2] + 16 * e[3] - e[4]) / (12 * H_T**2)
    return first, second


def check_task_kinematics(task, robot, q: torch.Tensor, qd: torch.Tensor, atol: float = 1e-6) -> None:
    """``J_e``, ``ė``, ``J̇_e q̇`` vs finite differences of ``task.error``; rows vs the PD law."""
    state = robot.state(q, qd)
    k = task.kinematics(state)
    bsz, m = k.error.shape
    assert k.jacobian.shape == (bsz, m, q.shape[-1]) and m == task.dim
    torch.testing.assert_close(task.error(state), k.error)
    torch.testing.assert_close(k.jacobian, fd_jacobian(task, robot, q, qd), atol=atol, rtol=0)
    torch.testing.assert_close(k.rate, (k.jacobian @ qd[..., None])[..., 0], atol=1e-12, rtol=0)
    first, second = fd_time_derivatives(task, robot, q, qd)
    torch.testing.assert_close(k.rate, first, atol=atol, rtol=0)
    torch.testing.assert_close(k.bias, second, atol=atol, rtol=1e-6)
    rows = task.rows(state)
    assert rows.equality == task.equality
    torch.testing.assert_close(rows.A, k.jacobian)
    torch.testing.assert_close(rows.b + k.bias, -task.kp * k.error - task.kd * k.rate)
