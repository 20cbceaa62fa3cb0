"""Build a pytorch-kinematics chain from a compiled MuJoCo model.

Why this module exists instead of ``pytorch_kinematics.build_chain_from_mjcf``:

1. **It does not run with the MuJoCo installed here.** pytorch-kinematics 0.10 maps joint types with a
   dict keyed by ``mujoco.mjtJoint`` enum members (``JOINT_TYPE_MAP[joint.type[0]]``). With mujoco 4.x
   ``model.joint(i).type[0]`` is a ``numpy.int32`` that no longer hashes like the enum, so every hinge
   raises ``KeyError: np.int32(3)``. We map joint types by their integer value instead.
2. **It must match what MuJoCo simulates.** We read the *compiled* model (``body_pos``, ``body_quat``,
   ``jnt_pos``, ``jnt_axis``: after defaults, ``fromto``/``euler``/``axisangle`` conversions and axis
   normalisation), not the XML text. MuJoCo turns a body about a hinge through the joint's anchor
   ``jnt_pos``; pytorch-kinematics' loader places the frame *at* the anchor and so moves every point of
   the body by ``jnt_pos`` when it is not zero (one of the wrong-Jacobian reports upstream). Here a joint
   becomes a pk frame whose origin is the anchor and whose z axis is the joint axis (so the pk joint
   axis is always ``(0, 0, 1)`` and a joint's world axis is a column of its frame), and the body frame is
   a fixed child of it (at ``-jnt_pos``, turned back); bodies with several hinges/slides chain one frame
   per joint, in MuJoCo's order. When the anchor is the body origin and the axis is z (the usual case),
   the joint frame *is* the body frame.
3. **Scenes.** A scene holds bodies the robot does not drive (tables, cabinets, free-floating objects).
   :func:`chain_from_model` builds frames only for the bodies asked for, so a free joint elsewhere in
   the scene does not stop a robot chain from being built; inside the chain only hinge (→ ``revolute``)
   and slide (→ ``prismatic``) joints are accepted, ball and free joints raise :class:`RobotModelError`.

Frame naming in the returned chain: a body's frame is named after the body (``body<id>`` if it has no
name); the frame of a joint whose anchor is not the body origin or whose axis is not the body's z axis
is named ``"<body>@<joint>"``; the world body is the root frame. Joint names are MuJoCo's
(``joint<id>`` if unnamed). Every joint's pk axis is ``(0, 0, 1)`` in its own frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import mujoco
import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.transforms as tf
import torch
from pytorch_kinematics.frame import Frame, Joint, Link

from nullspace_rl.robot.errors import RobotModelError

# MuJoCo joint type (int value of mujoco.mjtJoint) -> pytorch-kinematics joint type.
_SUPPORTED_JOINT_TYPES = {
    int(mujoco.mjtJoint.mjJNT_HINGE): "revolute",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic",
}
_JOINT_TYPE_NAMES = {
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
}

_DTYPE = torch.float64


def body_name(model: mujoco.MjModel, body_id: int) -> str:
    """MuJoCo's name of a body, or ``body<id>`` when it has none (``world`` for body 0)."""
    name = model.body(body_id).name
    return name if name else f"body{body_id}"


def joint_name(model: mujoco.MjModel, joint_id: int) -> str:
    """MuJoCo's name of a joint, or ``joint<id>`` when it has none."""
    name = model.joint(joint_id).name
    return name if name else f"joint{joint_id}"


def body_path(model: mujoco.MjModel, body_id: int) -> list[int]:
    """Body ids from the first body below the world down to ``body_id`` (world excluded)."""
    path = []
    b = int(body_id)
    while b != 0:
        path.append(b)
        b = int(model.body_parentid[b])
    return path[::-1]


def _pose(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position and a (w, x, y, z) unit quaternion, in float64."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    out = np.eye(4)
    out[:3, :3] = mat.reshape(3, 3)
    out[:3, 3] = pos
    return out


def _translation(pos: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = pos
    return out


def _z_to(axis: np.ndarray) -> np.ndarray:
    """A 4x4 rotation taking the z axis to the unit vector ``axis`` (identity when it is z already)."""
    if np.array_equal(axis, [0.0, 0.0, 1.0]):
        return np.eye(4)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(axis, dtype=np.float64))
    return _pose(np.zeros(3), quat)


def _joint_motion(joint_type: int, axis: np.ndarray, value: float) -> np.ndarray:
    """Transform of a hinge (rotation about ``axis``) or slide (translation along it) at ``value``."""
    if joint_type == int(mujoco.mjtJoint.mjJNT_SLIDE):
        return _translation(np.asarray(axis) * value)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(value))
    return _pose(np.zeros(3), quat)


def _transform(matrix: np.ndarray) -> tf.Transform3d:
    return tf.Transform3d(matrix=torch.as_tensor(matrix, dtype=_DTYPE), dtype=_DTYPE)


def _check_joint_type(model: mujoco.MjModel, joint_id: int) -> int:
    jtype = int(model.jnt_type[joint_id])
    if jtype not in _SUPPORTED_JOINT_TYPES:
        kind = _JOINT_TYPE_NAMES.get(jtype, f"type {jtype}")
        raise RobotModelError(
            f"joint {joint_name(model, joint_id)!r} of body "
            f"{body_name(model, int(model.jnt_bodyid[joint_id]))!r} is a {kind} joint; only hinge and "
            "slide joints can be part of a kinematic chain"
        )
    return jtype


def chain_from_model(
    model: mujoco.MjModel,
    bodies: Iterable[int | str] | None = None,
    joints: Sequence[int | str] | None = None,
) -> pk.Chain:
    """A float64 :class:`pytorch_kinematics.Chain` of ``bodies`` of a compiled MuJoCo model.

    Args:
        model: the compiled model; the chain copies its current ``body_pos``/``body_quat``/``jnt_*``.
        bodies: ids or names of the bodies to include (default: all). Every body's parent must be
            included too, or be the world body. The world body is always the root frame.
        joints: ids or names of the joints that become degrees of freedom (default: every joint of the
            included bodies). Other hinge/slide joints of included bodies are locked at ``model.qpos0``
            and folded into fixed transforms.

    Returns:
        A chain whose frame for body ``b`` has, at joint values ``q``, the world pose MuJoCo computes in
        ``data.xpos[b]``/``data.xmat[b]`` when the chain's joints are at ``q`` (and locked joints at
        ``qpos0``). Its joint order (``chain.get_joint_parameter_names()``) is depth-first through the
        bodies, i.e. the chain order for a serial chain.

    Raises:
        RobotModelError: a ball or free joint in an included body, an unknown body or joint, a body
            whose parent is not included, or a requested joint that is not in an included body.
    """
    if bodies is None:
        body_ids = list(range(1, model.nbody))
    else:
        body_ids = sorted({_body_id(model, b) for b in bodies} - {0})
    included = set(body_ids) | {0}
    for b in body_ids:
        parent = int(model.body_parentid[b])
        if parent not in included:
            raise RobotModelError(
                f"body {body_name(model, b)!r} is included but its parent {body_name(model, parent)!r} is not"
            )

    if joints is None:
        dof_joints = {j for b in body_ids for j in _body_joints(model, b)}
    else:
        dof_joints = {_joint_id(model, j) for j in joints}
        for j in dof_joints:
            if int(model.jnt_bodyid[j]) not in included:
                raise RobotModelError(
                    f"joint {joint_name(model, j)!r} belongs to body "
                    f"{body_name(model, int(model.jnt_bodyid[j]))!r}, which is not in the chain"
                )

    check_distinct_names(model, "body", [0, *body_ids])  # the chain's frames are named after them
    check_distinct_names(model, "joint", [j for b in body_ids for j in _body_joints(model, b)])
    root = Frame(body_name(model, 0), link=Link(body_name(model, 0)), joint=Joint(dtype=_DTYPE))
    last_frame = {0: root}
    # Children are visited in body-id order, which is MuJoCo's depth-first order.
    for b in body_ids:
        if model.body_mocapid[b] >= 0:
            raise RobotModelError(
                f"body {body_name(model, b)!r} is a mocap body: its pose is set by data.mocap_pos/mocap_quat, "
                "not by joints, so it cannot be part of a kinematic chain"
            )
        parent_frame = last_frame[int(model.body_parentid[b])]
        pending = _pose(model.body_pos[b], model.body_quat[b])
        name = body_name(model, b)
        for j in _body_joints(model, b):
            jtype = _check_joint_type(model, j)
            jpos = np.array(model.jnt_pos[j], dtype=np.float64)
            axis = np.array(model.jnt_axis[j], dtype=np.float64)
            # MuJoCo moves a joint by qpos − qpos0 (qpos0: the joint's ``ref``): a locked joint, held at
            # qpos0, does not move its body; a degree of freedom at q moves it by q − qpos0.
            if j not in dof_joints:
                continue
            ref = float(model.qpos0[model.jnt_qposadr[j]])
            frame_name = f"{name}@{joint_name(model, j)}"
            turn = _z_to(axis)  # the joint frame's z axis is the joint axis
            unref = _joint_motion(jtype, np.array([0.0, 0.0, 1.0]), -ref)
            frame = Frame(
                frame_name,
                link=Link(frame_name, offset=_transform(pending @ _translation(jpos) @ turn @ unref)),
                joint=Joint(
                    joint_name(model, j),
                    joint_type=_SUPPORTED_JOINT_TYPES[jtype],
                    axis=torch.tensor([0.0, 0.0, 1.0], dtype=_DTYPE),
                    dtype=_DTYPE,
                    limits=_joint_range(model, j),
                ),
            )
            parent_frame.children = parent_frame.children + [frame]
            parent_frame = frame
            pending = turn.T @ _translation(-jpos)
        if parent_frame is not last_frame[int(model.body_parentid[b])] and np.array_equal(pending, np.eye(4)):
            # The body's last joint sits at the body origin: that joint's frame is the body frame.
            parent_frame.name = name
            parent_frame.link.name = name
            body_frame = parent_frame
        else:
            body_frame = Frame(
                name, link=Link(name, offset=_transform(pending)), joint=Joint(f"{name}_fixed_joint", dtype=_DTYPE)
            )
            parent_frame.children = parent_frame.children + [body_frame]
        last_frame[b] = body_frame

    return pk.Chain(root, dtype=_DTYPE).to(dtype=_DTYPE)


def serial_chain_from_model(
    model: mujoco.MjModel, end_body: int | str, joints: Sequence[int | str] | None = None
) -> pk.SerialChain:
    """A float64 :class:`pytorch_kinematics.SerialChain` from the world body to ``end_body``.

    Only the bodies on that path are built (see :func:`chain_from_model`); the rest of the scene is
    ignored. ``joints`` as in :func:`chain_from_model`.
    """
    end_id = _body_id(model, end_body)
    chain = chain_from_model(model, bodies=body_path(model, end_id), joints=joints)
    return pk.SerialChain(chain, body_name(model, end_id), dtype=_DTYPE).to(dtype=_DTYPE)


def build_chain_from_mjcf(xml: str, assets: dict[str, bytes] | None = None) -> pk.Chain:
    """Drop-in for ``pytorch_kinematics.build_chain_from_mjcf(xml)``: the chain of all bodies."""
    return chain_from_model(mujoco.MjModel.from_xml_string(xml, assets=assets))


def _body_joints(model: mujoco.MjModel, body_id: int) -> range:
    start = int(model.body_jntadr[body_id])
    return range(start, start + int(model.body_jntnum[body_id])) if start >= 0 else range(0)


def _joint_range(model: mujoco.MjModel, joint_id: int) -> tuple[float, float] | None:
    if not model.jnt_limited[joint_id]:
        return None
    lo, hi = model.jnt_range[joint_id]
    return float(lo), float(hi)


_KINDS = {
    "body": (mujoco.mjtObj.mjOBJ_BODY, "nbody", body_name),
    "joint": (mujoco.mjtObj.mjOBJ_JOINT, "njnt", joint_name),
}


def named_id(model: mujoco.MjModel, kind: str, name: str) -> int:
    """Id of the body or joint (``kind``) going by ``name``: its own name, or the ``body<id>`` /
    ``joint<id>`` of one without a name (:func:`body_name`, :func:`joint_name`); -1 for none."""
    obj, count, name_of = _KINDS[kind]
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        i = next((j for j in range(getattr(model, count)) if name_of(model, j) == name), -1)
    return i


def check_distinct_names(model: mujoco.MjModel, kind: str, ids: Iterable[int]) -> None:
    """``RobotModelError`` when two of the bodies or joints ``ids`` go by one name: MuJoCo's names
    are distinct, but a nameless one's ``body<id>``/``joint<id>`` can be another's own name."""
    _, _, name_of = _KINDS[kind]
    seen: dict[str, int] = {}
    for i in ids:
        name = name_of(model, i)
        if name in seen:
            nameless = i if not getattr(model, kind)(i).name else seen[name]
            raise RobotModelError(f"{kind} {nameless} has no name, and {name!r}, the name it goes by, is another "
                                  f"{kind}'s: give {kind} {nameless} a name in the model")
        seen[name] = i


def _object_id(model: mujoco.MjModel, kind: str, ref: int | str) -> int:
    """Id of the body or joint (``kind``) named (:func:`named_id`) or numbered ``ref``; an unknown one
    lists the names."""
    _, count, name_of = _KINDS[kind]
    count = getattr(model, count)
    if isinstance(ref, str):
        i = named_id(model, kind, ref)
        if i < 0:
            raise RobotModelError(f"no {kind} named {ref!r}; {kind}s: {[name_of(model, j) for j in range(count)]}")
        return i
    i = int(ref)
    if not 0 <= i < count:
        raise RobotModelError(f"{kind} id {i} out of range [0, {count})")
    return i


def _body_id(model: mujoco.MjModel, body: int | str) -> int:
    return _object_id(model, "body", body)


def _joint_id(model: mujoco.MjModel, joint: int | str) -> int:
    return _object_id(model, "joint", joint)
