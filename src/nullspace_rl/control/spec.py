"""Build stacks of tasks from plain configuration (dicts and lists, e.g. a Hydra config).

A stack is a list of priority levels, highest first; a level is a list of task specs; a task spec is
a mapping with a ``type`` (one of :data:`TASK_TYPES`) and that task's constructor arguments.
Points are given as a site name (``"ee"``), as ``{link: ..., offset: [x, y, z]}``, or as a list of
those. Example (the 3-DOF arm's workspace plane ``y ≥ −0.6``)::

    {type: plane, name: back, points: ee, normal: [0, 1, 0], offset: -0.6, kp: 1.0, kd: 2.0}

Errors name the offending entry by its path, e.g. ``levels[1][2].normal``.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any, Callable

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from nullspace_rl.robot import PointRef, Robot
from nullspace_rl.tasks import (
    AccelerationCommand,
    AxisAlignment,
    BoxConstraint,
    CylinderConstraint,
    JointLimits,
    PlaneConstraint,
    PointTarget,
    Posture,
    SelfCollisionConstraint,
    SphereConstraint,
    Task,
    spheres_along,
)


class StackSpecError(ValueError):
    """A stack or task specification is invalid; the message names the entry's path."""


def resolve_points(robot: Robot, spec: Any, path: str) -> PointRef | list[PointRef]:
    """A point spec (site name, ``{link, offset}``, or a list of those) as PointRef(s)."""
    if isinstance(spec, str):
        try:
            return robot.site(spec)
        except ValueError as exc:
            raise StackSpecError(f"{path}: {exc}") from None
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"link", "offset"}
        if unknown or "link" not in spec:
            raise StackSpecError(f"{path}: a point is a site name or {{link, offset}}, got keys {sorted(spec)}")
        if spec["link"] not in robot.link_names:
            raise StackSpecError(f"{path}.link: no link {spec['link']!r}; links: {list(robot.link_names)}")
        try:
            offset = torch.as_tensor(spec.get("offset", [0.0, 0.0, 0.0]), dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError):
            offset = None
        if offset is None or offset.shape != (3,) or not bool(torch.isfinite(offset).all()):
            raise StackSpecError(f"{path}.offset: expected 3 finite numbers, got {spec.get('offset')!r}")
        return PointRef(str(spec["link"]), offset)
    if isinstance(spec, Sequence) and spec:
        return [resolve_points(robot, s, f"{path}[{i}]") for i, s in enumerate(spec)]
    raise StackSpecError(f"{path}: a point is a site name, {{link, offset}} or a list of those; got {spec!r}")


def _self_collision(robot: Robot, args: dict, path: str, dt: float) -> Task:
    capsules = args.pop("capsules", None)
    if not capsules:
        raise StackSpecError(f"{path}.capsules: give at least one {{link, start, end, radius, spacing}}")
    if "point" not in args:
        raise StackSpecError(f"{path}.point: give the point kept outside the capsules (a site name or {{link, offset}})")
    spheres = []
    for i, c in enumerate(capsules):
        where = f"{path}.capsules[{i}]"
        if not isinstance(c, Mapping):
            raise StackSpecError(f"{where}: a capsule is a mapping {{link, start, end, radius, spacing}}, got {c!r}")
        c = dict(c)
        if c.get("link") not in robot.link_names:
            raise StackSpecError(f"{where}.link: no link {c.get('link')!r}; links: {list(robot.link_names)}")
        try:
            spheres += spheres_along(c.pop("link"), c.pop("start"), c.pop("end"), c.pop("radius"), c.pop("spacing"))
        except KeyError as exc:
            raise StackSpecError(f"{where}: missing {exc}") from None
        except (ValueError, TypeError) as exc:
            raise StackSpecError(f"{where}: {exc}") from None
        if c:
            raise StackSpecError(f"{where}: unknown keys {sorted(c)}")
    return SelfCollisionConstraint(resolve_points(robot, args.pop("point"), f"{path}.point"), spheres, **args)


def _with_points(cls: type) -> Callable[[Robot, dict, str, float], Task]:
    def build(robot: Robot, args: dict, path: str, dt: float) -> Task:
        for key in ("points", "point"):
            if key in args:
                args[key] = resolve_points(robot, args[key], f"{path}.{key}")
        return cls(**args)

    build.target = cls
    return build


def _joint_limits(robot: Robot, args: dict, path: str, dt: float) -> Task:
    return JointLimits(robot.limits, dt, **args)


def _posture(robot: Robot, args: dict, path: str, dt: float) -> Task:
    nominal = args.get("nominal_q")
    if nominal is not None and not isinstance(nominal, str) and np.ndim(nominal) == 1 and len(nominal) != robot.dof:
        raise StackSpecError(f"{path}.nominal_q: expected {robot.dof} joint positions (the robot's joints), "
                             f"got {len(nominal)}")
    return Posture(**args)


def _axis_alignment(robot: Robot, args: dict, path: str, dt: float) -> Task:
    if args.get("link") not in robot.link_names:
        raise StackSpecError(f"{path}.link: no link {args.get('link')!r}; links: {list(robot.link_names)}")
    return AxisAlignment(**args)


_joint_limits.target = JointLimits
_self_collision.target = SelfCollisionConstraint
_posture.target = Posture
_axis_alignment.target = AxisAlignment

#: Task types a spec may name, and the builder of each.
TASK_TYPES: dict[str, Callable[[Robot, dict, str, float], Task]] = {
    "joint_limits": _joint_limits,
    "plane": _with_points(PlaneConstraint),
    "cylinder": _with_points(CylinderConstraint),
    "box": _with_points(BoxConstraint),
    "sphere": _with_points(SphereConstraint),
    "self_collision": _self_collision,
    "point_target": _with_points(PointTarget),
    "acceleration_command": _with_points(AccelerationCommand),
    "posture": _posture,
    "axis_alignment": _axis_alignment,
}


def build_task(robot: Robot, spec: Mapping, dt: float, path: str = "task") -> Task:
    """One task from its spec (see the module docstring)."""
    if not isinstance(spec, Mapping):
        raise StackSpecError(f"{path}: a task spec is a mapping with a 'type', got {spec!r}")
    args = {str(k): plain(v) for k, v in spec.items()}
    kind = args.pop("type", None)
    if kind not in TASK_TYPES:
        raise StackSpecError(f"{path}.type: unknown task type {kind!r}; known: {sorted(TASK_TYPES)}")
    builder = TASK_TYPES[kind]
    accepted = set(inspect.signature(builder.target.__init__).parameters) - {"self", "limits", "dt"}
    if kind == "self_collision":
        accepted = (accepted - {"spheres"}) | {"capsules"}
    unknown = sorted(set(args) - accepted)
    if unknown:
        raise StackSpecError(f"{path}: unknown keys {unknown} for type {kind!r}; accepted: {sorted(accepted)}")
    args.setdefault("name", kind)
    try:
        return builder(robot, args, path, dt)
    except StackSpecError:
        raise
    except (ValueError, TypeError) as exc:
        raise StackSpecError(f"{path} ({kind} {args.get('name')!r}): {exc}") from None


def build_levels(robot: Robot, levels: Sequence[Sequence[Mapping]], dt: float, path: str = "levels") -> list[list[Task]]:
    """Tasks per priority level from a list of lists of task specs."""
    if isinstance(levels, (str, Mapping)) or not isinstance(levels, Sequence):
        raise StackSpecError(f"{path}: expected a list of levels (lists of task specs), got {levels!r}")
    out = []
    for p, level in enumerate(levels):
        if isinstance(level, (str, Mapping)) or not isinstance(level, Sequence):
            raise StackSpecError(f"{path}[{p}]: a level is a list of task specs, got {level!r}")
        out.append([build_task(robot, spec, dt, f"{path}[{p}][{i}]") for i, spec in enumerate(level)])
    return out


def plain(value: Any) -> Any:
    """OmegaConf containers (also inside a list) as plain Python, so a Hydra config can be passed as is."""
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value
