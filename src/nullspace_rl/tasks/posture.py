"""Joint-space posture task (equality)."""

from __future__ import annotations

import torch

from .base import Checked, PDTask, Rows, TaskConfigError, TaskKinematics
from .geometry import as_tensor


def _joint_vector(name: str, value) -> torch.Tensor:
    q0 = as_tensor(name, value)
    if q0.ndim != 1 or q0.numel() == 0:
        raise TaskConfigError(f"{name} must have shape (n,), got shape {tuple(q0.shape)}")
    return q0


class Posture(PDTask):
    r"""Equality: joint-space PD towards ``q_nominal``.

    ``e = q − q_nominal`` (rad, one row per joint), ``J_e = I``, ``J̇_e q̇ = 0``, so
    ``A = I``, ``b = −Kp (q − q_nominal) − Kd q̇``.

    Args:
        nominal_q: ``(n,)``.
        kp, kd: positive gains.
    """

    equality = True

    nominal_q = Checked(_joint_vector)

    def __init__(self, nominal_q, *, kp: float = 1.0, kd: float = 2.0, name: str = "posture"):
        super().__init__(name, kp, kd)
        self.nominal_q = nominal_q
        self._eye = torch.eye(self.nominal_q.numel(), dtype=torch.float64)

    @property
    def dim(self) -> int:
        return self.nominal_q.shape[0]

    def _check(self, q: torch.Tensor) -> None:
        n = self.dim
        if q.shape[-1] != n:
            raise TaskConfigError(f"nominal_q has {n} joints but the robot state has {q.shape[-1]}")

    def kinematics(self, state) -> TaskKinematics:
        q, qd = state.q, state.qd
        self._check(q)
        n = self.dim
        eye = torch.eye(n, dtype=q.dtype, device=q.device).expand(q.shape[0], n, n)
        return TaskKinematics(q - self.nominal_q.to(q), qd, eye, torch.zeros_like(q))

    def rows(self, state) -> Rows:
        q, qd = state.q, state.qd
        self._check(q)
        n = self.dim
        q0, eye = self.nominal_q, self._eye
        if eye.shape[0] != n:  # nominal_q was replaced by one of another size
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                eye = self._eye = torch.eye(n, dtype=torch.float64)
        if q0.dtype != q.dtype or q0.device != q.device:
            q0, eye = q0.to(q), eye.to(q)
        b = -self.kp * (q - q0) - self.kd * qd  # J̇_e q̇ = 0
        return Rows(eye.expand(q.shape[0], n, n), b, True)
