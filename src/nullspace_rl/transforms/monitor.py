"""Measure the safety constraints on every new state: errors, violation flag, penalty, termination.

:class:`ConstraintMonitor` evaluates the error ``e`` of every constraint (inequality task, safe set
``e ≤ 0``) at the joint state of each step's new observation, i.e. at the simulator's state. A
constraint is violated when ``e > threshold`` (paper: 0.02 m); a violation adds
``−α1 · Σ max(e, 0)`` over the violated constraints to the reward (eq. 10–11) and, with
``terminate=True``, ends the episode as a termination (``done = terminated = True``; truncation is
never touched, so bootstrapping stops).

The null-space agent and the baseline are measured identically: build both monitors from the full
stacks (:meth:`ConstraintMonitor.from_controllers` / :meth:`ConstraintMonitor.from_stacks`), whatever
stack the projection solves.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Union

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import Task, TaskStack
from nullspace_rl.transforms._common import (
    EnvStepTransform,
    Setting,
    TransformConfigError,
    by_phase,
    check_distinct_outputs,
    check_joint_spec,
    check_new_keys,
    flag,
    flag_spec,
    float_spec,
    get_entry,
    joint_index_tensor,
    key_name,
    mask_spec,
    read_joint_state,
    read_phase,
    real,
    require_spec_key,
    set_spec,
    stepped_rows,
)


_DEFAULT_TERMINATED = "terminated"


def monitored_error(task: Task, state) -> torch.Tensor:
    """The task's error rows that describe the state, ``(B, rows)``: :meth:`Task.state_error`
    (joint-limit tasks leave out their rows on ``q̈``, which always read 0)."""
    return task.state_error(state)


class ConstraintMonitor(EnvStepTransform):
    r"""Constraint errors, violation, penalty and termination at every step's new state.

    Args:
        constraints: the constraint tasks, a sequence of :class:`~nullspace_rl.tasks.Task` (one
            phase) or a mapping ``phase name -> tasks`` (phase ``i`` is the ``i``-th entry).
            Equality tasks are ignored (they have no safe set). Constraints are identified by their
            task name: the output order is the union of names over the phases, in order of first
            appearance, and each phase evaluates its own task object.

    Keyword Args:
        robot: the :class:`~nullspace_rl.robot.Robot` the tasks are defined on (required).
        threshold: violation threshold on ``e``, a number or a mapping ``constraint name -> number``
            (names not listed use ``default_threshold``). Units are the tasks' own (m; rad and rad/s
            for joint limits).
        default_threshold: threshold for constraints missing from a ``threshold`` mapping.
        penalty_weight: α1 ≥ 0 of the penalty ``−α1 · Σ max(e, 0)`` over violated constraints.
        terminate: on violation set ``done_key`` and ``terminated_key`` to True.
        joint_position_key, joint_velocity_key, joint_indices: where ``q, q̇`` are read (the new
            observation of each step, and the reset observation), as in
            :class:`~nullspace_rl.transforms.NullSpaceProjection`.
        phase_key: entry with the active phase index. At a step the phase is read from the step's
            input (the phase under which the action was taken and the controller enforced), at reset
            from the reset output if present, else phase 0.
        reward_key, done_key, terminated_key: the environment's entries (``terminated_key`` is set
            when the step's output has it; truncation is never touched). ``reward_key`` must be in
            the environment's reward spec and, with ``terminate=True``, ``done_key`` in its done
            spec, and so must ``terminated_key`` unless it is the default ``"terminated"`` (an env
            whose done flags are nested or named otherwise has none at the root).
        errors_key: ``(C,)`` error per constraint (max over its rows; 0 where inactive).
        active_key: ``(C,)`` bool, True for the constraints of the active phase.
        max_error_key: ``(1,)`` largest error over the active constraints (−inf if there are none).
        violation_key: ``(1,)`` bool, any active constraint's error above its threshold.
        penalty_key: ``(1,)`` the penalty added to the reward (≥ 0, subtracted); ``None`` to omit.

    Float outputs take the dtype of the joint position observation.

    When the specs are built, keys that are not in the environment's specs (the joint state, reward
    and done keys above) or output keys that already are raise ``TransformConfigError`` naming the key.
    """

    #: α1 ≥ 0 of the penalty; assigning checks it as the constructor does.
    penalty_weight = Setting(lambda _m, name, v: real(f"{name} (α1)", v, low=0.0))
    #: whether a violation terminates the episode (a bool).
    terminate = Setting(flag)
    #: ``(C,)`` float64 thresholds, one per constraint, each ≥ 0; a number for all of them, or a mapping
    #: of constraint names to numbers (the others keep theirs), may be assigned.
    thresholds = Setting(lambda m, name, v: _thresholds(name, v, m))
    #: The constructor's name for :attr:`thresholds`: reads and assigns them.
    threshold = property(lambda self: self.thresholds, lambda self, value: setattr(self, "thresholds", value))

    def __init__(
        self,
        constraints: Union[Sequence[Task], Mapping[str, Sequence[Task]]],
        *,
        robot: Robot,
        threshold: float | Mapping[str, float] = 0.02,
        default_threshold: float = 0.02,
        penalty_weight: float = 1.0,
        terminate: bool = True,
        joint_position_key: NestedKey = "joint_position",
        joint_velocity_key: NestedKey = "joint_velocity",
        joint_indices: Sequence[int] | None = None,
        phase_key: NestedKey | None = None,
        reward_key: NestedKey = "reward",
        done_key: NestedKey = "done",
        terminated_key: NestedKey | None = _DEFAULT_TERMINATED,
        errors_key: NestedKey = "constraint_errors",
        active_key: NestedKey = "constraint_active",
        max_error_key: NestedKey = "max_constraint_error",
        violation_key: NestedKey = "violation",
        penalty_key: NestedKey | None = "constraint_penalty",
    ):
        if not isinstance(robot, Robot):
            raise TransformConfigError(f"robot must be a nullspace_rl.robot.Robot, got {robot!r}")
        names, per_phase = by_phase(constraints, "constraints")
        if len(names) > 1 and phase_key is None:
            raise TransformConfigError(f"phase_key is required with several phases ({names})")
        phase_tasks: list[list[Task]] = []
        order: list[str] = []
        for name, tasks in zip(names, per_phase):
            if isinstance(tasks, Task) or not isinstance(tasks, Sequence):
                raise TransformConfigError(f"constraints[{name!r}]: expected a sequence of tasks, got {tasks!r}")
            kept = []
            for t in tasks:
                if not isinstance(t, Task):
                    raise TransformConfigError(f"constraints[{name!r}]: {t!r} is not a Task")
                if t.equality:
                    continue
                if any(k.name == t.name for k in kept):
                    raise TransformConfigError(f"constraints[{name!r}]: two constraints named {t.name!r}")
                kept.append(t)
                if t.name not in order:
                    order.append(t.name)
            phase_tasks.append(kept)
        default = real("default_threshold", default_threshold, low=0.0)

        self.robot = robot
        self.phase_names = names
        self.phase_tasks = phase_tasks
        self.constraint_names = order
        if isinstance(threshold, Mapping):  # the listed constraints' own, over the default
            self.thresholds = default
            self.thresholds = _thresholds("threshold", threshold, self)
        else:
            self.thresholds = real("threshold", threshold, low=0.0)
        self.penalty_weight = penalty_weight
        self.terminate = terminate
        self.joint_position_key = unravel_key(joint_position_key)
        self.joint_velocity_key = unravel_key(joint_velocity_key)
        self.joint_indices = joint_index_tensor(joint_indices, robot.dof)
        self.phase_key = None if phase_key is None else unravel_key(phase_key)
        self.reward_key = unravel_key(reward_key)
        self.done_key = unravel_key(done_key)
        self.terminated_key = None if terminated_key is None else unravel_key(terminated_key)
        self.errors_key = unravel_key(errors_key)
        self.active_key = unravel_key(active_key)
        self.max_error_key = unravel_key(max_error_key)
        self.violation_key = unravel_key(violation_key)
        self.penalty_key = None if penalty_key is None else unravel_key(penalty_key)
        # (phase, column) activity mask and, per phase, the column of each of its tasks.
        self._columns = [[order.index(t.name) for t in tasks] for tasks in phase_tasks]
        active = torch.zeros(len(names), len(order), dtype=torch.bool)
        for p, cols in enumerate(self._columns):
            active[p, cols] = True
        self._active = active
        self._stacks = [TaskStack(tasks) for tasks in phase_tasks]
        self._reductions: list = [None] * len(phase_tasks)  # per phase: (counts, row -> column, has rows)
        self._joint_keys_checked = False  # against the parent env's specs, at the first reset
        super().__init__(in_keys=[self.joint_position_key, self.joint_velocity_key],
                         out_keys=check_distinct_outputs(self._outputs()))

    # ------------------------------------------------------------------------------ constructors
    @classmethod
    def from_controllers(
        cls,
        controllers: Union[HierarchicalController, Mapping[str, HierarchicalController]],
        **kwargs,
    ) -> ConstraintMonitor:
        """Monitor the inequality tasks of each controller's stack (one controller per phase).

        Pass the full stacks even when the projection uses the baseline (RL task alone), so both
        are measured against the same constraints.
        """
        names, ctrls = by_phase(controllers, "controllers")
        for name, c in zip(names, ctrls):
            if not isinstance(c, HierarchicalController):
                raise TransformConfigError(f"controllers[{name!r}]: expected a HierarchicalController, got {c!r}")
        constraints = {n: c.tasks for n, c in zip(names, ctrls)} if isinstance(controllers, Mapping) else ctrls[0].tasks
        kwargs.setdefault("robot", ctrls[0].robot)
        return cls(constraints, **kwargs)

    @classmethod
    def from_stacks(
        cls,
        robot: Robot,
        stacks: Union[Sequence[Sequence[Mapping]], Mapping[str, Sequence[Sequence[Mapping]]]],
        dt: float,
        **kwargs,
    ) -> ConstraintMonitor:
        """Monitor the inequality tasks of stack specs (the ``levels`` of ``conf/stack/*.yaml``),
        one stack or a mapping ``phase name -> stack``."""
        if isinstance(stacks, Mapping) and "levels" not in stacks:
            constraints = {
                name: [t for level in build_levels(robot, _levels(s), dt, f"stacks[{name!r}]") for t in level]
                for name, s in stacks.items()
            }
        else:
            constraints = [t for level in build_levels(robot, _levels(stacks), dt) for t in level]
        return cls(constraints, robot=robot, **kwargs)

    # ------------------------------------------------------------------------------------- specs
    def _float_dtype(self) -> torch.dtype:
        parent = self.parent
        if parent is None:
            return torch.float64
        spec = parent.full_observation_spec
        if self.joint_position_key in spec.keys(True, True):
            dtype = spec[self.joint_position_key].dtype
            if dtype.is_floating_point:
                return dtype
        return torch.float64

    def _outputs(self) -> dict[str, NestedKey]:
        outputs = {"errors_key": self.errors_key, "active_key": self.active_key,
                   "max_error_key": self.max_error_key, "violation_key": self.violation_key}
        if self.penalty_key is not None:
            outputs["penalty_key"] = self.penalty_key
        return outputs

    def transform_observation_spec(self, observation_spec):
        check_joint_spec(observation_spec, self)
        check_new_keys(observation_spec, self._outputs(), type(self).__name__)
        observation_spec = observation_spec.clone()
        batch = tuple(observation_spec.shape)
        device = observation_spec.device
        dtype = self._float_dtype()
        c = len(self.constraint_names)
        set_spec(observation_spec, self.errors_key, float_spec((*batch, c), dtype, device))
        set_spec(observation_spec, self.active_key, mask_spec((*batch, c), device))
        set_spec(observation_spec, self.max_error_key, float_spec((*batch, 1), dtype, device))
        set_spec(observation_spec, self.violation_key, flag_spec((*batch, 1), device))
        if self.penalty_key is not None:
            set_spec(observation_spec, self.penalty_key, float_spec((*batch, 1), dtype, device))
        return observation_spec

    def transform_reward_spec(self, reward_spec):
        require_spec_key(reward_spec, self.reward_key, "reward_key", type(self).__name__, "rewards")
        return reward_spec

    def transform_done_spec(self, done_spec):
        if self.terminate:
            owner = type(self).__name__
            require_spec_key(done_spec, self.done_key, "done_key", owner, "done flags")
            if self.terminated_key not in (None, _DEFAULT_TERMINATED):
                require_spec_key(done_spec, self.terminated_key, "terminated_key", owner, "done flags")
        return done_spec

    # ------------------------------------------------------------------------------ measurement
    def measure(self, tensordict: TensorDictBase, phase: torch.Tensor | None = None) -> TensorDict:
        """Errors, activity, max error, violation and penalty at the joint state held by
        ``tensordict``, for the phase index of each batch element ``phase`` ``(N,)`` (default 0)."""
        if phase is None:
            phase = torch.zeros(tensordict.batch_size.numel(), dtype=torch.int64)
        return self._measure(tensordict, phase)[0]

    def _measure(self, tensordict: TensorDictBase, phase: torch.Tensor) -> tuple[TensorDict, torch.Tensor]:
        batch = tensordict.batch_size
        q, qd = read_joint_state(
            tensordict, self.joint_position_key, self.joint_velocity_key, self.robot.dof, self.joint_indices
        )
        n_rows, c = q.shape[0], len(self.constraint_names)
        errors = torch.zeros(n_rows, c, dtype=torch.float64)
        active = self._active.index_select(0, phase)
        if c:
            with torch.no_grad():
                state = self.robot.state(q, qd)
                phases = torch.unique(phase).tolist() if len(self.phase_names) > 1 else [0]
                for p in phases:
                    e = self._phase_errors(p, state)
                    errors = e if len(phases) == 1 else torch.where((phase == p)[:, None], e, errors)
        errors = torch.where(active, errors, torch.zeros_like(errors))
        violated = active & (errors > self.thresholds)
        if c:
            max_error = torch.where(active, errors, torch.full_like(errors, -torch.inf)).amax(dim=-1)
        else:
            max_error = torch.full((n_rows,), -torch.inf, dtype=torch.float64)
        penalty = self.penalty_weight * torch.where(violated, errors.clamp_min(0.0), torch.zeros_like(errors)).sum(-1)
        dtype = self._float_dtype()
        out = TensorDict(batch_size=batch, device=tensordict.device)
        out.set(self.errors_key, errors.reshape(*batch, c).to(dtype))
        out.set(self.active_key, active.reshape(*batch, c))
        out.set(self.max_error_key, max_error.reshape(*batch, 1).to(dtype))
        out.set(self.violation_key, violated.any(-1).reshape(*batch, 1))
        if self.penalty_key is not None:
            out.set(self.penalty_key, penalty.reshape(*batch, 1).to(dtype))
        return out, penalty

    def _phase_errors(self, p: int, state) -> torch.Tensor:
        """``(N, C)``: each constraint of phase ``p``, the largest of its error rows at ``state``
        (0 for constraints without rows or outside the phase)."""
        n, c = state.q.shape[0], len(self.constraint_names)
        if not self.phase_tasks[p]:
            return torch.zeros(n, c, dtype=torch.float64)
        e, counts = self._stacks[p].state_errors(state)
        reduction = self._reductions[p]
        if reduction is None or reduction[0] != counts:
            column = [col for col, k in zip(self._columns[p], counts) for _ in range(k)]
            has_rows = torch.zeros(c, dtype=torch.bool)
            has_rows[[col for col, k in zip(self._columns[p], counts) if k]] = True
            reduction = self._reductions[p] = (counts, torch.tensor(column, dtype=torch.long), has_rows)
        _, column, has_rows = reduction
        largest = torch.full((n, c), -torch.inf, dtype=torch.float64)
        largest.scatter_reduce_(1, column.expand(n, -1), e.to(torch.float64), "amax")
        return torch.where(has_rows, largest, torch.zeros_like(largest))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # The phase under which the action was taken (the step's input), else the new one.
        if self.phase_key is None:
            phase = torch.zeros(next_tensordict.batch_size.numel(), dtype=torch.int64)
        else:
            source = tensordict if tensordict.get(self.phase_key, None) is not None else next_tensordict
            phase = read_phase(source, self.phase_key, len(self.phase_names))
        out, penalty = self._measure(next_tensordict, phase)
        violation = out.get(self.violation_key)
        stepped = stepped_rows(tensordict, phase.shape[0])
        if stepped is not None:  # a partial step: the elements it leaves alone keep their reward and flags
            penalty = torch.where(stepped, penalty, torch.zeros_like(penalty))
            violation = violation & stepped.reshape(violation.shape)
        reward = get_entry(next_tensordict, self.reward_key, "reward")
        next_tensordict.set(self.reward_key, reward - penalty.reshape(reward.shape).to(reward.dtype))
        if self.terminate:
            done = get_entry(next_tensordict, self.done_key, f"done flag ({key_name(self.done_key)})")
            next_tensordict.set(self.done_key, done | violation.reshape(done.shape))
            terminated = None if self.terminated_key is None else next_tensordict.get(self.terminated_key, None)
            if terminated is not None:  # envs with a "done" entry only have nothing more to set
                next_tensordict.set(self.terminated_key, terminated | violation.reshape(terminated.shape))
        next_tensordict.update(out)
        return next_tensordict

    def clone(self) -> ConstraintMonitor:
        """TorchRL's clone; the clone checks its joint keys again in the env it is put in."""
        copy = super().clone()
        copy._joint_keys_checked = False
        return copy

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not self._joint_keys_checked:  # TorchRL checks the specs after the first reset, which reads the joints
            parent = self.parent
            if parent is not None:
                check_joint_spec(parent.observation_spec, self)
                self._joint_keys_checked = True
        # Episodes start in phase 0 (ConstraintPhases writes it after this transform, or before).
        if self.phase_key is None:
            phase = torch.zeros(tensordict_reset.batch_size.numel(), dtype=torch.int64)
        else:
            phase = read_phase(tensordict_reset, self.phase_key, len(self.phase_names), default=0)
        tensordict_reset.update(self._measure(tensordict_reset, phase)[0])
        return tensordict_reset


    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(constraints={self.constraint_names}, phases={self.phase_names}, "
            f"threshold={self.thresholds.tolist()}, penalty_weight={self.penalty_weight}, terminate={self.terminate})"
        )


def _thresholds(name: str, value, monitor) -> torch.Tensor:
    """``value`` (a number, one number per constraint, or a mapping of some constraints' names to
    numbers, the others keeping ``monitor``'s thresholds) as a ``(count,)`` float64 tensor ≥ 0."""
    constraint_names = monitor.constraint_names
    count = len(constraint_names)
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(constraint_names), key=str)
        if unknown:
            raise TransformConfigError(f"{name}: no constraint named {unknown}; constraints: {list(constraint_names)}")
        t = monitor.thresholds.clone()
        for i, n in enumerate(constraint_names):
            if n in value:
                t[i] = real(f"{name}[{n!r}]", value[n], low=0.0)
        return t
    try:
        t = torch.as_tensor(value, dtype=torch.float64).detach().clone() if not isinstance(value, bool) else None
    except (TypeError, ValueError, RuntimeError):
        t = None
    if t is not None and t.ndim == 0:
        t = t.expand(count).clone()
    if t is None or t.shape != (count,) or not bool(torch.isfinite(t).all()) or bool((t < 0).any()):
        raise TransformConfigError(f"{name} must be a number or {count} numbers (one per constraint), finite and ≥ 0, "
                                   f"got {value!r}")
    return t


def _levels(stack):
    """The levels of a stack spec: ``{levels: [...]}`` (a ``conf/stack`` file) or the list itself."""
    if isinstance(stack, Mapping):
        if "levels" not in stack:
            raise TransformConfigError(f"a stack spec is a list of levels or {{levels: [...]}}, got keys {sorted(stack)}")
        return stack["levels"]
    return stack
