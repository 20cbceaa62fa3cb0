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

The chain is serial and its joints are numbered from the world outwards, so ``P`` is the strictly lower
triangular matrix of ones and each row of ``A`` is a prefix: link ``l`` is moved by joints
``0 … m_l − 1``. Sums over predecessors are therefore cumulative sums over the joint axis, and
``Σ_i a_i x_i`` for a point is the cumulative sum up to ``m_l``, looked up by index. Every per-joint term
is computed once per state for the whole batch; ``K`` points then cost a gather and a few cross
products (the Jacobian's columns ``z_i × (p − o_i)`` for all points and joints at once). Nothing here
loops over points or joints (forward kinematics itself is a product along the chain).

Tests check ``p``, ``J``, ``J_ω``, ``ω`` and both ``J̇ q̇`` against MuJoCo (``mj_jac``, ``mj_jacSite``,
``mj_jacDot``, ``mj_objectVelocity``) and ``J̇ q̇`` against finite differences of ``J`` along ``q̇``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from nullspace_rl.robot.types import FrameKinematics, PointKinematics, PointRef

if TYPE_CHECKING:
    from nullspace_rl.robot.model import Robot


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.linalg.cross(a, b, dim=-1)


class PointSet(NamedTuple):
    """``K`` points fixed to links, validated and laid out once by :meth:`Robot.point_set`.

    Pass it as ``state.points(point_set)`` on every control step to skip name lookup and input checks.
    Only valid for the robot that built it.
    """

    links: tuple[str, ...]
    offsets: torch.Tensor  # (K, 3) or (B, K, 3), in each link's frame
    index: torch.Tensor  # (K,) long: link indices
    dofs: torch.Tensor  # (K,) long: how many joints (a prefix of the chain) move each point
    mask: torch.Tensor  # (K, 1, n): 1.0 where joint i moves point k
    homogeneous: torch.Tensor  # (K, 4, 1) or (B, K, 4, 1): [offset; 1]
    robot: object  # the Robot that built it


class PointUnion(NamedTuple):
    """Several :class:`PointSet` merged into one, built by :meth:`Robot.point_union`.

    ``points`` holds every distinct point once (same link and offset = same point), in order of
    first appearance; ``members`` maps ``id(point_set)`` to ``(point_set, rows)``, the rows of that
    set in ``points`` (a ``slice`` when they are consecutive, else a ``(K,)`` long tensor). Pass it to
    :meth:`KinematicState.prefetch` to evaluate all of them with one kinematics call.
    """

    points: PointSet
    members: dict


class KinematicState:
    """Kinematics of a :class:`~nullspace_rl.robot.Robot` at a batch of joint states ``(q, q̇)``.

    Built by :meth:`Robot.state`, which runs one batched forward-kinematics call for all links; points
    and frames are then evaluated on demand. All tensors are float64, in the world frame of the model.

    Attributes:
        q, qd: the joint positions and velocities, shape ``(B, n)``. :meth:`Robot.state` keeps copies
            of the arguments (zeros for ``qd=None``), so the caller may write to theirs afterwards;
            when ``q`` or ``qd`` requires grad they are the arguments themselves (a ``(B, n)`` view
            of an ``(n,)`` one), so gradients flow back to them.
        link_transforms: world pose of every link, shape ``(B, L, 4, 4)`` in ``robot.link_names`` order.
        joint_axes, joint_origins: ``z_i`` and ``o_i`` in world, shape ``(B, n, 3)``.
    """

    def __init__(self, robot: Robot, q: torch.Tensor, qd: torch.Tensor, link_transforms: torch.Tensor,
                 joint_transforms: torch.Tensor):
        self.robot = robot
        self.q = q
        self.qd = qd
        self.link_transforms = link_transforms  # (B, L, 4, 4)
        t = robot._tables
        b, n = q.shape
        # Joint frames have the joint axis as their z axis (see mjcf_chain).
        z = joint_transforms[..., :3, 2]  # (B, n, 3)
        o = joint_transforms[..., :3, 3]  # (B, n, 3)
        self.joint_axes, self.joint_origins = z, o
        qd_ = qd.unsqueeze(-1)  # (B, n, 1)
        if t.all_revolute:
            z_rev = z
            w = z * qd_
            omega_parent = torch.cumsum(w, dim=1) - w  # Σ_{j<i} w_j
            wxo = _cross(w, o)
            o_dot = _cross(omega_parent, o) - (torch.cumsum(wxo, dim=1) - wxo)
            alpha = _cross(omega_parent, z) * qd_
            rest = _cross(o, alpha) - _cross(w, o_dot)  # −α × o − w × ȯ
            lin = wxo
            z_pris = None
        else:
            z_rev = z * t.revolute
            z_pris = z * t.prismatic
            w = z_rev * qd_
            v = z_pris * qd_
            omega_parent = torch.cumsum(w, dim=1) - w
            wxo = _cross(w, o)
            lin = wxo - v  # ṗ = ω × p − Σ a_i (w_i × o_i − v_i)
            o_dot = _cross(omega_parent, o) - (torch.cumsum(lin, dim=1) - lin)
            z_dot_qd = _cross(omega_parent, z) * qd_
            alpha = z_dot_qd * t.revolute
            rest = z_dot_qd * t.prismatic - _cross(alpha, o) - _cross(w, o_dot)
        # Prefix sums with a leading zero row: row m = Σ_{i<m} of [ω | w×o − v | α | rest].
        per_joint = torch.cat([w, lin, alpha, rest], dim=-1)  # (B, n, 12)
        self._prefix = torch.nn.functional.pad(torch.cumsum(per_joint, dim=1), (0, 0, 1, 0))  # (B, n + 1, 12)
        self._z_rev = z_rev
        self._z_pris = z_pris  # None when every joint is revolute
        self._data: dict[int, tuple[PointSet, torch.Tensor]] = {}  # id(point set) -> its point_data
        self._positions: dict[int, tuple[PointSet, torch.Tensor]] = {}  # id(point set) -> positions alone
        self._prefetched: dict[int, tuple[PointSet, torch.Tensor, slice | torch.Tensor]] = {}

    @property
    def batch_size(self) -> int:
        return self.q.shape[0]

    def prefetch(self, union: PointUnion) -> None:
        """Evaluate every point of ``union`` now, in one call; :meth:`point_data` and :meth:`points`
        of each member set are then served from it (a slice, no further kinematics)."""
        if union.points.robot is not self.robot:
            raise ValueError("this PointUnion was built by another robot")
        data = self.point_data(union.points)
        for key, (ps, rows) in union.members.items():
            self._prefetched[key] = (ps, data, rows)

    def point_data(self, points: PointSet) -> torch.Tensor:
        """The kinematics of ``K`` points as one tensor ``(B, K, 3, n + 3)``: ``[J | p | ṗ | J̇ q̇]``.

        The same numbers as :meth:`points` (``jacobian``, ``position``, ``velocity``,
        ``bias_acceleration`` along the last axis), laid out so that one fixed linear map of the
        point (``M @ data``) applies to all four at once. Computed once per state and
        :class:`PointSet` (or taken from a :meth:`prefetch`); the tensor is shared, do not modify
        it in place.
        """
        key = id(points)
        hit = self._data.get(key)
        if hit is not None and hit[0] is points:
            return hit[1]
        pre = self._prefetched.get(key)
        if pre is not None and pre[0] is points:
            _, union_data, rows = pre
            whole = isinstance(rows, slice) and rows.start == 0 and rows.stop == union_data.shape[1]
            data = union_data if whole else union_data[:, rows]
        else:
            if not isinstance(points, PointSet) or points.robot is not self.robot:
                raise ValueError("point_data needs a PointSet built by this state's robot (Robot.point_set)")
            pk = self._points(points)
            motion = torch.stack([pk.position, pk.velocity, pk.bias_acceleration], dim=-1)  # (B, K, 3, 3)
            data = torch.cat([pk.jacobian, motion], dim=-1)
        self._data[key] = (points, data)
        return data

    def positions(self, points: PointSet) -> torch.Tensor:
        """The points' world positions ``p`` ``(B, K, 3)``: the ``p`` column of :meth:`point_data`.

        Served from the point data when it is already known for this state (evaluated or
        prefetched); otherwise only ``p = T_link · [offset; 1]`` is computed (no Jacobian, no
        velocities), once per state and point set. For measuring a state, where nothing else is needed.
        """
        key = id(points)
        if key in self._data or key in self._prefetched:
            return self.point_data(points)[..., -3]
        hit = self._positions.get(key)
        if hit is not None and hit[0] is points:
            return hit[1]
        if not isinstance(points, PointSet) or points.robot is not self.robot:
            raise ValueError("positions needs a PointSet built by this state's robot (Robot.point_set)")
        p = self._point_positions(points)
        self._positions[key] = (points, p)
        return p

    def points(
        self,
        links: Sequence[str] | Sequence[PointRef] | torch.Tensor | PointSet,
        offsets: torch.Tensor | np.ndarray | None = None,
    ) -> PointKinematics:
        """Position, velocity, Jacobian and ``J̇ q̇`` of ``K`` points fixed to links.

        Args:
            links: ``K`` link names, or a ``(K,)`` long tensor from :meth:`Robot.link_indices`, or ``K``
                :class:`PointRef` (then ``offsets`` must be None and the refs' offsets are used), or a
                :class:`PointSet` from :meth:`Robot.point_set` (fastest; ``offsets`` must be None).
            offsets: each point in its link's frame, ``(K, 3)`` or ``(B, K, 3)`` float64; None means the
                link origins.

        Returns:
            :class:`PointKinematics` with ``position``/``velocity``/``bias_acceleration`` ``(B, K, 3)`` and
            ``jacobian`` ``(B, K, 3, n)``; ``p̈ = J q̈ + J̇ q̇``.
        """
        if isinstance(links, PointSet) and offsets is None and links.robot is self.robot:
            ps = links
            key = id(ps)
            if key in self._data or key in self._prefetched:  # already evaluated: views of its point_data
                data = self.point_data(ps)
                n = data.shape[-1] - 3
                return PointKinematics(data[..., n], data[..., n + 1], data[..., :n], data[..., n + 2])
        else:
            ps = self.robot.point_set(links, offsets)
        return self._points(ps)

    def _point_positions(self, ps: PointSet) -> torch.Tensor:
        """``(B, K, 3)`` world positions of the points of ``ps``."""
        if ps.homogeneous.ndim == 4 and ps.homogeneous.shape[0] != self.batch_size:
            raise ValueError(
                f"the point set's per-batch offsets are for batch {ps.homogeneous.shape[0]}, "
                f"the state has batch {self.batch_size}"
            )
        tk = self.link_transforms.index_select(1, ps.index)  # (B, K, 4, 4)
        return (tk @ ps.homogeneous)[..., :3, 0]

    def _points(self, ps: PointSet) -> PointKinematics:
        p = self._point_positions(ps)  # (B, K, 3)

        agg = self._prefix.index_select(1, ps.dofs)  # (B, K, 12)
        omega, lin, alpha, rest = agg.view(agg.shape[0], agg.shape[1], 4, 3).unbind(2)
        velocity = _cross(omega, p) - lin
        bias = _cross(alpha, p) + _cross(omega, velocity) + rest

        # J[b, k, :, i] = mask[k, i] (z_rev_i × (p_k − o_i) + z_pris_i)
        cols = _cross(self._z_rev.unsqueeze(1), p.unsqueeze(2) - self.joint_origins.unsqueeze(1))  # (B, K, n, 3)
        if self._z_pris is not None:
            cols = cols + self._z_pris.unsqueeze(1)
        jac = cols.transpose(-1, -2) * ps.mask  # (B, K, 3, n)
        return PointKinematics(position=p, velocity=velocity, jacobian=jac, bias_acceleration=bias)

    def frame(self, link: str | int) -> FrameKinematics:
        """Orientation, angular velocity, angular Jacobian and ``J̇_ω q̇`` of one link frame.

        ``rotation`` ``(B, 3, 3)`` has the link's axes in world as columns; ``ω̇ = J_ω q̈ + J̇_ω q̇``.
        """
        i = self.robot._link_index(link)
        t = self.robot._tables
        rot = self.link_transforms[:, i, :3, :3]
        agg = self._prefix.index_select(1, t.link_dofs[i : i + 1])[:, 0]  # (B, 12), as a tensor index (traceable)
        jac = (self._z_rev * t.ancestors[i].unsqueeze(-1)).transpose(-1, -2)  # (B, 3, n)
        return FrameKinematics(
            rotation=rot,
            angular_velocity=agg[..., 0:3],
            angular_jacobian=jac,
            angular_bias_acceleration=agg[..., 6:9],
        )
