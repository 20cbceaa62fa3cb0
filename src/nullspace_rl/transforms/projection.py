"""The policy acts in the null space of the safety constraints: task-space command → joint command.

:class:`NullSpaceProjection` is an action transform. Its inverse pass (run by ``env.step`` on a
shallow clone of the step's tensordict, so the policy's raw action stays in the collected data)

1. reads the joint state ``q, q̇`` from the step's observations and the policy's task-space command
   ``ë*`` (the action of the stack's :class:`~nullspace_rl.tasks.AccelerationCommand` task);
2. solves the active phase's stack with :class:`~nullspace_rl.control.HierarchicalController`
   (paper eq. 5–7, 9) for ``q̈``;
3. writes the base environment's joint command under the base action key:
   ``q̇ + q̈·dt`` (velocity-controlled joints), ``q̈``, or a user function (e.g. torques).

The step's output (``next``) receives the executed joint command, ``q̈``, each level's slack and the
QP-failure flags, with their specs declared, so they are recorded like any observation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Union

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Bounded, Composite, Unbounded

from nullspace_rl.control import HierarchicalController
from nullspace_rl.transforms._common import (
    EnvStepTransform,
    MissingEntryError,
    Setting,
    TransformConfigError,
    by_phase,
    check_distinct_outputs,
    check_joint_spec,
    check_new_keys,
    flag,
    flag_spec,
    float_spec,
    format_key,
    joint_index_tensor,
    key_name,
    read_joint_state,
    read_phase,
    real,
    set_spec,
    stepped_rows,
)

#: Signature of a custom joint command: ``(qdd, q, qd, tensordict) -> base action``; ``qdd``, ``q``,
#: ``qd`` are float64 ``batch + (n,)``, ``tensordict`` is the step's input (observations at time t).
JointCommandFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, TensorDictBase], torch.Tensor]

JOINT_COMMANDS = ("velocity", "acceleration")

# Private entry of the step's input tensordict carrying the projection's outputs from the inverse
# pass to ``_step`` (both see the same shallow clone); removed in ``_step``.
_STASH = "_nullspace_projection"


class NullSpaceProjection(EnvStepTransform):
    r"""Map the policy's task-space command to a joint command through the hierarchical QP.

    Args:
        controllers: a :class:`~nullspace_rl.control.HierarchicalController`, or a mapping
            ``phase name -> controller`` (one stack per constraint phase; phase ``i`` is the mapping's
            ``i``-th entry). Every stack must hold one ``AccelerationCommand`` task, all of the same
            dimension ``d``, on robots with the same joints.

    Keyword Args:
        dt: control period in seconds used by ``joint_command="velocity"``; default the
            controllers' ``dt``.
        action_key: where the policy writes its command (outward action spec:
            ``Bounded(-command_bound, command_bound, (d,))`` in the base action's dtype).
        base_action_key: the base environment's action (the joint command); default ``action_key``.
        joint_position_key, joint_velocity_key: observations holding ``q`` and ``q̇`` (robot joint
            order, see ``joint_indices``), read at the instant the action is taken.
        joint_indices: optional indices selecting the robot's joints, in the robot's order, from the
            last dimension of both joint observations.
        phase_key: entry holding the active phase index (int64, written by
            :class:`~nullspace_rl.transforms.ConstraintPhases`); required with several phases.
        command_bound: bound of the outward action spec, a number or ``d`` numbers (> 0).
        clip_command: clip the command to ``[-command_bound, command_bound]`` before solving
            (exploration noise may leave the box); a NaN/inf command or one of the wrong shape is
            always a ``ValueError`` naming ``action_key``.
        joint_command: ``"velocity"`` → ``q̇ + q̈·dt``; ``"acceleration"`` → ``q̈``, one value per
            robot joint in the robot's order (that of ``joint_indices``: a base action whose joints
            come in another order needs a callable); or a callable
            ``(qdd, q, qd, tensordict) -> action`` (float64 ``batch + (n,)`` inputs; e.g. torques by
            inverse dynamics), which must return the base action of every batch element (shape
            ``batch`` + the base action's shape), all finite. The result is clipped to the base action
            spec's bounds when it is ``Bounded`` and cast to its dtype.
        joint_command_key, qdd_key, qp_failed_key, failed_level_key, braked_key: output entries
            (written in ``next`` and on reset): the executed base action, ``q̈`` ``(n,)``, whether
            any level's QP failed ``(1,)`` bool, the first failed level ``(1,)`` int64 (−1: none),
            whether level 0 failed and the controller braked ``(1,)`` bool.
        slack_key: output entry of level ``p``'s slacks, ``{level}`` in its last element is replaced
            by ``p``; shape ``(m_p,)`` with ``m_p`` the largest row count of level ``p`` over the
            phases (zero-padded), for every level up to the deepest stack.

    On reset the output entries hold zeros (``failed_level`` −1).

    When the specs are built, the joint keys must be observations of the environment (with room for
    ``joint_indices``) and the output keys must not be: ``TransformConfigError`` naming the key.
    """

    invertible = True

    #: clip the command to the bound before solving (checked at every assignment).
    clip_command = Setting(flag)

    def __init__(
        self,
        controllers: Union[HierarchicalController, Mapping[str, HierarchicalController]],
        *,
        dt: float | None = None,
        action_key: NestedKey = "action",
        base_action_key: NestedKey | None = None,
        joint_position_key: NestedKey = "joint_position",
        joint_velocity_key: NestedKey = "joint_velocity",
        joint_indices: Sequence[int] | None = None,
        phase_key: NestedKey | None = None,
        command_bound: float | Sequence[float] = 1.0,
        clip_command: bool = True,
        joint_command: str | JointCommandFn = "velocity",
        joint_command_key: NestedKey = ("nullspace", "joint_command"),
        qdd_key: NestedKey = ("nullspace", "qdd"),
        slack_key: NestedKey = ("nullspace", "slack_level_{level}"),
        qp_failed_key: NestedKey = ("nullspace", "qp_failed"),
        failed_level_key: NestedKey = ("nullspace", "failed_level"),
        braked_key: NestedKey = ("nullspace", "braked"),
    ):
        names, ctrls = by_phase(controllers, "controllers")
        for name, c in zip(names, ctrls):
            if not isinstance(c, HierarchicalController):
                raise TransformConfigError(f"controllers[{name!r}]: expected a HierarchicalController, got {c!r}")
            if c.command_task is None:
                raise TransformConfigError(
                    f"controllers[{name!r}]: the stack has no acceleration_command task for the policy to command"
                )
        first = ctrls[0]
        for name, c in zip(names, ctrls):
            if c.robot.joint_names != first.robot.joint_names:
                raise TransformConfigError(
                    f"controllers[{name!r}]: joints {c.robot.joint_names} differ from {first.robot.joint_names}"
                )
            if c.command_task.dim != first.command_task.dim:
                raise TransformConfigError(
                    f"controllers[{name!r}]: command dimension {c.command_task.dim} differs from "
                    f"{first.command_task.dim}; every phase must take the same action"
                )
        if len(ctrls) > 1 and phase_key is None:
            raise TransformConfigError(f"phase_key is required with several phases ({names})")
        if dt is None:
            dts = {c.dt for c in ctrls}
            if len(dts) != 1:
                raise TransformConfigError(f"the controllers have different dt {sorted(dts)}; pass dt")
            dt = dts.pop()
        dt = real("dt", dt, positive=True)
        if isinstance(joint_command, str):
            if joint_command not in JOINT_COMMANDS:
                raise TransformConfigError(
                    f"joint_command must be one of {JOINT_COMMANDS} or a callable, got {joint_command!r}"
                )
        elif not callable(joint_command):
            raise TransformConfigError(f"joint_command must be one of {JOINT_COMMANDS} or a callable, got {joint_command!r}")

        d = first.command_task.dim
        bound = torch.as_tensor(command_bound, dtype=torch.float64)
        if bound.ndim == 0:
            bound = bound.expand(d)
        if bound.shape != (d,) or not bool(torch.isfinite(bound).all()) or not bool((bound > 0).all()):
            raise TransformConfigError(
                f"command_bound must be a positive finite number or {d} of them, got {command_bound!r}"
            )

        action_key = unravel_key(action_key)
        base_action_key = action_key if base_action_key is None else unravel_key(base_action_key)
        self.phase_names = names
        self.controllers = ctrls
        self.robot = first.robot
        self.dof = first.robot.dof
        self.command_dim = d
        self._command_bound = bound.clone()
        self.clip_command = clip_command
        self.dt = dt
        self.joint_command = joint_command
        self.action_key = action_key
        self.base_action_key = base_action_key
        self.joint_position_key = unravel_key(joint_position_key)
        self.joint_velocity_key = unravel_key(joint_velocity_key)
        self.joint_indices = joint_index_tensor(joint_indices, self.dof)
        self.phase_key = None if phase_key is None else unravel_key(phase_key)
        # Largest row count of each level over the phases: slacks are zero-padded to it.
        depth = max(len(c.levels) for c in ctrls)
        self.slack_sizes = [
            max(sum(t.dim for t in c.levels[p]) if p < len(c.levels) else 0 for c in ctrls) for p in range(depth)
        ]
        self.joint_command_key = unravel_key(joint_command_key)
        self.qdd_key = unravel_key(qdd_key)
        self.slack_keys = [format_key(slack_key, level=p) for p in range(depth)]
        self.qp_failed_key = unravel_key(qp_failed_key)
        self.failed_level_key = unravel_key(failed_level_key)
        self.braked_key = unravel_key(braked_key)
        super().__init__(
            in_keys=[self.joint_position_key, self.joint_velocity_key],
            out_keys=check_distinct_outputs(self._outputs()),
            in_keys_inv=[base_action_key],
            out_keys_inv=[action_key],
        )

    @property
    def command_bound(self) -> torch.Tensor:
        """``(d,)`` float64: the bound of the outward action spec (and of the clip)."""
        return self._command_bound

    @command_bound.setter
    def command_bound(self, value) -> None:
        raise TransformConfigError(f"command_bound is fixed at construction (the outward action spec is built from "
                                   f"it), got an assignment of {value!r}; make a new NullSpaceProjection for another bound")

    # ------------------------------------------------------------------------------------- specs
    def _outputs(self) -> dict[str, NestedKey]:
        """The entries this transform writes, by the argument that names them."""
        return {"joint_command_key": self.joint_command_key, "qdd_key": self.qdd_key,
                **{f"slack_key (level {p})": k for p, k in enumerate(self.slack_keys)},
                "qp_failed_key": self.qp_failed_key, "failed_level_key": self.failed_level_key,
                "braked_key": self.braked_key}

    def _base_action_spec(self):
        parent = self.parent
        if parent is None:
            raise RuntimeError("NullSpaceProjection must be attached to an environment (TransformedEnv)")
        spec = parent.full_action_spec
        if self.base_action_key not in spec.keys(True, True):
            raise MissingEntryError(
                f"base_action_key {key_name(self.base_action_key)} is not an action of the environment; "
                f"actions: {list(spec.keys(True, True))}"
            )
        return spec[self.base_action_key]

    def _action_shape(self, base, batch_size) -> tuple[int, ...]:
        """The base action's shape for a tensordict of ``batch_size``: the batch, then the action's own
        dimensions (the spec's shape without the environment's batch)."""
        return (*batch_size, *base.shape[len(self.parent.batch_size):])

    def _check_base_spec(self, base) -> None:
        if self.joint_command in JOINT_COMMANDS and tuple(base.shape[len(self.parent.batch_size):]) != (self.dof,):
            raise ValueError(
                f"joint_command={self.joint_command!r} writes one value per robot joint ({self.dof}) to "
                f"{key_name(self.base_action_key)}, whose spec has shape {tuple(base.shape)}; "
                f"pass a callable joint_command to map q̈ to this action"
            )
        if not base.dtype.is_floating_point:
            raise ValueError(f"{key_name(self.base_action_key)} must be a floating-point action, got {base.dtype}")

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        """The env's full action spec with the base action replaced by the policy's command, bounded
        by ``command_bound`` (TorchRL's ``transform_input_spec`` calls it on ``full_action_spec``)."""
        actions = action_spec.clone()
        if self.base_action_key not in actions.keys(True, True):
            raise MissingEntryError(
                f"base_action_key {key_name(self.base_action_key)} is not an action of the environment; "
                f"actions: {list(actions.keys(True, True))}"
            )
        base = actions[self.base_action_key]
        self._check_base_spec(base)
        batch = tuple(base.shape[: len(self.parent.batch_size)])  # the env's batch; the action's own dims follow
        bound = self.command_bound.to(device=base.device, dtype=base.dtype).expand(*batch, self.command_dim)
        command = Bounded(
            low=-bound.clone(), high=bound.clone(), shape=(*batch, self.command_dim),
            dtype=base.dtype, device=base.device,
        )
        if self.action_key != self.base_action_key:
            del actions[self.base_action_key]
        set_spec(actions, self.action_key, command)
        return actions

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        check_joint_spec(observation_spec, self)
        check_new_keys(observation_spec, self._outputs(), type(self).__name__)
        observation_spec = observation_spec.clone()
        base = self._base_action_spec()
        batch = tuple(observation_spec.shape)
        device = observation_spec.device if observation_spec.device is not None else base.device
        dtype = base.dtype
        set_spec(observation_spec, self.joint_command_key, float_spec(base.shape, dtype, device))
        set_spec(observation_spec, self.qdd_key, float_spec((*batch, self.dof), dtype, device))
        for key, m in zip(self.slack_keys, self.slack_sizes):
            set_spec(observation_spec, key, float_spec((*batch, m), dtype, device))
        set_spec(observation_spec, self.qp_failed_key, flag_spec((*batch, 1), device))
        set_spec(observation_spec, self.braked_key, flag_spec((*batch, 1), device))
        set_spec(observation_spec, self.failed_level_key, Unbounded(shape=(*batch, 1), dtype=torch.int64, device=device))
        return observation_spec

    # ------------------------------------------------------------------------------------- passes
    def _read_command(self, tensordict: TensorDictBase) -> torch.Tensor:
        name = key_name(self.action_key)
        cmd = tensordict.get(self.action_key, None)
        if cmd is None:
            raise MissingEntryError(f"{name}: the policy's task-space command is missing from the tensordict")
        expected = (*tensordict.batch_size, self.command_dim)
        if tuple(cmd.shape) != expected:
            raise ValueError(
                f"{name} (the policy's task-space command) must have shape {expected}, got {tuple(cmd.shape)}"
            )
        if not cmd.dtype.is_floating_point:
            raise ValueError(f"{name} (the policy's task-space command) must be floating point, got {cmd.dtype}")
        cmd = cmd.detach().to(torch.float64).reshape(-1, self.command_dim)
        if not bool(torch.isfinite(cmd).all()):
            raise ValueError(f"{name} (the policy's task-space command) contains NaN or inf: {cmd.tolist()}")
        if self.clip_command:
            bound = self.command_bound.to(cmd.device)
            cmd = torch.maximum(torch.minimum(cmd, bound), -bound)
        return cmd

    def project(self, tensordict: TensorDictBase) -> TensorDict:
        """Solve the stack for the step's input ``tensordict``; returns the output entries and the
        base action as a TensorDict with the tensordict's batch size (keys as configured).

        Batch elements that a partial step leaves alone (``False`` in TorchRL's ``"_step"`` mask) are
        not solved: their ``q̈`` and slacks are 0, no failure is flagged, and their joint command is
        that of ``q̈ = 0`` (the base env does not execute it)."""
        batch = tensordict.batch_size
        command = self._read_command(tensordict)
        q, qd = read_joint_state(tensordict, self.joint_position_key, self.joint_velocity_key, self.dof, self.joint_indices)
        n_rows = q.shape[0]
        if self.phase_key is None:
            phase = torch.zeros(n_rows, dtype=torch.int64)
        else:
            phase = read_phase(tensordict, self.phase_key, len(self.controllers))
        qdd = torch.zeros(n_rows, self.dof, dtype=torch.float64)
        slacks = [torch.zeros(n_rows, m, dtype=torch.float64) for m in self.slack_sizes]
        failed_level = torch.full((n_rows,), -1, dtype=torch.int64)
        braked = torch.zeros(n_rows, dtype=torch.bool)
        stepped = stepped_rows(tensordict, n_rows)
        with torch.no_grad():
            for p in torch.unique(phase if stepped is None else phase[stepped]).tolist():
                if stepped is None:
                    rows = None if len(self.controllers) == 1 else (phase == p).nonzero().squeeze(-1)
                else:
                    rows = ((phase == p) & stepped).nonzero().squeeze(-1)
                pick = (lambda x: x) if rows is None else (lambda x: x.index_select(0, rows))
                out = self.controllers[p].solve(pick(q), pick(qd), pick(command))
                sel = slice(None) if rows is None else rows
                qdd[sel] = out.qdd.to(torch.float64)
                for level, w in enumerate(out.slacks):
                    if w.shape[-1] > self.slack_sizes[level]:
                        raise RuntimeError(
                            f"level {level} of phase {self.phase_names[p]!r} returned {w.shape[-1]} slacks, "
                            f"more than its tasks' {self.slack_sizes[level]} rows"
                        )
                    slacks[level][sel, : w.shape[-1]] = w.to(torch.float64)
                failed_level[sel] = out.failed_level
                braked[sel] = out.braked
            action = self._joint_command(qdd, q, qd, tensordict)
        base_dtype = action.dtype
        out = TensorDict(batch_size=batch, device=tensordict.device)
        out.set(self.base_action_key, action)
        out.set(self.joint_command_key, action.clone())
        out.set(self.qdd_key, qdd.reshape(*batch, self.dof).to(base_dtype))
        for key, w in zip(self.slack_keys, slacks):
            out.set(key, w.reshape(*batch, w.shape[-1]).to(base_dtype))
        out.set(self.qp_failed_key, (failed_level >= 0).reshape(*batch, 1))
        out.set(self.failed_level_key, failed_level.reshape(*batch, 1))
        out.set(self.braked_key, braked.reshape(*batch, 1))
        return out

    def _joint_command(self, qdd, q, qd, tensordict) -> torch.Tensor:
        """The base action of ``q̈`` (solved at ``q, q̇``), ``batch`` + the base action's shape, in the
        base action's dtype and bounds."""
        base = self._base_action_spec()
        batch = tuple(tensordict.batch_size)
        expected = self._action_shape(base, batch)
        if self.joint_command == "velocity":  # (N, n): the base action is (n,) per element (_check_base_spec)
            action = (qd + qdd * self.dt).reshape(expected)
        elif self.joint_command == "acceleration":
            action = qdd.reshape(expected)
        else:
            shape = (*batch, self.dof)
            action = self.joint_command(qdd.reshape(shape), q.reshape(shape), qd.reshape(shape), tensordict)
            action = torch.as_tensor(action)
            if tuple(action.shape) != expected:
                raise ValueError(
                    f"the joint command for {key_name(self.base_action_key)} must have shape {expected} "
                    f"(batch + the base action's shape), got {tuple(action.shape)}"
                )
        action = action.to(device=base.device, dtype=base.dtype)
        if not bool(torch.isfinite(action).all()):
            raise ValueError(f"the joint command for {key_name(self.base_action_key)} contains NaN or inf")
        if isinstance(base, Bounded):
            action = torch.maximum(torch.minimum(action, base.space.high), base.space.low)
        return action

    def _env_inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.project(tensordict)
        tensordict.set(self.base_action_key, out.get(self.base_action_key))
        tensordict.set(_STASH, out.exclude(self.base_action_key))
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        out = tensordict.get(_STASH, None)
        if out is None:
            raise RuntimeError("NullSpaceProjection._step ran without its inverse pass (no projection output)")
        del tensordict[_STASH]
        next_tensordict.update(out)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        base = self._base_action_spec()
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device
        dtype = base.dtype
        zeros = TensorDict(batch_size=batch, device=device)
        zeros.set(self.joint_command_key, torch.zeros(self._action_shape(base, batch), dtype=dtype, device=device))
        zeros.set(self.qdd_key, torch.zeros(*batch, self.dof, dtype=dtype, device=device))
        for key, m in zip(self.slack_keys, self.slack_sizes):
            zeros.set(key, torch.zeros(*batch, m, dtype=dtype, device=device))
        zeros.set(self.qp_failed_key, torch.zeros(*batch, 1, dtype=torch.bool, device=device))
        zeros.set(self.failed_level_key, torch.full((*batch, 1), -1, dtype=torch.int64, device=device))
        zeros.set(self.braked_key, torch.zeros(*batch, 1, dtype=torch.bool, device=device))
        tensordict_reset.update(zeros)
        return tensordict_reset


    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(phases={self.phase_names}, command_dim={self.command_dim}, "
            f"action_key={self.action_key}, base_action_key={self.base_action_key}, "
            f"joint_command={self.joint_command if isinstance(self.joint_command, str) else 'callable'}, dt={self.dt})"
        )
