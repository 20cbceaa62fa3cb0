"""A serial robot arm read from MJCF, with batched kinematics through pytorch-kinematics.

The chain is built from the compiled ``MjModel`` by :mod:`nullspace_rl.robot.mjcf_chain`. Forward
kinematics runs either through pytorch-kinematics' own ``forward_kinematics_tensor``
(``fk="pytorch_kinematics"``) or through :class:`~nullspace_rl.robot.serial_fk.SerialFK`
(``fk="fast"``, the default), which evaluates the same chain data with far fewer tensor operations and
is tested equal to it; Jacobians and ``J̇ q̇`` are computed from the frames by
:mod:`nullspace_rl.robot.kinematics` in both cases.

Limits are read from the compiled model, per joint ``<j>`` (names as compiled, so a prefix added when a
robot is attached into a scene applies to both the joint and its numerics):

- ``limits="hardware"``: position = the joint's ``range`` (±inf if the joint is not limited); velocity =
  custom numeric ``<j>:velocity_limit``; acceleration = ``<j>:acceleration_limit``; a missing numeric
  means no bound (+inf).
- ``limits="<set>"`` (e.g. ``"controller"``): numerics ``<j>:<set>:range`` (2 values),
  ``<j>:<set>:velocity_limit`` and ``<j>:<set>:acceleration_limit``; all are required.
- or a :class:`JointLimits` given directly.

The :class:`Robot` snapshots the model when built: moving the base afterwards (``model.body_pos``)
needs a new ``Robot.from_model``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from importlib import resources
from typing import NamedTuple

import mujoco
import numpy as np
import pytorch_kinematics as pk
import torch

from nullspace_rl.robot.errors import RobotModelError
from nullspace_rl.robot.kinematics import KinematicState, PointSet, PointUnion
from nullspace_rl.robot.mjcf_chain import (
    _body_joints,
    _pose,
    body_name,
    body_path,
    joint_name,
    named_id,
    serial_chain_from_model,
)
from nullspace_rl.robot.serial_fk import SerialFK
from nullspace_rl.robot.types import JointLimits, PointRef

ASSETS = ("planar3", "panda")
FK_BACKENDS = ("fast", "pytorch_kinematics")
_DTYPE = torch.float64


def asset_path(name: str) -> str:
    """Path of a shipped MJCF asset: ``"planar3"`` or ``"panda"``."""
    if name not in ASSETS:
        raise RobotModelError(f"no shipped robot named {name!r}; available: {list(ASSETS)}")
    return str(resources.files("nullspace_rl.robot") / "assets" / f"{name}.xml")


def load_robot(
    name: str, *, end_effector: str = "ee", limits: str | JointLimits = "hardware", fk: str = "fast"
) -> Robot:
    """A shipped robot: ``load_robot("planar3")``, ``load_robot("panda", limits="controller")``."""
    return Robot.from_mjcf(asset_path(name), end_effector=end_effector, limits=limits, fk=fk)


class _Tables(NamedTuple):
    """Index and mask tensors precomputed once per robot (see :mod:`nullspace_rl.robot.kinematics`)."""

    joint_frames: torch.Tensor  # (n,) long: pk frame of each joint (origin = joint anchor)
    revolute: torch.Tensor  # (n, 1) 1.0 for revolute joints
    prismatic: torch.Tensor  # (n, 1) 1.0 for prismatic joints
    all_revolute: bool
    link_frames: torch.Tensor  # (L,) long: pk frame of each link
    ancestors: torch.Tensor  # (L, n): A[l, i] = 1 if joint i moves link l, i.e. i < link_dofs[l]
    link_dofs: torch.Tensor  # (L,) long: number of joints moving link l (a prefix of the chain)


class Robot:
    """A serial chain from the world body to an end effector, and its batched kinematics.

    Build with :meth:`from_mjcf`, :meth:`from_model` or :func:`load_robot`. Links are the MuJoCo bodies
    on the path from the world to the end effector's body (world excluded), in chain order; other bodies
    of the scene are ignored. Joints are the hinge/slide joints on that path, or ``joint_names`` (a
    subset in chain order; the other joints on the path are then locked at ``model.qpos0``).

    Attributes:
        dof: number of joints ``n``; ``joint_names`` (n,), ``link_names`` (L,) in chain order.
        limits: :class:`JointLimits` of the chosen limit set.
        end_effector: :class:`PointRef` of the end effector (a site, or a body's origin).
        qpos_indices, qvel_indices: read-only int arrays, where the joints sit in ``data.qpos``/``qvel``.
        chain: the pytorch-kinematics ``SerialChain`` (float64); model: the ``MjModel`` it was built from.
        fk: ``"fast"`` or ``"pytorch_kinematics"``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        end_effector: str = "ee",
        joint_names: Sequence[str] | None = None,
        limits: str | JointLimits = "hardware",
        fk: str = "fast",
    ):
        if fk not in FK_BACKENDS:
            raise ValueError(f"fk must be one of {FK_BACKENDS}, got {fk!r}")
        self.model = model
        ee_body, ee_offset = self._resolve_end_effector(model, end_effector)
        path = body_path(model, ee_body)
        path_joints = [j for b in path for j in _body_joints(model, b)]
        path_joint_names = [joint_name(model, j) for j in path_joints]
        if joint_names is None:
            dof_joints = path_joints
        else:
            if isinstance(joint_names, str):  # a list of its letters otherwise
                raise RobotModelError(f"joint_names must be a list of joint names, got the string {joint_names!r}")
            joint_names = list(joint_names)
            unknown = [n for n in joint_names if n not in path_joint_names]
            if unknown:
                raise RobotModelError(
                    f"joints {unknown} are not on the chain to {end_effector!r}; chain joints: {path_joint_names}"
                )
            order = [path_joint_names.index(n) for n in joint_names]
            if order != sorted(order) or len(set(order)) != len(order):
                raise RobotModelError(
                    f"joint_names must list distinct chain joints in chain order {path_joint_names}; got {joint_names}"
                )
            dof_joints = [path_joints[i] for i in order]

        self.chain: pk.SerialChain = serial_chain_from_model(model, ee_body, joints=dof_joints)
        pk_joint_names = list(self.chain.get_joint_parameter_names())
        self._joint_ids = dof_joints
        self.joint_names: tuple[str, ...] = tuple(joint_name(model, j) for j in dof_joints)
        if pk_joint_names != list(self.joint_names):
            raise RobotModelError(
                f"chain joints {pk_joint_names} differ from the requested joints {list(self.joint_names)}"
            )
        self.link_names: tuple[str, ...] = tuple(body_name(model, b) for b in path)
        self._link_body_ids = dict(zip(self.link_names, path))
        self._link_to_index = {name: i for i, name in enumerate(self.link_names)}
        self.qpos_indices = np.array([model.jnt_qposadr[j] for j in dof_joints], dtype=np.int64)
        self.qvel_indices = np.array([model.jnt_dofadr[j] for j in dof_joints], dtype=np.int64)
        self.qpos_indices.setflags(write=False)
        self.qvel_indices.setflags(write=False)
        self._tables = self._build_tables()
        self.fk = fk
        self._serial_fk = SerialFK(self.chain, list(self.link_names)) if fk == "fast" else None
        self.end_effector = PointRef(body_name(model, ee_body), torch.as_tensor(ee_offset, dtype=_DTYPE))
        self.limits = self._read_limits(limits)
        self._last_state = None  # (q copy, qd copy, KinematicState, made in inference mode) of the last state() call

    # ----------------------------------------------------------------------------------------- building
    @classmethod
    def from_mjcf(
        cls,
        source: str | os.PathLike,
        end_effector: str = "ee",
        joint_names: Sequence[str] | None = None,
        limits: str | JointLimits = "hardware",
        assets: dict[str, bytes] | None = None,
        fk: str = "fast",
    ) -> Robot:
        """From an MJCF file path or an XML string (anything containing ``<mujoco``), robot or whole scene."""
        text = os.fspath(source)
        if "<mujoco" in text:
            model = mujoco.MjModel.from_xml_string(text, assets=assets)
        else:
            model = mujoco.MjModel.from_xml_path(text, assets=assets)
        return cls(model, end_effector=end_effector, joint_names=joint_names, limits=limits, fk=fk)

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        end_effector: str = "ee",
        joint_names: Sequence[str] | None = None,
        limits: str | JointLimits = "hardware",
        fk: str = "fast",
    ) -> Robot:
        """From an already compiled :class:`mujoco.MjModel` (e.g. the env's physics model)."""
        return cls(model, end_effector=end_effector, joint_names=joint_names, limits=limits, fk=fk)

    @staticmethod
    def _resolve_end_effector(model: mujoco.MjModel, name: str) -> tuple[int, np.ndarray]:
        sid = name_to_id(model, mujoco.mjtObj.mjOBJ_SITE, name, "end effector")
        if sid >= 0:
            if int(model.site_bodyid[sid]) == 0:
                raise RobotModelError(f"end effector {name!r} is a site of the world body, which no joint moves")
            return int(model.site_bodyid[sid]), np.array(model.site_pos[sid], dtype=np.float64)
        bid = named_id(model, "body", name)  # a nameless body by the name link_names gives it
        if bid > 0:
            return bid, np.zeros(3)
        sites = [model.site(i).name for i in range(model.nsite)]
        bodies = [body_name(model, i) for i in range(1, model.nbody)]
        raise RobotModelError(
            f"end effector {name!r} is neither a site nor a body of the model; sites: {sites}; bodies: {bodies}"
        )

    def _build_tables(self) -> _Tables:
        chain = self.chain
        n = len(self.joint_names)
        frame_of = chain.frame_to_idx
        joint_frames = []
        for j in self._joint_ids:
            b = int(self.model.jnt_bodyid[j])
            anchored = f"{body_name(self.model, b)}@{joint_name(self.model, j)}"
            joint_frames.append(frame_of[anchored] if anchored in frame_of else frame_of[body_name(self.model, b)])
        # Ancestry from pk's per-frame parent lists: joint i moves frame f if its frame is on f's path.
        ancestors_of = [set(int(x) for x in chain.parents_indices[f]) for f in range(len(chain.parents_indices))]
        link_frames = [frame_of[name] for name in self.link_names]
        ancestors = torch.tensor(
            [[1.0 if joint_frames[i] in ancestors_of[f] else 0.0 for i in range(n)] for f in link_frames],
            dtype=_DTYPE,
        ).reshape(len(link_frames), n)
        if not torch.equal(chain.axes, torch.tensor([[0.0, 0.0, 1.0]], dtype=_DTYPE).expand(n, 3)):
            raise RobotModelError("every joint frame of the chain must have its joint axis as z (see mjcf_chain)")
        link_dofs = ancestors.sum(dim=1).to(torch.long)
        # Serial chain, joints in chain order: each link is moved by a prefix of the joints.
        prefix = (torch.arange(n).unsqueeze(0) < link_dofs.unsqueeze(1)).to(_DTYPE)
        if not torch.equal(prefix, ancestors):
            raise RobotModelError(f"joints {list(self.joint_names)} are not in chain order")
        revolute = torch.tensor(
            [1.0 if int(self.model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE) else 0.0 for j in self._joint_ids],
            dtype=_DTYPE,
        ).reshape(n, 1)
        return _Tables(
            joint_frames=torch.tensor(joint_frames, dtype=torch.long),
            revolute=revolute,
            prismatic=1.0 - revolute,
            all_revolute=bool(torch.all(revolute == 1.0)),
            link_frames=torch.tensor(link_frames, dtype=torch.long),
            ancestors=ancestors,
            link_dofs=link_dofs,
        )

    def _read_limits(self, limits: str | JointLimits) -> JointLimits:
        n = self.dof
        if isinstance(limits, JointLimits):
            fields = {}
            for field, value in limits._asdict().items():
                tensor = torch.as_tensor(value, dtype=_DTYPE)
                if tensor.shape != (n,):
                    raise RobotModelError(f"limits.{field} must have shape ({n},), got {tuple(tensor.shape)}")
                fields[field] = tensor
            return _checked_limits(JointLimits(**fields), self.joint_names, "limits.")
        if not isinstance(limits, str):
            raise TypeError(f"limits must be a limit-set name or a JointLimits, got {type(limits).__name__}")
        model = self.model
        lower, upper, vel, acc = (np.full(n, -np.inf), np.full(n, np.inf), np.full(n, np.inf), np.full(n, np.inf))
        missing = []

        def numeric(name: str, size: int) -> np.ndarray | None:
            nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
            if nid < 0:
                return None
            adr, sz = int(model.numeric_adr[nid]), int(model.numeric_size[nid])
            if sz != size:
                raise RobotModelError(f"custom numeric {name!r} must hold {size} value(s), holds {sz}")
            return np.array(model.numeric_data[adr : adr + sz], dtype=np.float64)

        for i, (j, name) in enumerate(zip(self._joint_ids, self.joint_names)):
            if limits == "hardware":
                if model.jnt_limited[j]:
                    lower[i], upper[i] = model.jnt_range[j]
                v = numeric(f"{name}:velocity_limit", 1)
                a = numeric(f"{name}:acceleration_limit", 1)
                vel[i] = np.inf if v is None else v[0]
                acc[i] = np.inf if a is None else a[0]
            else:
                prefix = f"{name}:{limits}:"
                r = numeric(prefix + "range", 2)
                v = numeric(prefix + "velocity_limit", 1)
                a = numeric(prefix + "acceleration_limit", 1)
                for key, val in (("range", r), ("velocity_limit", v), ("acceleration_limit", a)):
                    if val is None:
                        missing.append(prefix + key)
                if r is not None:
                    lower[i], upper[i] = r
                if v is not None:
                    vel[i] = v[0]
                if a is not None:
                    acc[i] = a[0]
        if missing:
            raise RobotModelError(
                f"limit set {limits!r} is incomplete: the model lacks custom numerics {missing}"
            )
        limits_read = JointLimits(
            position_lower=torch.as_tensor(lower, dtype=_DTYPE),
            position_upper=torch.as_tensor(upper, dtype=_DTYPE),
            velocity=torch.as_tensor(vel, dtype=_DTYPE),
            acceleration=torch.as_tensor(acc, dtype=_DTYPE),
        )
        return _checked_limits(limits_read, self.joint_names, f"limit set {limits!r}: ")

    # ------------------------------------------------------------------------------------------- queries
    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def __repr__(self) -> str:
        return f"Robot(dof={self.dof}, joints={list(self.joint_names)}, end_effector={self.end_effector.link!r})"

    def site(self, name: str) -> PointRef:
        """A site as a point on a link: ``PointRef(link, offset in the link frame)``.

        The site may sit on a chain link or on a body rigidly attached (no joints) below one.
        """
        model = self.model
        sid = name_to_id(model, mujoco.mjtObj.mjOBJ_SITE, name, "site")
        if sid < 0:
            sites = [model.site(i).name for i in range(model.nsite)]
            raise RobotModelError(f"no site named {name!r}; sites: {sites}")
        pose = np.eye(4)
        pose[:3, 3] = model.site_pos[sid]
        b = int(model.site_bodyid[sid])
        start = b
        link_ids = set(self._link_body_ids.values())
        while b not in link_ids:
            if b == 0 or model.body_jntnum[b] > 0 or model.body_mocapid[b] >= 0:
                raise RobotModelError(
                    f"site {name!r} is on body {body_name(model, start)!r}, which is neither a link of the "
                    f"chain nor rigidly attached to one; links: {list(self.link_names)}"
                )
            pose = _pose(model.body_pos[b], model.body_quat[b]) @ pose
            b = int(model.body_parentid[b])
        return PointRef(body_name(model, b), torch.as_tensor(pose[:3, 3], dtype=_DTYPE))

    def link_indices(self, links: Sequence[str]) -> torch.Tensor:
        """``(K,)`` long tensor of link indices, to precompute the ``links`` argument of ``points``."""
        if isinstance(links, str):
            links = [links]
        return torch.tensor([self._link_index(name) for name in links], dtype=torch.long)

    def _link_index(self, link: str | int) -> int:
        if isinstance(link, str):
            try:
                return self._link_to_index[link]
            except KeyError:
                raise RobotModelError(f"unknown link {link!r}; links: {list(self.link_names)}") from None
        if isinstance(link, bool) or not isinstance(link, (int, np.integer, torch.Tensor)) or (
                isinstance(link, torch.Tensor) and (link.numel() != 1 or link.is_floating_point())):
            raise RobotModelError(f"a link is a name or an integer index, got {link!r}")
        i = int(link)
        if not 0 <= i < len(self.link_names):
            raise RobotModelError(f"link index {i} out of range; links: {list(self.link_names)}")
        return i

    def point_set(
        self,
        links: Sequence[str] | Sequence[PointRef] | torch.Tensor | PointSet,
        offsets: torch.Tensor | np.ndarray | None = None,
    ) -> PointSet:
        """Validate and lay out ``K`` points once, for :meth:`KinematicState.points` on every step.

        Args as :meth:`KinematicState.points`: link names, a ``(K,)`` index tensor, or PointRefs (then
        ``offsets`` is None); ``offsets`` ``(K, 3)`` (or ``(B, K, 3)``) float64 in each link's frame.
        """
        if isinstance(links, PointSet):
            if offsets is not None:
                raise ValueError("offsets must be None when links is a PointSet (it carries its offsets)")
            if links.robot is not self:
                raise RobotModelError("this PointSet was built by another robot")
            return links
        if isinstance(links, torch.Tensor):
            if links.dtype != torch.long or links.dim() != 1:
                raise TypeError("links as a tensor must be a 1-D long tensor of link indices")
            idx = links
            if idx.numel():
                lo, hi = torch.aminmax(idx)
                if int(lo) < 0 or int(hi) >= len(self.link_names):
                    raise RobotModelError(
                        f"link indices {idx.tolist()} out of range; links: {list(self.link_names)}"
                    )
        else:
            if isinstance(links, str):
                links = [links]
            links = list(links)
            if links and all(isinstance(x, PointRef) for x in links):
                if offsets is not None:
                    raise ValueError("offsets must be None when links are PointRefs (they carry their offsets)")
                offsets = torch.stack([torch.as_tensor(x.offset, dtype=_DTYPE) for x in links])
                links = [x.link for x in links]
            idx = torch.tensor([self._link_index(x) for x in links], dtype=torch.long)
        k = idx.shape[0]
        if offsets is None:
            offsets = torch.zeros(k, 3, dtype=_DTYPE)
        else:
            offsets = _as_float64(offsets, "offsets")
            if not (offsets.dim() == 2 and offsets.shape == (k, 3)) and not (
                offsets.dim() == 3 and offsets.shape[1:] == (k, 3)
            ):
                raise ValueError(
                    f"offsets must have shape (K, 3) = ({k}, 3) or (B, K, 3) = (B, {k}, 3), got {tuple(offsets.shape)}"
                )
            if not math.isfinite(float(offsets.detach().sum())):
                raise ValueError("offsets contain NaN or inf (or overflow)")
        t = self._tables
        return PointSet(
            links=tuple(self.link_names[i] for i in idx.tolist()),
            offsets=offsets,
            index=idx,
            dofs=t.link_dofs.index_select(0, idx),
            mask=t.ancestors.index_select(0, idx).unsqueeze(1),
            homogeneous=torch.nn.functional.pad(offsets, (0, 1), value=1.0).unsqueeze(-1),
            robot=self,
        )

    def point_union(self, point_sets: Sequence[PointSet]) -> PointUnion:
        """Merge :class:`PointSet` s (of this robot, with ``(K, 3)`` offsets) into a :class:`PointUnion`.

        A point asked for by several sets (same link, same offset) is evaluated once; after
        ``state.prefetch(union)`` every member set is a slice of one kinematics call.
        """
        rows_of: dict[tuple, int] = {}
        index, offsets, members = [], [], {}
        for ps in point_sets:
            if not isinstance(ps, PointSet):
                raise TypeError(f"point_union takes PointSets (Robot.point_set), got {type(ps).__name__}")
            ps = self.point_set(ps)  # checks that it is this robot's
            if ps.offsets.dim() != 2:
                raise ValueError("point_union: point sets with per-batch offsets (B, K, 3) cannot be merged")
            rows = []
            for i, offset in zip(ps.index.tolist(), ps.offsets.tolist()):
                key = (i, *offset)
                if key not in rows_of:
                    rows_of[key] = len(index)
                    index.append(i)
                    offsets.append(offset)
                rows.append(rows_of[key])
            start = rows[0] if rows else 0
            consecutive = rows == list(range(start, start + len(rows)))
            members[id(ps)] = (ps, slice(start, start + len(rows)) if consecutive else torch.tensor(rows))
        union = self.point_set(
            torch.tensor(index, dtype=torch.long), torch.tensor(offsets, dtype=_DTYPE).reshape(len(index), 3)
        )
        return PointUnion(union, members)

    # ------------------------------------------------------------------------------------------ kinematics
    def state(self, q, qd=None) -> KinematicState:
        """Kinematics at joint positions ``q`` and velocities ``qd`` (zeros if None).

        Args:
            q, qd: ``(B, n)`` or ``(n,)`` float64 torch tensors or numpy arrays (float32 raises TypeError;
                cast explicitly). ``(n,)`` is treated as a batch of one.

        Returns:
            A :class:`KinematicState`; one batched forward-kinematics call for all links.

        The last state is kept: a call at equal ``q`` and ``q̇`` (same shape and values, no autograd)
        returns that same object with the kinematics it has computed so far, but for one made in
        ``torch.inference_mode`` when called outside it. In an environment step
        the constraint monitor measures the new state and the next control step starts from it; they
        share one evaluation this way.
        """
        q, qd = self.joint_state(q, qd)
        if q.requires_grad or qd.requires_grad:  # a graph to differentiate: never shared
            self._last_state = None
            return KinematicState(self, q, qd, *self.transforms(q))
        last, inference = self._last_state, torch.is_inference_mode_enabled()
        if (last is not None and last[0].shape == q.shape and torch.equal(last[0], q) and torch.equal(last[1], qd)
                and (inference or not last[3])):  # inference tensors are of no use to autograd outside it
            return last[2]
        q, qd = q.clone(), qd.clone()  # the kept state owns its joint state: the caller may write to theirs
        state = KinematicState(self, q, qd, *self.transforms(q))
        self._last_state = (q, qd, state, inference)
        return state

    def joint_state(self, q, qd=None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(q, q̇)`` checked as :meth:`state` takes them: ``(B, n)`` float64 tensors (views of the
        arguments where possible; zeros for ``qd=None``). ``TypeError``/``ValueError`` name a
        wrong dtype, shape, or a non-finite entry."""
        q = self._joint_input(q, "q")
        if qd is None:
            qd = torch.zeros_like(q)
        else:
            qd = self._joint_input(qd, "qd")
            if qd.shape != q.shape:
                raise ValueError(f"q and qd must have the same shape, got q {tuple(q.shape)} and qd {tuple(qd.shape)}")
        # One reduction instead of two isfinite passes: any NaN/inf makes the sum non-finite.
        if not math.isfinite(float((q + qd).sum().detach())):
            for name, x in (("q", q), ("qd", qd)):
                if not bool(torch.isfinite(x).all()):
                    raise ValueError(f"{name} contains NaN or inf")
            raise ValueError("q or qd is too large (its sum overflows)")
        return q, qd

    def transforms(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World transforms ``(links (B, L, 4, 4), joint frames (B, n, 4, 4))`` at validated ``q`` (B, n).

        ``fk="pytorch_kinematics"``: ``chain.forward_kinematics_tensor`` (all frames in one call);
        ``fk="fast"`` (default): :class:`~nullspace_rl.robot.serial_fk.SerialFK`, the same transforms
        from the same chain data with fewer tensor operations (tested equal to 1e-12).
        """
        if self._serial_fk is not None:
            return self._serial_fk(q)
        frames = self.chain.forward_kinematics_tensor(q)  # (F, B, 4, 4)
        t = self._tables
        return frames[t.link_frames].transpose(0, 1), frames[t.joint_frames].transpose(0, 1)

    def _joint_input(self, x, name: str) -> torch.Tensor:
        x = _as_float64(x, name)
        n = self.dof
        if (x.ndim not in (1, 2)) or x.shape[-1] != n:
            raise ValueError(f"{name} must have shape (B, {n}) or ({n},), got {tuple(x.shape)}")
        return x.unsqueeze(0) if x.ndim == 1 else x


def name_to_id(model: mujoco.MjModel, kind: mujoco.mjtObj, name, what: str) -> int:
    """``mujoco.mj_name2id(model, kind, name)`` (-1 for no such object), with a ``name`` that is not a
    string refused by a :class:`RobotModelError` naming ``what`` (MuJoCo's binding crashes the
    interpreter on ``None``)."""
    if not isinstance(name, str):
        raise RobotModelError(f"{what} must be a name (a string), got {name!r}")
    return mujoco.mj_name2id(model, kind, name)


def _checked_limits(limits: JointLimits, joint_names: Sequence[str], prefix: str) -> JointLimits:
    """``limits`` if no entry is NaN, ``position_lower ≤ position_upper`` and the velocity and
    acceleration bounds are ``≥ 0``; else :class:`RobotModelError` naming the field and the joints."""

    def joints(bad: torch.Tensor) -> list[str]:
        return [name for name, b in zip(joint_names, bad.tolist()) if b]

    for field, value in limits._asdict().items():
        if torch.isnan(value).any():
            raise RobotModelError(f"{prefix}{field} is NaN for joints {joints(torch.isnan(value))}")
    bad = limits.position_lower > limits.position_upper
    if bad.any():
        raise RobotModelError(f"{prefix}position_lower > position_upper for joints {joints(bad)}")
    for field in ("velocity", "acceleration"):
        bad = getattr(limits, field) < 0
        if bad.any():
            raise RobotModelError(f"{prefix}{field} must be >= 0, is negative for joints {joints(bad)}")
    return limits


def _as_float64(x, name: str) -> torch.Tensor:
    """A float64 CPU tensor view of ``x`` (tensor, ndarray, or nested sequence of Python numbers)."""
    if isinstance(x, torch.Tensor):
        tensor = x
    elif isinstance(x, np.ndarray):
        if x.dtype != np.float64:
            raise TypeError(f"{name} must be float64, got numpy {x.dtype}")
        tensor = torch.from_numpy(x)
    elif isinstance(x, (list, tuple)):
        tensor = torch.tensor(x, dtype=_DTYPE)
    else:
        raise TypeError(f"{name} must be a float64 torch tensor or numpy array, got {type(x).__name__}")
    if tensor.dtype != _DTYPE:
        raise TypeError(f"{name} must be float64, got {tensor.dtype}; cast it explicitly (e.g. .double())")
    if not tensor.is_cpu:
        raise ValueError(f"{name} must be on the CPU, got device {tensor.device}")
    return tensor
