"""The ``safety`` section of an env config: constraint stacks per phase, and checks against them.

Structure (plain config, the task specs are those of :func:`nullspace_rl.control.build_levels`)::

    safety:
      phases:                           # the first phase is where every episode starts
        C0:
          levels:                       # highest priority first; a level is a list of task specs
            - [{type: joint_limits, ...}]
            - [{type: plane, ...}, ...]
            - [{type: acceleration_command, name: rl_command, ...}]   # the RL task (exactly one)
            - [{type: posture, ...}]
        C1: {levels: [...]}             # more phases (book task)
      switches:                         # optional (book task); each fires at most once per episode
        - from: C0
          to: C1
          condition: {type: points_above, points: [book_corner_0, ...], height: 0.555}

This is the form :func:`nullspace_rl.transforms.make_safe_env` takes: ``stacks = safety["phases"]``
(phase name → ``{levels}``, in order), ``switches = safety["switches"]``, ``dt`` = the env's
``control_timestep``. The null-space stack of a phase is its ``levels``; the baseline stack is the RL
task's level alone (:func:`rl_level_index` finds it). The environments use this section only to draw
the geometry and to refuse a start pose that already violates a constraint of the initial phase.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from nullspace_rl.control import StackSpecError, build_levels
from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.robot import Robot

RL_TASK_TYPE = "acceleration_command"


def phases(safety: Mapping) -> dict[str, list]:
    """``{phase name: levels spec}``."""
    ph = safety.get("phases") if isinstance(safety, Mapping) else None
    if not isinstance(ph, Mapping) or not ph:
        raise EnvConfigError("safety.phases: give at least one phase, e.g. {C0: {levels: [...]}}")
    out = {}
    for name, spec in ph.items():
        if not isinstance(spec, Mapping) or "levels" not in spec:
            raise EnvConfigError(f"safety.phases.{name}: a phase is a mapping {{levels: [...]}}, got {spec!r}")
        out[str(name)] = spec["levels"]
    return out


def initial_phase(safety: Mapping) -> str:
    """The phase every episode starts in: the first of ``safety.phases``."""
    return next(iter(phases(safety)))


def rl_level_index(levels: Sequence, path: str = "levels") -> int:
    """Index of the level holding the RL task (the one ``acceleration_command`` task of the stack)."""
    hits = [
        p for p, level in enumerate(levels)
        for spec in (level or []) if isinstance(spec, Mapping) and spec.get("type") == RL_TASK_TYPE
    ]
    if len(hits) != 1:
        raise EnvConfigError(
            f"{path}: the stack must hold exactly one RL task (type {RL_TASK_TYPE!r}); found {len(hits)}"
        )
    return hits[0]


def check_task_names(safety: Mapping) -> None:
    """``EnvConfigError`` naming both entries of a task name used twice in one phase (a task's name is
    its ``name``, else its ``type``): the monitor, the drawing and the logs know constraints by name."""
    for phase, levels in phases(safety).items():
        seen: dict[str, str] = {}
        for p, level in enumerate(levels or []):
            for i, spec in enumerate(level or []):
                if not isinstance(spec, Mapping):
                    continue  # build_levels names what is wrong with it
                name, where = spec.get("name", spec.get("type")), f"safety.phases.{phase}.levels[{p}][{i}]"
                if name in seen:
                    raise EnvConfigError(f"{where}: a second task named {name!r} in phase {phase!r} (the first is "
                                         f"{seen[name]}); give each task of a phase a name of its own")
                seen[name] = where


def build_phases(robot: Robot, safety: Mapping, dt: float) -> dict[str, list]:
    """Build every phase's tasks (checks every spec); ``{phase: tasks per level}``."""
    out = {}
    for name, levels in phases(safety).items():
        path = f"safety.phases.{name}.levels"
        try:
            out[name] = build_levels(robot, levels, dt, path=path)
        except StackSpecError as exc:
            raise EnvConfigError(str(exc)) from None
        rl_level_index(levels, path)
    return out


def check_switches(robot: Robot, safety: Mapping, built: Mapping) -> None:
    """``safety.switches``: a list of ``{from, to, condition[, name]}`` between two known phases, each
    condition as the phase transform builds it (:func:`nullspace_rl.transforms.build_condition`: its
    type, keys, values and points, also of the conditions nested in an ``of`` list), with the tasks
    of the phase it enters (``built``, :func:`build_phases`)."""
    from nullspace_rl.transforms.phases import build_condition

    switches = safety.get("switches")
    if not switches:
        return
    if isinstance(switches, (str, Mapping)) or not isinstance(switches, Sequence):
        raise EnvConfigError(f"safety.switches: expected a list of {{from, to, condition}}, got {switches!r}")
    names = list(phases(safety))
    for k, switch in enumerate(switches):
        path = f"safety.switches[{k}]"
        if not isinstance(switch, Mapping):
            raise EnvConfigError(f"{path}: a switch is {{from, to, condition}}, got {switch!r}")
        unknown = sorted(set(switch) - {"from", "to", "condition", "name"})
        if unknown:
            raise EnvConfigError(f"unknown config key '{path}.{unknown[0]}'; known keys here: "
                                 "['condition', 'from', 'name', 'to']")
        for key in ("from", "to"):
            if switch.get(key) not in names:
                raise EnvConfigError(f"{path}.{key}: unknown phase {switch.get(key)!r}; phases: {names}")
        if switch["from"] == switch["to"]:
            raise EnvConfigError(f"{path}: from and to are the same phase {switch['to']!r}")
        condition = switch.get("condition")
        if not isinstance(condition, Mapping):
            raise EnvConfigError(f"{path}.condition: expected a mapping with a 'type', got {condition!r}")
        entered = [task for level in built[switch["to"]] for task in level]
        try:
            build_condition(robot, condition, f"{path}.condition", entered)
        except ValueError as exc:  # PhaseSpecError, or a task's own check
            raise EnvConfigError(str(exc)) from None


def check_start_pose(robot: Robot, safety: Mapping, built: Mapping, q, start_key: str = "start_q") -> None:
    """Refuse a start pose (at rest) violating a constraint of the initial phase, at any level: the
    constraint monitor measures every inequality task of the stack, so the episode would end at its
    first step.

    Every inequality task is evaluated with its ``error()`` at ``(q, 0)``; an error ``> 0`` is a violation.
    """
    phase = initial_phase(safety)
    q = torch.as_tensor(q, dtype=torch.float64).reshape(1, -1)
    state = robot.state(q, torch.zeros_like(q))
    for p, level in enumerate(built[phase]):
        for i, task in enumerate(level):
            if task.equality:
                continue
            e = task.error(state)[0]
            if e.numel() and float(e.max()) > 0.0:
                k = int(torch.argmax(e))
                labels = getattr(task, "row_labels", None)
                row = labels[k] if labels and k < len(labels) else f"row {k}"
                raise EnvConfigError(
                    f"{start_key} violates the constraint {task.name!r} (safety.phases.{phase}.levels[{p}][{i}], "
                    f"{row}) by {float(e.max()):.4g} at rest: the episode would start in violation"
                )
