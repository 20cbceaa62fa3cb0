"""Align a link-fixed axis with a world axis (equality)."""

from __future__ import annotations

import torch

from .base import Checked, PDTask, TaskKinematics, check_name
from .geometry import as_unit_vector


def _skew(v: torch.Tensor) -> torch.Tensor:
    """``[v]×`` for ``v`` of shape ``(B, 3)``: ``[v]× x = v × x``."""
    z = torch.zeros_like(v[:, 0])
    x, y, w = v.unbind(-1)
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)], -2
    )


class AxisAlignment(PDTask):
    r"""Equality: keep the link's axis ``R u`` equal to the world axis ``v`` (e.g. a held book's x axis
    along world x).

    With ``s = R u`` (``u``, ``v`` normalised at construction), ``ω = J_ω q̇``, three rows (x, y, z):

    - ``e = s − v`` (unitless; ``‖e‖ = 2 sin(θ/2)`` for an angle θ between the axes);
    - ``ė = ω × s``, so ``J_e = −[s]× J_ω``;
    - ``J̇_e q̇ = −[s]× J̇_ω q̇ + ω × (ω × s)``.

    Rows ``A = J_e``, ``b = −Kp e − Kd ė − J̇_e q̇`` (``ë = ë*``). The three rows have rank 2 (a
    rotation about ``s`` does not change ``e``). At θ = π, ``e`` has a saddle: start away from it.

    Args:
        link: name of the link whose frame carries ``u``.
        local_axis: ``u``, ``(3,)`` in the link frame, non-zero.
        target_axis: ``v``, ``(3,)`` in the world frame, non-zero.
        kp, kd: positive gains.
    """

    equality = True

    link = Checked(check_name, "link", "link name")
    local_axis = Checked(as_unit_vector, 3)
    target_axis = Checked(as_unit_vector, 3)

    def __init__(self, link: str, local_axis, target_axis, *, kp: float = 1.0, kd: float = 2.0, name: str = "axis_alignment"):
        super().__init__(name, kp, kd)
        self.link = link
        self.local_axis = local_axis
        self.target_axis = target_axis

    @property
    def dim(self) -> int:
        return 3

    def kinematics(self, state) -> TaskKinematics:
        f = state.frame(self.link)
        rot = f.rotation
        s = rot @ self.local_axis.to(rot)  # (B, 3)
        w = f.angular_velocity
        sx = _skew(s)
        jac = -sx @ f.angular_jacobian
        rate = torch.linalg.cross(w, s)
        bias = -(sx @ f.angular_bias_acceleration[..., None])[..., 0] + torch.linalg.cross(w, rate)
        return TaskKinematics(s - self.target_axis.to(s), rate, jac, bias)
