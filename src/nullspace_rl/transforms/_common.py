"""Helpers shared by the transforms: key handling, reading joint states and phases, spec shortcuts."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Binary, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from nullspace_rl.tasks.base import Checked


class EnvStepTransform(Transform):
    """Base of the transforms that act only inside an env's ``step``/``reset`` (``_step``, ``_reset``,
    ``_env_inv_call``): outside an env — on recorded data in a replay buffer (its ``extend`` and
    ``sample``) or a module chain — they are identities, since the data already hold what they wrote."""

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # ReplayBuffer.extend inverts recorded data too, which already hold what the step wrote.
        return self._env_inv_call(tensordict) if _env_of(self) is not None else tensordict

    def _env_inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The inverse pass of an env's step (the input on its way to the base env)."""
        return tensordict


def _env_of(transform: Transform):
    """The env holding ``transform`` (through its ``Compose`` chain), ``None`` outside an env."""
    try:
        return transform.container
    except (AttributeError, ValueError):  # never attached; attached to a Compose outside an env
        return None


class TransformConfigError(ValueError):
    """A transform was constructed with invalid arguments (the message names the argument)."""


class MissingEntryError(KeyError):
    """An entry a transform reads is missing from the tensordict (the message names the key)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Setting(Checked):
    """A transform's setting, checked at every assignment (the constructor's included) by
    ``check(transform, name, value)``, which returns the value stored or raises
    :class:`TransformConfigError` naming the setting: a value assigned between steps is held to the
    constructor's rules. (HoldCommand hands the stored values to TorchRL's clones it steps.)"""

    def __set__(self, obj, value) -> None:
        obj.__dict__[self.slot] = self.check(obj, self.name, value)


def flag(_obj, name: str, value) -> bool:
    """``value`` if it is a ``bool`` (a string such as ``"false"`` would be truthy)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TransformConfigError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def real(name: str, value, *, low: float | None = None, positive: bool = False) -> float:
    """``value`` as a finite float (``≥ low``, or ``> 0`` if ``positive``), else
    :class:`TransformConfigError` naming ``name`` (``True``/``False`` are not numbers here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TransformConfigError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (low is not None and v < low) or (positive and v <= 0):
        bound = " > 0" if positive else (f" ≥ {low:g}" if low is not None else "")
        raise TransformConfigError(f"{name} must be a finite number{bound}, got {value!r}")
    return v


def key_list(name: str, keys) -> list:
    """A sequence of (nested) keys as a list of unravelled keys; a lone string is refused (it would
    be read as its characters)."""
    if isinstance(keys, (str, bytes)) or not isinstance(keys, Sequence):
        raise TransformConfigError(f"{name} must be a list of keys, got {keys!r}")
    return [unravel_key(k) for k in keys]


def key_name(key: NestedKey) -> str:
    """A readable name for a (possibly nested) key, as used in error messages."""
    key = unravel_key(key)
    return repr(key)


def format_key(key: NestedKey, **fields) -> NestedKey:
    """``key`` with ``str.format(**fields)`` applied to its last element."""
    key = unravel_key(key)
    if isinstance(key, str):
        return key.format(**fields)
    return (*key[:-1], key[-1].format(**fields))


def get_entry(td: TensorDictBase, key: NestedKey, what: str) -> torch.Tensor:
    """``td[key]``, or a ``KeyError`` that names the key and what it should hold."""
    value = td.get(key, None)
    if value is None:
        entries = ", ".join(sorted(key_name(k) for k in td.keys(True, True)))
        raise MissingEntryError(f"{what}: the tensordict has no entry {key_name(key)}; entries: {entries}")
    return value


def joint_index_tensor(joint_indices: Sequence[int] | None, dof: int | None) -> torch.Tensor | None:
    """``joint_indices`` as an int64 tensor (``None`` if not given); ``TransformConfigError`` unless
    they are ``dof`` indices ≥ 0 (any number of them when ``dof`` is ``None``)."""
    if joint_indices is None:
        return None
    indices = torch.as_tensor(list(joint_indices), dtype=torch.long)
    if dof is not None and indices.shape != (dof,):
        raise TransformConfigError(f"joint_indices must list the robot's {dof} joints, got {joint_indices!r}")
    if bool((indices < 0).any()):
        raise TransformConfigError(f"joint_indices must be indices ≥ 0, got {joint_indices!r}")
    if indices.unique().numel() != indices.numel():
        raise TransformConfigError(f"joint_indices must name each joint once, got {joint_indices!r}")
    return indices


def require_spec_key(spec: Composite, key: NestedKey, argument: str, owner: str, kind: str) -> None:
    """``TransformConfigError`` naming ``argument`` and ``key`` unless ``key`` is an entry of ``spec``
    (the environment's ``kind`` spec: observations, rewards, done flags)."""
    if key not in spec.keys(True, True):
        entries = ", ".join(sorted(key_name(k) for k in spec.keys(True, True)))
        raise TransformConfigError(
            f"{owner}: {argument} {key_name(key)} is not among the environment's {kind}; {kind}: {entries}"
        )


def check_joint_spec(spec: Composite, transform) -> None:
    """``TransformConfigError`` unless ``transform``'s ``joint_position_key`` and
    ``joint_velocity_key`` are observations in ``spec`` whose last dimension has room for every
    index of its ``joint_indices``."""
    owner, indices = type(transform).__name__, transform.joint_indices
    for argument in ("joint_position_key", "joint_velocity_key"):
        key = getattr(transform, argument)
        require_spec_key(spec, key, argument, owner, "observations")
        shape = spec[key].shape
        if indices is not None and indices.numel() and (not shape or int(indices.max()) >= shape[-1]):
            raise TransformConfigError(
                f"{owner}: joint_indices {indices.tolist()} are out of range for {argument} "
                f"{key_name(key)} of shape {tuple(shape)}"
            )


def check_distinct_outputs(keys: Mapping[str, NestedKey], error: type = TransformConfigError) -> list:
    """The output keys (``argument -> key``) as a list; ``error`` naming them unless they are distinct
    (one entry would overwrite another)."""
    outputs = list(keys.values())
    if len(set(outputs)) != len(outputs):
        raise error(f"output keys must be distinct, got {dict(keys)}")
    return outputs


def check_new_keys(spec: Composite, keys: Mapping[str, NestedKey], owner: str) -> None:
    """``TransformConfigError`` naming the first output key (``argument -> key``) that is already an
    entry of ``spec``: writing it would overwrite the environment's own entry."""
    present = set(spec.keys(True))
    for argument, key in keys.items():
        if key in present:
            raise TransformConfigError(
                f"{owner}: {argument} {key_name(key)} is already an observation of the environment; "
                f"pass another key so that it is not overwritten"
            )


def read_joint_state(
    td: TensorDictBase,
    position_key: NestedKey,
    velocity_key: NestedKey,
    dof: int,
    indices: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``q, q̇`` from ``td`` as float64 ``(N, dof)`` tensors, ``N`` the flattened batch of ``td``.

    ``indices`` (optional) selects the robot's joints from the last dimension of both entries.
    """
    out = []
    for key, name in ((position_key, "joint positions"), (velocity_key, "joint velocities")):
        x = get_entry(td, key, name)
        if indices is not None:
            x = x.index_select(-1, indices.to(x.device))
        expected = (*td.batch_size, dof)
        if tuple(x.shape) != expected:
            raise ValueError(
                f"{key_name(key)} ({name}) must have shape {expected} (batch + the robot's {dof} joints), "
                f"got {tuple(x.shape)}"
            )
        x = x.detach().to(torch.float64).reshape(-1, dof)
        if not bool(torch.isfinite(x).all()):
            raise ValueError(f"{key_name(key)} ({name}) contains NaN or inf")
        out.append(x)
    return out[0], out[1]


def read_phase(td: TensorDictBase, key: NestedKey, num_phases: int, default: int | None = None) -> torch.Tensor:
    """The active phase index of every batch element, ``(N,)`` int64.

    The entry holds an integer index per batch element, shape ``batch`` or ``batch + (1,)``. When it
    is missing, ``default`` is used if given, else ``KeyError``.
    """
    n = td.batch_size.numel()
    value = td.get(key, None)
    if value is None:
        if default is None:
            raise MissingEntryError(
                f"the phase entry {key_name(key)} is missing from the tensordict: step with the tensordict "
                f"env.reset() returned (or the 'next' of the previous step), where ConstraintPhases writes it; "
                f"without ConstraintPhases in the transforms, put it there (one stack: or set phase_key=None)"
            )
        return torch.full((n,), int(default), dtype=torch.int64)
    if value.dtype.is_floating_point or value.dtype == torch.bool or value.numel() != n:
        raise ValueError(
            f"{key_name(key)} (phase) must hold one integer phase index per batch element, "
            f"got dtype {value.dtype} and shape {tuple(value.shape)}"
        )
    phase = value.reshape(n).to(torch.int64)
    bad = (phase < 0) | (phase >= num_phases)
    if bool(bad.any()):
        raise ValueError(
            f"{key_name(key)} (phase) holds unknown phase index {int(phase[bad][0])}; "
            f"known phases are 0..{num_phases - 1}"
        )
    return phase


def by_phase(items: Any, kind: str) -> tuple[list[str], list[Any]]:
    """``(names, values)`` from a mapping ``phase name -> value`` or a single value (one phase)."""
    if isinstance(items, Mapping):
        if not items:
            raise TransformConfigError(f"{kind}: the mapping of phases is empty")
        names = [str(k) for k in items]
        return names, list(items.values())
    return ["default"], [items]


def flag_spec(shape: Sequence[int], device) -> TensorSpec:
    """A boolean entry like ``done``: Categorical with two values, dtype bool."""
    return Categorical(2, shape=torch.Size(shape), dtype=torch.bool, device=device)


def mask_spec(shape: Sequence[int], device) -> TensorSpec:
    """A vector of booleans."""
    return Binary(n=shape[-1], shape=torch.Size(shape), dtype=torch.bool, device=device)


def float_spec(shape: Sequence[int], dtype: torch.dtype, device) -> TensorSpec:
    return Unbounded(shape=torch.Size(shape), dtype=dtype, device=device)


def set_spec(composite: Composite, key: NestedKey, spec: TensorSpec) -> None:
    """``composite[key] = spec``, creating nested Composites (with the composite's batch shape) on the way."""
    key = unravel_key(key)
    if isinstance(key, tuple):
        node = composite
        for part in key[:-1]:
            if part not in node.keys():
                node[part] = Composite(shape=composite.shape, device=composite.device)
            node = node[part]
        node[key[-1]] = spec
    else:
        composite[key] = spec


def stepped_rows(tensordict: TensorDictBase, n_rows: int) -> torch.Tensor | None:
    """``(N,)`` mask of the batch elements the step advances (TorchRL's ``"_step"`` entry of a partial
    step), or ``None`` when it advances all of them."""
    mask = tensordict.get("_step", None)
    if mask is None:
        return None
    mask = mask.reshape(n_rows).to(torch.bool)
    return None if bool(mask.all()) else mask
