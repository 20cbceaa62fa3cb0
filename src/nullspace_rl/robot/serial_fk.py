"""Forward kinematics of a serial pytorch-kinematics chain with few tensor operations.

pytorch-kinematics' ``Chain.forward_kinematics_tensor`` is general (trees, any mix of joint types): per
tree level it gathers parents, multiplies and scatters, and it builds every joint's rotation from nine
stacked scalars. At batch 1 that is a few hundred small tensor operations' worth of Python and dispatch
overhead (measured ~170–250 µs for the Panda on one CPU core), more than the rest of a control step.

:class:`SerialFK` computes the same world transforms for a *serial* chain from the chain's own parsed
data (each frame's ``link.offset @ joint.offset``, joint axes and types), so the two cannot drift apart:

- fixed frames are folded into the constant offset of the next joint frame (or into a constant
  transform after the last joint frame they hang from);
- a revolute joint's motion ``M(θ) = a aᵀ + c·(I − a aᵀ) + s·[a]×`` (Rodrigues) and a prismatic one's
  (a translation ``a·θ``) are linear in ``(1, cos θ, sin θ, θ)``, so each joint's local transform
  ``S_k · M_k(θ_k)`` (constant offset times motion) is a sum of four precomputed 4×4 matrices weighted
  by those scalars: a few elementwise operations for all joints and the whole batch;
- ``T_k = T_{k−1} · S_k M_k(θ_k)``: ``n − 1`` batched 4×4 products; links that are not joint frames are
  one constant product after their joint frame.

Tests check it against ``forward_kinematics_tensor`` on every link and joint frame (to 1e-12).
"""

from __future__ import annotations

import torch
import pytorch_kinematics as pk

_DTYPE = torch.float64


class SerialFK:
    """World transforms of chosen frames of a serial chain.

    Args:
        chain: a serial pytorch-kinematics chain (every frame has at most one child), float64.
        link_frames: names of the frames whose transforms :meth:`__call__` returns as "links".

    Calling it with ``q`` of shape ``(B, n)`` (the chain's joint order) returns
    ``(link_transforms (B, L, 4, 4), joint_transforms (B, n, 4, 4))``, the latter being each joint's
    frame (whose origin is the joint anchor and whose rotation carries the joint axis).
    """

    def __init__(self, chain: pk.Chain, link_frames: list[str]):
        joint_order = list(chain.get_joint_parameter_names())
        n = len(joint_order)
        eye = torch.eye(4, dtype=_DTYPE)
        statics, axes, revolute = [], [], []
        frame_anchor: dict[str, tuple[int, torch.Tensor]] = {}  # frame -> (joint index or -1, constant)
        pending = eye.clone()
        last_joint = -1
        frame = chain.find_frame(chain.idx_to_frame[0])  # the root
        while True:
            if len(frame.children) > 1:
                raise ValueError(f"SerialFK needs a serial chain; frame {frame.name!r} has several children")
            offset = eye.clone()
            if frame.link.offset is not None:
                offset = offset @ frame.link.offset.get_matrix()[0].to(_DTYPE)
            if frame.joint.offset is not None:
                offset = offset @ frame.joint.offset.get_matrix()[0].to(_DTYPE)
            pending = pending @ offset
            if frame.joint.joint_type == "fixed":
                frame_anchor[frame.name] = (last_joint, pending.clone())
            else:
                k = joint_order.index(frame.joint.name)
                if k != last_joint + 1:
                    raise ValueError("SerialFK expects the chain's joints in chain order")
                statics.append(pending.clone())
                axes.append(frame.joint.axis.to(_DTYPE))
                revolute.append(frame.joint.joint_type == "revolute")
                last_joint = k
                pending = eye.clone()
                frame_anchor[frame.name] = (k, eye.clone())
            if not frame.children:
                break
            frame = frame.children[0]
        if len(statics) != n:
            raise ValueError("SerialFK: the chain's joints are not all on one path")

        self.n = n
        self.has_prismatic = not all(revolute)
        self.has_revolute = any(revolute)
        a = torch.stack(axes) if axes else torch.zeros(0, 3, dtype=_DTYPE)
        rev = torch.tensor(revolute, dtype=_DTYPE).reshape(n, 1, 1)
        pad = lambda m: torch.nn.functional.pad(m, (0, 1, 0, 1))  # noqa: E731  (n,3,3) -> (n,4,4)
        eye3 = pad(torch.eye(3, dtype=_DTYPE).expand(n, 3, 3))
        skew = torch.zeros(n, 3, 3, dtype=_DTYPE)
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        skew = skew - skew.transpose(1, 2)
        outer = pad(a.unsqueeze(-1) * a.unsqueeze(-2))
        homogeneous = torch.zeros(n, 4, 4, dtype=_DTYPE)
        homogeneous[:, 3, 3] = 1.0
        slide = torch.zeros(n, 4, 4, dtype=_DTYPE)
        slide[:, :3, 3] = a
        statics = torch.stack(statics) if statics else torch.zeros(0, 4, 4, dtype=_DTYPE)
        # M(θ) = constant + c·(I − a aᵀ) + s·[a]× + θ·slide  (revolute: constant = a aᵀ ⊕ 1; prismatic: I₄)
        # and S·M(θ) is linear in (1, c, s, θ): precompute S times each part.
        constant = homogeneous + rev * outer + (1.0 - rev) * eye3
        self._local_constant = statics @ constant
        self._local_cos = statics @ (rev * (eye3 - outer))
        self._local_sin = statics @ (rev * pad(skew))
        self._local_slide = statics @ ((1.0 - rev) * slide)
        # Links: a joint frame itself, or a constant transform after a joint frame (or after the world).
        self._link_order: list[int] = []
        self._extra: list[tuple[int, torch.Tensor]] = []  # (anchor joint + 1, constant) for other links
        for name in link_frames:
            k, constant_after = frame_anchor[name]
            if torch.equal(constant_after, eye) and k >= 0:
                self._link_order.append(k + 1)
            else:
                self._link_order.append(n + 1 + len(self._extra))
                self._extra.append((k + 1, constant_after))
        self._link_index = torch.tensor(self._link_order, dtype=torch.long)
        self._eye = eye

    def __call__(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = q.shape[0]
        n = self.n
        if n == 0:
            world = [self._eye.expand(b, 4, 4)]
            for anchor, constant in self._extra:
                world.append(constant.expand(b, 4, 4))
            return torch.stack([world[i] for i in self._link_order], dim=1), q.new_zeros(b, 0, 4, 4)
        theta = q[..., None, None]  # (B, n, 1, 1)
        local = self._local_constant
        if self.has_revolute:
            local = torch.addcmul(torch.addcmul(local, torch.cos(theta), self._local_cos), torch.sin(theta), self._local_sin)
        if self.has_prismatic:
            local = torch.addcmul(local, theta, self._local_slide)
        local = local.unbind(1)  # n × (B, 4, 4): S_k M_k(θ_k) (θ broadcasts the constants to (B, n, 4, 4))
        world = [None, local[0]]  # index 0 = the world frame, used by no link (see __init__)
        for k in range(1, n):
            world.append(torch.bmm(world[-1], local[k]))
        for anchor, constant in self._extra:
            world.append(constant.expand(b, 4, 4) if anchor == 0 else world[anchor] @ constant)
        links = torch.stack([world[i] for i in self._link_order], dim=1)  # (B, L, 4, 4)
        return links, torch.stack(world[1 : n + 1], dim=1)
