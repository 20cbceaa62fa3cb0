r"""Batched kinematics of points and frames fixed to the links of a serial chain.

Notation (world frame): joint ``i`` has axis ``z_i`` and origin (anchor) ``o_i``; ``r_i = 1`` for a
revolute and ``s_i = 1`` for a prismatic joint. ``A[k, i] = 1`` when joint ``i`` moves point ``k``'s link
(joint ``i`` is on the path from the world to that link), ``P[i, j] = 1`` when joint ``j`` comes before
joint ``i`` on the chain. Per joint:

- ``w_i = r_i z_i q̇_i`` (angular velocity contribution), ``v_i = s_i z_i q̇_i`` (linear contribution);
- ``ω_parent(i) = Σ_j P[i, j] w_j``: angular velocity of the link that carries joint ``i``;
- ``ż_i = ω_parent(i) × z_i`` (the axis is fixed in the link after joint ``i``, which turns at
  ``ω_parent(i) + w_i``, and ``w_i × z_i = 0``);
- ``ȯ_i = Σ_j P[i, j] (w_j × (o_i − o_j) + v_j)``.

For a point ``p`` on a link with mask row ``a = A[k]``:

- ``J[:, i] = a_i (r_i z_i × (p − o_i) + s_i z_i)``,  ``ṗ = J q̇ = ω × p − Σ a_i w_i × o_i + Σ a_i v_i``
  with ``ω = Σ a_i w_i`` the link's angular velocity;
- differentiating each column along the motion,
  ``J̇ q̇ = Σ_i a_i q̇_i [ r_i (ż_i × (p − o_i) + z_i × (ṗ − ȯ_i)) + s_i ż_i ]``
  ``     = α × p − Σ a_i r_i (ż_i q̇_i) × o_i + ω × ṗ − Σ a_i w_i × ȯ_i + Σ a_i s_i ż_i q̇_i``
  with ``α = Σ a_i r_i ż_i q̇_i``;
- angular: ``J_ω[:, i] = a_i r_i z_i``, ``J̇_ω q̇ = α``.

Every per-joint term is computed once per state for the whole batch; a set of ``K`` points then costs a
single ``(K × n) @ (B, n, ·)`` contraction plus a few cross products. Nothing loops over points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from nullspace_rl.robot.types import FrameKinematics, PointKinematics, PointRef

if TYPE_CHECKING:
    from nullspace_rl.robot.model import Robot


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.linalg.cross(a, b, dim=-1)


class KinematicState:
    """Kinematics of a :class:`~nullspace_rl.robot.Robot` at a batch of joint states ``(q, q̇)``.

    Built by :meth:`Robot.state`, which runs one batched forward-kinematics call for all links; points
    and frames are then evaluated on demand. All tensors are float64, in the world frame of the model.

    Attributes:
        q, qd: the joint positions and velocities, shape ``(B, n)`` (the tensors given, not copies).
        link_transforms: world pose of every link, shape ``(B, L, 4, 4)`` in ``robot.link_names`` order.
    """

    def __init__(self, robot: Robot, q: torch.Tensor, qd: torch.Tensor, frame_transforms: torch.Tensor):
        self.robot = robot
        self.q = q
        self.qd = qd
        self._frames = frame_transforms  # (F, B, 4, 4), pytorch-kinematics' frame order
        t = robot._tables
        tj = frame_transforms[t.joint_frames]  # (n, B, 4, 4)
        z = torch.einsum("nbij,nj->bni", tj[..., :3, :3], t.axes)  # (B, n, 3)
        o = tj[..., :3, 3].transpose(0, 1)  # (B, n, 3)
        qd_ = qd.unsqueeze(-1)  # (B, n, 1)
        z_rev = z * t.revolute  # (B, n, 3)
        w = z_rev * qd_
        v = z * t.prismatic * qd_
        omega_parent = t.predecessors @ w  # (n, n) @ (B, n, 3)
        wxo = _cross(w, o)
        o_dot = _cross(omega_parent, o) - t.predecessors @ wxo + t.predecessors @ v
        z_dot_qd = _cross(omega_parent, z) * qd_
        alpha = z_dot_qd * t.revolute
        rest = z_dot_qd * t.prismatic - _cross(alpha, o) - _cross(w, o_dot)
        self._z_rev = z_rev
        self._z_pris = z * t.prismatic
        self._zxo_rev = _cross(z_rev, o)
        # Per-joint terms contracted with the ancestor mask of each point: [ω | Σw×o | Σv | α | rest].
        self._per_joint = torch.cat([w, wxo, v, alpha, rest], dim=-1)  # (B, n, 15)

    @property
    def batch_size(self) -> int:
        return self.q.shape[0]

    @property
    def link_transforms(self) -> torch.Tensor:
        return self._frames[self.robot._tables.link_frames].transpose(0, 1)

    def points(
        self,
        links: Sequence[str] | Sequence[PointRef] | torch.Tensor,
        offsets: torch.Tensor | np.ndarray | None = None,
    ) -> PointKinematics:
        """Position, velocity, Jacobian and ``J̇ q̇`` of ``K`` points fixed to links.

        Args:
            links: ``K`` link names, or a ``(K,)`` long tensor from :meth:`Robot.link_indices`, or ``K``
                :class:`PointRef` (then ``offsets`` must be None and the refs' offsets are used).
            offsets: each point in its link's frame, ``(K, 3)`` or ``(B, K, 3)`` float64; None means the
                link origins.

        Returns:
            :class:`PointKinematics` with ``position``/``velocity``/``bias_acceleration`` ``(B, K, 3)`` and
            ``jacobian`` ``(B, K, 3, n)``; ``p̈ = J q̈ + J̇ q̇``.
        """
        idx, offsets = self.robot._resolve_points(links, offsets, self.batch_size)
        t = self.robot._tables
        tk = self._frames[t.link_frames[idx]]  # (K, B, 4, 4)
        rot = tk[..., :3, :3]
        if offsets.dim() == 2:
            p = torch.einsum("kbij,kj->bki", rot, offsets)
        else:
            p = torch.einsum("kbij,bkj->bki", rot, offsets)
        p = p + tk[..., :3, 3].transpose(0, 1)  # (B, K, 3)

        mask = t.ancestors[idx]  # (K, n)
        agg = mask @ self._per_joint  # (B, K, 15)
        omega, sum_wxo, sum_v, alpha, rest = agg.split(3, dim=-1)
        velocity = _cross(omega, p) - sum_wxo + sum_v
        bias = _cross(alpha, p) + _cross(omega, velocity) + rest

        # J[b, k, :, i] = mask[k, i] (z_rev_i × p_k − z_rev_i × o_i + z_pris_i)
        cols = _cross(self._z_rev.unsqueeze(1), p.unsqueeze(2)) - (self._zxo_rev - self._z_pris).unsqueeze(1)
        jac = (cols * mask.unsqueeze(-1)).transpose(-1, -2)  # (B, K, 3, n)
        return PointKinematics(position=p, velocity=velocity, jacobian=jac, bias_acceleration=bias)

    def frame(self, link: str | int) -> FrameKinematics:
        """Orientation, angular velocity, angular Jacobian and ``J̇_ω q̇`` of one link frame.

        ``rotation`` ``(B, 3, 3)`` has the link's axes in world as columns; ``ω̇ = J_ω q̈ + J̇_ω q̇``.
        """
        i = self.robot._link_index(link)
        t = self.robot._tables
        rot = self._frames[t.link_frames[i], :, :3, :3]
        mask = t.ancestors[i]  # (n,)
        agg = mask @ self._per_joint  # (B, 15)
        jac = (self._z_rev * mask.unsqueeze(-1)).transpose(-1, -2)  # (B, 3, n)
        return FrameKinematics(
            rotation=rot,
            angular_velocity=agg[..., 0:3],
            angular_jacobian=jac,
            angular_bias_acceleration=agg[..., 9:12],
        )
