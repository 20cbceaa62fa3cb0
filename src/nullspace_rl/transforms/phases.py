"""Constraint phases: switch the active stack of constraints when a condition on the state holds.

Paper §IV-B and the book task (§V-C): every episode starts in phase 0 (``C0``); a switch
``{from: C0, to: C1, condition: ...}`` fires when, in phase ``C0``, its condition holds on a step's
new state; each switch fires at most once per episode. :class:`ConstraintPhases` writes the active
phase index as an observation, which :class:`~nullspace_rl.transforms.NullSpaceProjection` and
:class:`~nullspace_rl.transforms.ConstraintMonitor` read (``phase_key``).

Conditions are built from config by type (:data:`CONDITION_TYPES`, extendable with
:func:`register_condition`)::

    {type: points_above, points: [...], height: 0.555}            # every point's z > height
    {type: points_above, points: ee, height: 0.3, axis: [1, 0, 0]}  # along another axis
    {type: points_inside_box, points: [...], lower: [x, y, z], upper: [x, y, z]}
    {type: callable, fn: "package.module:function"}               # or fn: a callable
    {type: target_phase_safe, margin: 0.0, tolerance: 0.0}   # the entered phase's constraints hold and stay held
    {type: all, of: [<condition>, ...]}      # every one of them

``target_phase_safe`` (:data:`PHASE_CONDITION_TYPES`) is built from the tasks of the phase the switch
enters, so it needs ``phases`` given as a mapping phase name -> controller.

A condition is called as ``condition(state, tensordict) -> (N,) bool`` with the robot's
:class:`~nullspace_rl.robot.KinematicState` at the new joint state (``N`` the flattened batch) and the
step's output tensordict; a plain callable can be given instead of a spec.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Categorical

from nullspace_rl.control import StackSpecError, resolve_points
from nullspace_rl.control.spec import plain
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import PDTask, Task
from nullspace_rl.transforms._common import (
    EnvStepTransform,
    TransformConfigError,
    check_distinct_outputs,
    check_joint_spec,
    check_new_keys,
    flag_spec,
    joint_index_tensor,
    mask_spec,
    read_joint_state,
    read_phase,
    set_spec,
    stepped_rows,
)

Condition = Callable[[Any, TensorDictBase], torch.Tensor]


class PhaseSpecError(TransformConfigError):
    """A phase or switch specification is invalid; the message names the entry's path."""


def _point_list(robot: Robot | None, spec: Mapping, path: str) -> list:
    if robot is None:
        raise PhaseSpecError(f"{path}.points: resolving points needs the robot; pass robot= to ConstraintPhases")
    if "points" not in spec:
        raise PhaseSpecError(f"{path}.points: missing (a site name, {{link, offset}} or a list of those)")
    try:
        points = resolve_points(robot, spec["points"], f"{path}.points")
    except StackSpecError as exc:
        raise PhaseSpecError(str(exc)) from None
    return points if isinstance(points, list) else [points]


def _vector(spec: Mapping, name: str, path: str, default=None) -> torch.Tensor:
    value = spec.get(name, default)
    if value is None:
        raise PhaseSpecError(f"{path}.{name}: missing (3 numbers)")
    try:
        v = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError):
        raise PhaseSpecError(f"{path}.{name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not bool(torch.isfinite(v).all()):
        raise PhaseSpecError(f"{path}.{name}: expected 3 finite numbers, got {value!r}")
    return v


def _check_keys(spec: Mapping, allowed: set[str], path: str) -> None:
    unknown = sorted(set(spec) - allowed - {"type"})
    if unknown:
        raise PhaseSpecError(f"{path}: unknown keys {unknown} for type {spec.get('type')!r}; accepted: {sorted(allowed)}")


def _number(value) -> float:
    """``value`` as a float if it is a number, else NaN (which every check here refuses): a string
    such as ``"0.555"`` or a flag is not one, though ``float`` would take it."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return float("nan")
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def points_above(robot: Robot | None, spec: Mapping, path: str) -> Condition:
    """All ``points`` strictly above ``height`` along ``axis`` (default ``[0, 0, 1]``): ``axis·p > height``."""
    _check_keys(spec, {"points", "height", "axis"}, path)
    points = _point_list(robot, spec, path)
    if "height" not in spec:
        raise PhaseSpecError(f"{path}.height: missing")
    height = _number(spec["height"])
    if not math.isfinite(height):  # a NaN height would never hold, -inf always
        raise PhaseSpecError(f"{path}.height: expected a finite number, got {spec['height']!r}")
    axis = _vector(spec, "axis", path, default=[0.0, 0.0, 1.0])
    if not float(axis.norm()) > 0:
        raise PhaseSpecError(f"{path}.axis: must be non-zero")
    return PointsAbove(points, axis / axis.norm(), height)


# The built conditions are small classes rather than closures so that a ConstraintPhases (and every
# transform of its Compose, which pickles its container) pickles.
@dataclass(frozen=True, eq=False)
class PointsAbove:
    """``axis·p > height`` for every one of ``points`` (``axis`` a unit vector): built by :func:`points_above`."""

    points: list
    axis: torch.Tensor
    height: float

    def __call__(self, state, tensordict) -> torch.Tensor:
        p = state.points(self.points).position  # (N, K, 3)
        return ((p @ self.axis) > self.height).all(dim=-1)


@dataclass(frozen=True, eq=False)
class PointsInsideBox:
    """``lower ≤ p ≤ upper`` for every one of ``points``: built by :func:`points_inside_box`."""

    points: list
    lower: torch.Tensor
    upper: torch.Tensor

    def __call__(self, state, tensordict) -> torch.Tensor:
        p = state.points(self.points).position
        return ((p >= self.lower) & (p <= self.upper)).all(dim=-1).all(dim=-1)


def points_inside_box(robot: Robot | None, spec: Mapping, path: str) -> Condition:
    """All ``points`` inside the axis-aligned box ``lower ≤ p ≤ upper`` (world frame)."""
    _check_keys(spec, {"points", "lower", "upper"}, path)
    points = _point_list(robot, spec, path)
    lower, upper = _vector(spec, "lower", path), _vector(spec, "upper", path)
    if not bool((lower < upper).all()):
        raise PhaseSpecError(f"{path}: lower {lower.tolist()} must be below upper {upper.tolist()} on every axis")
    return PointsInsideBox(points, lower, upper)


def callable_condition(robot: Robot | None, spec: Mapping, path: str) -> Condition:
    """``fn``: a callable ``(state, tensordict) -> (N,) bool`` or its import path ``"module:name"``."""
    _check_keys(spec, {"fn"}, path)
    fn = spec.get("fn")
    if isinstance(fn, str):
        module, _, name = fn.partition(":")
        try:
            fn = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, ValueError) as exc:
            raise PhaseSpecError(f"{path}.fn: cannot import {spec['fn']!r} ({exc})") from None
    if not callable(fn):
        raise PhaseSpecError(f"{path}.fn: expected a callable or 'module:function', got {spec.get('fn')!r}")
    return fn


def entry_rate(task) -> float:
    """The faster decay rate ``λ`` of the task's error dynamics ``ë = −Kp e − Kd ė``.

    From a state with ``e ≤ 0`` and ``ė + λ e ≤ 0`` those dynamics never take ``e`` above 0 (the slow
    mode's coefficient is then ``≤ 0``); with ``Kd² < 4 Kp`` they oscillate and no such state exists.
    """
    disc = task.kd**2 - 4.0 * task.kp
    if disc < 0:
        raise PhaseSpecError(
            f"task {task.name!r}: kd² < 4 kp (kp={task.kp}, kd={task.kd}) oscillates; entering its phase "
            "safely needs critically damped or overdamped gains"
        )
    return 0.5 * (task.kd + disc**0.5)


def _entry_settings(spec: Mapping, path: str) -> tuple[float, float]:
    """``(margin, tolerance)`` of a ``target_phase_safe`` spec, both ≥ 0."""
    _check_keys(spec, {"margin", "tolerance"}, path)
    values = []
    for name in ("margin", "tolerance"):
        value = _number(spec.get(name, 0.0))
        if not value >= 0:
            raise PhaseSpecError(f"{path}.{name}: expected a number >= 0, got {spec.get(name)!r}")
        values.append(value)
    return values[0], values[1]


def _checked_tasks(tasks: Sequence[Task]) -> list[tuple[Task, float]]:
    """The PD inequality tasks among ``tasks`` with their :func:`entry_rate`."""
    return [(t, entry_rate(t)) for t in tasks if not t.equality and isinstance(t, PDTask)]


def _rows_safe(task: Task, rate: float, state, margin: float, tolerance: float):
    """Per row of ``task`` at ``state``: ``(safe (N, m) bool, e (N, m), ė (N, m))``."""
    k = task.kinematics(state)
    error = k.error - tolerance
    return (error <= -margin) & (k.rate + rate * error <= 0), k.error, k.rate


def target_phase_safe(tasks: Sequence[Task], spec: Mapping, path: str) -> Condition:
    """Every constraint of the phase being entered holds and stays held under its own dynamics:
    ``e' ≤ −margin`` and ``ė + λ e' ≤ 0`` on every row, with ``e' = e − tolerance`` (``λ`` from
    :func:`entry_rate`).

    Entering a phase only where its constraints are satisfied is not enough: a point moving towards a
    wall at speed ``ė`` from distance ``−e`` overshoots it under ``ë ≤ −Kp e − Kd ė`` unless
    ``ė + λ e ≤ 0``. Joint limits, which are not PD tasks, are left out (they hold in every phase).

    ``tolerance`` (default 0) moves every bound out by that much for this check. A constraint that a
    command presses against settles slightly outside its bound (by about the frozen-row band of
    :class:`~nullspace_rl.hqp.HierarchicalQP`, 1e-6 for unit-size rows), so with ``tolerance = 0`` a
    constraint of the entered phase that the current phase already enforces, and that the command
    is pushing against, blocks the switch for good. The check is of the continuous-time dynamics;
    a simulated arm controlled at a finite rate can go further (docs/envs.md, "Entering a constraint
    phase safely", measures it). :func:`unsafe_entry_rows` lists the rows that fail the check at a
    state.
    """
    margin, tolerance = _entry_settings(spec, path)
    checked = _checked_tasks(tasks)
    if not checked:
        raise PhaseSpecError(f"{path}: the target phase has no PD constraint to check")
    return TargetPhaseSafe(checked, margin, tolerance)


@dataclass(frozen=True, eq=False)
class TargetPhaseSafe:
    """Every row of every ``(task, λ)`` of ``checked`` safe to enter: built by :func:`target_phase_safe`."""

    checked: list
    margin: float
    tolerance: float

    def __call__(self, state, tensordict) -> torch.Tensor:
        ok = None
        for task, rate in self.checked:
            row_ok = _rows_safe(task, rate, state, self.margin, self.tolerance)[0].all(dim=-1)
            ok = row_ok if ok is None else ok & row_ok
        return ok


def unsafe_entry_rows(tasks: Sequence[Task], state, spec: Mapping | None = None) -> list[dict]:
    """The rows that keep :func:`target_phase_safe` (with the ``margin`` and ``tolerance`` of
    ``spec``) from holding at the first element of ``state``: ``{"task", "row", "error", "rate"}``
    (``e`` and ``ė`` of the row, the row's label when the task names its rows), largest error first."""
    margin, tolerance = _entry_settings(dict(spec or {}), "spec")
    checked = _checked_tasks(tasks)
    if not checked:
        raise PhaseSpecError("unsafe_entry_rows: the tasks hold no PD constraint to check")
    out = []
    for task, rate in checked:
        safe, error, rate_ = _rows_safe(task, rate, state, margin, tolerance)
        labels = getattr(task, "row_labels", None)
        for i in torch.nonzero(~safe[0]).reshape(-1).tolist():
            out.append({"task": task.name, "row": labels[i] if labels else i,
                        "error": float(error[0, i]), "rate": float(rate_[0, i])})
    return sorted(out, key=lambda r: -r["error"])


#: Condition types built from the target phase's tasks rather than from the robot.
PHASE_CONDITION_TYPES: dict[str, Callable[[Sequence[Task], Mapping, str], Condition]] = {
    "target_phase_safe": target_phase_safe,
}

#: Condition types a switch spec may name, and the builder of each: ``(robot, spec, path) -> condition``.
CONDITION_TYPES: dict[str, Callable[[Robot | None, Mapping, str], Condition]] = {
    "points_above": points_above,
    "points_inside_box": points_inside_box,
    "callable": callable_condition,
}


@dataclass(frozen=True, eq=False)
class AllOf:
    """Every one of ``conditions`` holds (a ``{type: all, of: [...]}`` spec)."""

    conditions: list

    def __call__(self, state, tensordict) -> torch.Tensor:
        ok = self.conditions[0](state, tensordict)
        for c in self.conditions[1:]:
            ok = ok & c(state, tensordict)
        return ok


def register_condition(name: str, builder: Callable[[Robot | None, Mapping, str], Condition]) -> None:
    """Add a condition type: ``builder(robot, spec, path)`` returns ``condition(state, td) -> (N,) bool``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a condition type needs a non-empty name, got {name!r}")
    CONDITION_TYPES[name] = builder


def build_condition(robot: Robot | None, spec: Any, path: str = "condition", target_tasks=None) -> Condition:
    """A condition from its spec (a mapping with ``type``) or a callable given as is; ``target_tasks``
    (the tasks of the phase the switch enters) serve the :data:`PHASE_CONDITION_TYPES`."""
    if callable(spec) and not isinstance(spec, Mapping):
        return spec
    if not isinstance(spec, Mapping):
        raise PhaseSpecError(f"{path}: a condition is a mapping with a 'type' or a callable, got {spec!r}")
    spec = plain(spec)
    kind = spec.get("type")
    if kind == "all":
        _check_keys(spec, {"of"}, path)
        parts = spec.get("of")
        if not isinstance(parts, Sequence) or isinstance(parts, (str, Mapping)) or not parts:
            raise PhaseSpecError(f"{path}.of: a non-empty list of conditions, got {parts!r}")
        return AllOf([build_condition(robot, c, f"{path}.of[{i}]", target_tasks) for i, c in enumerate(parts)])
    if kind in PHASE_CONDITION_TYPES:
        if target_tasks is None:
            raise PhaseSpecError(f"{path}.type: {kind!r} needs the phases' tasks: give ConstraintPhases a mapping "
                                 "phase name -> HierarchicalController")
        return PHASE_CONDITION_TYPES[kind](target_tasks, spec, path)
    if kind not in CONDITION_TYPES:
        known = sorted([*CONDITION_TYPES, *PHASE_CONDITION_TYPES, "all"])
        raise PhaseSpecError(f"{path}.type: unknown condition type {kind!r}; known: {known}")
    return CONDITION_TYPES[kind](robot, spec, path)


@dataclass(frozen=True)
class Switch:
    """Go from phase index ``source`` to ``target`` when ``condition`` holds (once per episode)."""

    source: int
    target: int
    condition: Condition
    name: str


class ConstraintPhases(EnvStepTransform):
    """Track the active constraint phase and switch it when a switch's condition holds.

    Args:
        phases: phase names in index order (phase 0 is where every episode starts), or a mapping
            whose keys are the names (e.g. the same ``phase -> controller`` mapping given to the
            projection, so the indices agree).
        switches: a sequence of ``{from: name, to: name, condition: spec-or-callable}`` mappings
            (``from``/``to`` may also be indices). At each step, for each batch element, the first
            listed switch that leaves the element's current phase, has not fired yet this episode and
            whose condition holds on the new state fires; at most one switch per step.

    Keyword Args:
        robot: the :class:`~nullspace_rl.robot.Robot` that resolves the points of ``points_*``
            conditions and computes the kinematic state given to conditions; required with switches.
        phase_key: observation with the active phase, int64 ``(1,)`` (Categorical spec).
        switched_key: ``(1,)`` bool, True at the step a switch fired.
        fired_key: ``(max(S, 1),)`` bool, which switches have fired this episode (carried in the data so
            the transform keeps no state across steps).
        joint_position_key, joint_velocity_key, joint_indices: where ``q, q̇`` of the new state are read.

    A :class:`Switch` given as is must name phase indices in range. When the specs are built, the
    joint keys must be observations of the environment (with switches) and the output keys must not
    be: ``TransformConfigError`` naming the key.
    """

    def __init__(
        self,
        phases: Sequence[str] | Mapping[str, Any],
        switches: Sequence[Mapping | Switch] = (),
        *,
        robot: Robot | None = None,
        phase_key: NestedKey = "phase",
        switched_key: NestedKey = "phase_switched",
        fired_key: NestedKey = "phase_switches_fired",
        joint_position_key: NestedKey = "joint_position",
        joint_velocity_key: NestedKey = "joint_velocity",
        joint_indices: Sequence[int] | None = None,
    ):
        names = [str(p) for p in (phases.keys() if isinstance(phases, Mapping) else phases)]
        if not names:
            raise PhaseSpecError("phases: give at least one phase name")
        if len(set(names)) != len(names):
            raise PhaseSpecError(f"phases: names must be unique, got {names}")
        self.phase_names = names
        if robot is not None and not isinstance(robot, Robot):
            raise PhaseSpecError(f"robot must be a nullspace_rl.robot.Robot, got {robot!r}")
        self.robot = robot
        phase_tasks = {n: c.tasks for n, c in phases.items() if hasattr(c, "tasks")} if isinstance(phases, Mapping) else {}
        built = []
        for i, s in enumerate(plain(list(switches))):
            path = f"switches[{i}]"
            if isinstance(s, Switch):
                built.append(self._checked_switch(s, path))
                continue
            if not isinstance(s, Mapping):
                raise PhaseSpecError(f"{path}: a switch is {{from, to, condition}}, got {s!r}")
            unknown = sorted(set(s) - {"from", "to", "condition", "name"})
            if unknown or "condition" not in s:
                raise PhaseSpecError(f"{path}: a switch has keys from, to, condition (and name); got {sorted(s)}")
            source = self._phase_index(s.get("from"), f"{path}.from")
            target = self._phase_index(s.get("to"), f"{path}.to")
            if source == target:
                raise PhaseSpecError(f"{path}: from and to are the same phase {names[source]!r}")
            condition = build_condition(robot, s["condition"], f"{path}.condition", phase_tasks.get(names[target]))
            built.append(Switch(source, target, condition, str(s.get("name", f"{names[source]}->{names[target]}"))))
        if built and robot is None:
            raise PhaseSpecError(
                "robot: switch conditions are evaluated on the robot's state; pass robot= to ConstraintPhases"
            )
        self.switches = built
        self.phase_key = unravel_key(phase_key)
        self.switched_key = unravel_key(switched_key)
        self.fired_key = unravel_key(fired_key)
        self.joint_position_key = unravel_key(joint_position_key)
        self.joint_velocity_key = unravel_key(joint_velocity_key)
        self.joint_indices = joint_index_tensor(joint_indices, None if robot is None else robot.dof)
        super().__init__(in_keys=[self.joint_position_key, self.joint_velocity_key],
                         out_keys=check_distinct_outputs(self._outputs(), PhaseSpecError))

    def _outputs(self) -> dict[str, NestedKey]:
        """The entries this transform writes, by the argument that names them."""
        return {"phase_key": self.phase_key, "switched_key": self.switched_key, "fired_key": self.fired_key}

    def _phase_index(self, value: Any, path: str) -> int:
        if isinstance(value, bool):
            raise PhaseSpecError(f"{path}: unknown phase {value!r}; phases: {self.phase_names}")
        if isinstance(value, int):
            if 0 <= value < len(self.phase_names):
                return value
        elif value is not None and str(value) in self.phase_names:
            return self.phase_names.index(str(value))
        raise PhaseSpecError(f"{path}: unknown phase {value!r}; phases: {self.phase_names}")

    def _checked_switch(self, switch: Switch, path: str) -> Switch:
        """``switch`` if its phase indices are in range and distinct and its condition is callable."""
        for field in ("source", "target"):
            value = getattr(switch, field)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < len(self.phase_names):
                last = len(self.phase_names) - 1
                raise PhaseSpecError(f"{path}.{field}: unknown phase index {value!r}; phases 0..{last}: {self.phase_names}")
        if switch.source == switch.target:
            raise PhaseSpecError(f"{path}: source and target are the same phase {self.phase_names[switch.source]!r}")
        if not callable(switch.condition):
            raise PhaseSpecError(f"{path}.condition: expected a callable, got {switch.condition!r}")
        return switch

    def phase_index(self, name: str) -> int:
        """The index of phase ``name`` (``PhaseSpecError`` naming it if unknown)."""
        return self._phase_index(name, "phase")

    # ------------------------------------------------------------------------------------- specs
    def transform_observation_spec(self, observation_spec):
        if self.switches:
            check_joint_spec(observation_spec, self)
        check_new_keys(observation_spec, self._outputs(), type(self).__name__)
        observation_spec = observation_spec.clone()
        batch = tuple(observation_spec.shape)
        device = observation_spec.device
        set_spec(
            observation_spec,
            self.phase_key,
            Categorical(len(self.phase_names), shape=(*batch, 1), dtype=torch.int64, device=device),
        )
        set_spec(observation_spec, self.switched_key, flag_spec((*batch, 1), device))
        set_spec(observation_spec, self.fired_key, mask_spec((*batch, max(len(self.switches), 1)), device))
        return observation_spec

    # ------------------------------------------------------------------------------------- passes
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch = next_tensordict.batch_size
        n = batch.numel()
        s = max(len(self.switches), 1)
        phase = read_phase(tensordict, self.phase_key, len(self.phase_names))
        fired = tensordict.get(self.fired_key, None)
        fired = torch.zeros(n, s, dtype=torch.bool) if fired is None else fired.reshape(n, s).clone()
        new_phase = phase.clone()
        switched = torch.zeros(n, dtype=torch.bool)
        stepped = stepped_rows(tensordict, n)  # a partial step: the elements it leaves alone do not switch
        state = None
        for i, sw in enumerate(self.switches):
            eligible = (phase == sw.source) & ~fired[:, i] & ~switched
            if stepped is not None:
                eligible &= stepped
            if not bool(eligible.any()):
                continue
            if state is None:
                if self.robot is None:
                    raise RuntimeError("ConstraintPhases needs robot= to evaluate switch conditions on the state")
                q, qd = read_joint_state(
                    next_tensordict, self.joint_position_key, self.joint_velocity_key, self.robot.dof, self.joint_indices
                )
                state = self.robot.state(q, qd)
            with torch.no_grad():
                holds = torch.as_tensor(sw.condition(state, next_tensordict))
            if holds.dtype != torch.bool or holds.numel() != n:
                raise ValueError(
                    f"condition of switch {sw.name!r} must return one bool per batch element ({n}), "
                    f"got dtype {holds.dtype} and shape {tuple(holds.shape)}"
                )
            fire = eligible & holds.reshape(n).to(eligible.device)
            new_phase[fire] = sw.target
            fired[fire, i] = True
            switched |= fire
        next_tensordict.set(self.phase_key, new_phase.reshape(*batch, 1))
        next_tensordict.set(self.switched_key, switched.reshape(*batch, 1))
        next_tensordict.set(self.fired_key, fired.reshape(*batch, s))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        s = max(len(self.switches), 1)
        out = TensorDict(
            {
                self.phase_key: torch.zeros(*batch, 1, dtype=torch.int64),
                self.switched_key: torch.zeros(*batch, 1, dtype=torch.bool),
                self.fired_key: torch.zeros(*batch, s, dtype=torch.bool),
            },
            batch_size=batch,
        )
        tensordict_reset.update(out.to(tensordict_reset.device) if tensordict_reset.device else out)
        return tensordict_reset

    def __repr__(self) -> str:
        switches = [f"{self.phase_names[s.source]}->{self.phase_names[s.target]}" for s in self.switches]
        return f"{type(self).__name__}(phases={self.phase_names}, switches={switches}, phase_key={self.phase_key})"
