"""Hold the policy's command for several control steps, re-projecting on the fresh state each time.

The policy decides at its own rate (e.g. 10 Hz) while the environment and the hierarchical QP run
at the controller rate (e.g. 100 Hz). :class:`HoldCommand` (placed after the projection, monitor and
phases) makes one environment step of the transformed env ``num_steps`` control steps.

Unlike TorchRL's ``FrameSkipTransform`` — which re-runs the inner inverse transforms on the first
step's tensordict, so a projection would be solved again and again at the stale ``q, q̇`` (and be
fed the already-projected joint command as its input) — every repeat here is a step of the inner
environment whose observations are those of the previous sub-step and whose action is the policy's
original command: the projection always solves at the current joint state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.envs import Compose

from nullspace_rl.transforms._common import (
    EnvStepTransform,
    Setting,
    TransformConfigError,
    key_list,
    key_name,
    require_spec_key,
)
from nullspace_rl.transforms.monitor import ConstraintMonitor
from nullspace_rl.transforms.phases import ConstraintPhases
from nullspace_rl.transforms.projection import NullSpaceProjection

_STASH = "_hold_command_action"
_MISSING = object()
#: What a clone in the repeated env keeps of its own: its place there (TorchRL's container and parent)
#: and nn.Module's registries, whose entries _sync_repeated sets one by one.
_OWN_PLACE = frozenset({"_container", "_parent", "_parameters", "_buffers", "_modules"})

#: The earlier transforms' outputs (by the argument naming them) that HoldCommand aggregates over its
#: sub-steps, and the argument of HoldCommand that lists them; their other outputs are per sub-step.
_AGGREGATED_AS = {"violation_key": "any_keys", "qp_failed_key": "any_keys", "braked_key": "any_keys",
                  "switched_key": "any_keys", "max_error_key": "max_keys", "failed_level_key": "max_keys",
                  "errors_key": "masked_max_keys", "active_key": "masked_max_keys", "penalty_key": "penalty_key"}

REWARD_MODES = ("last", "sum")

#: The entries aggregated by default: the outputs of the projection, monitor and phases under their
#: default keys, each aggregated when the environment has it.
DEFAULT_ANY_KEYS = ("violation", "phase_switched", ("nullspace", "qp_failed"), ("nullspace", "braked"))
DEFAULT_MAX_KEYS = ("max_constraint_error", ("nullspace", "failed_level"))
DEFAULT_MASKED_MAX_KEYS = {"constraint_errors": "constraint_active"}
DEFAULT_PENALTY_KEY = "constraint_penalty"
_OPTIONAL = {
    unravel_key(k)
    for k in (*DEFAULT_ANY_KEYS, *DEFAULT_MAX_KEYS, *DEFAULT_MASKED_MAX_KEYS, *DEFAULT_MASKED_MAX_KEYS.values(),
              DEFAULT_PENALTY_KEY)
}


def _reward_mode(name: str, value) -> str:
    if not isinstance(value, str) or value not in REWARD_MODES:
        raise TransformConfigError(f"{name} must be one of {REWARD_MODES}, got {value!r}")
    return value


class HoldCommand(EnvStepTransform):
    """Repeat each policy action for ``num_steps`` inner steps on fresh observations.

    Args:
        num_steps: inner (controller-rate) steps per policy step, ≥ 1.

    Keyword Args:
        reward: ``"last"`` — the reward of the last executed sub-step (default); ``"sum"`` — the
            sum over the executed sub-steps.
        action_keys: the policy's action entries to hold; default the environment's action keys.
        any_keys: boolean entries OR-ed over the sub-steps (a violation, a phase switch, a QP
            failure or a braking step in any sub-step shows at the policy step).
        max_keys: entries maxed over the sub-steps (the largest constraint error; the deepest QP
            level that failed, -1 for none).
        masked_max_keys: ``{entry: mask entry}``, the entry maxed over the sub-steps in which its
            mask is set, elementwise, and the mask OR-ed; 0 where the mask was never set (each
            constraint's error over the sub-steps in which its phase was active).
        penalty_key: the entry of a penalty already subtracted from each sub-step's reward (the
            constraint monitor's): summed over the sub-steps, and with ``reward="last"`` the
            penalties of the earlier sub-steps are subtracted from the policy step's reward too,
            so that no sub-step's penalty is lost. ``None``: no such entry.

    The entries of the defaults (the outputs of the projection, monitor and phases under their
    default keys: :data:`DEFAULT_ANY_KEYS`, :data:`DEFAULT_MAX_KEYS`, :data:`DEFAULT_MASKED_MAX_KEYS`,
    :data:`DEFAULT_PENALTY_KEY`) are aggregated when the environment has them; any other entry given
    here must be an observation of the environment (``TransformConfigError`` naming it when the specs
    are built). When those transforms write under other keys, pass the keys here: a flag, error or
    penalty of a projection, monitor or phases placed before this transform that it would not
    aggregate is refused when the specs are built (it would be lost from every sub-step but the
    last), and so is ``reward="last"`` after a monitor with ``penalty_key=None``.

    **Order.** HoldCommand repeats the transforms placed before it in the ``Compose``; put it after
    the projection, the monitor and the phases (a transform of this package placed after it raises
    ``TransformConfigError`` when the specs are built). A projection placed after it would be solved
    once per policy step and its joint command reused for every repeat.

    **Attributes of the earlier transforms.** The repeats step TorchRL's ``parent`` env of this
    transform, which TorchRL builds at the first step from shallow clones of the transforms before
    it and keeps. At every policy step, before the repeats, each clone's attributes (and its
    registered parameters, buffers and submodules) are set to those of its original, so a setting
    assigned between steps (e.g. ``monitor.penalty_weight = 0.0`` or ``monitor.terminate = True``)
    holds for every control step of the next policy step.

    The repeats stop early when the episode ends (any done entry), so a violation that terminates
    at a sub-step ends the policy step with ``terminated``. In a batch, elements that are done stop
    (through the ``"_step"`` mask, which the base environment must honour) while the others go on;
    every output entry of an element is that of its last executed sub-step. Elements a partial step
    leaves alone (``False`` in the step's own ``"_step"`` entry) are not stepped by the repeats either.
    """

    #: inner steps per policy step, an integer ≥ 1 (checked at every assignment).
    num_steps = Setting(lambda _h, name, v: _num_steps(name, v))
    #: one of :data:`REWARD_MODES` (checked at every assignment).
    reward = Setting(lambda _h, name, v: _reward_mode(name, v))

    def __init__(
        self,
        num_steps: int,
        *,
        reward: str = "last",
        action_keys: Sequence[NestedKey] | None = None,
        any_keys: Sequence[NestedKey] = DEFAULT_ANY_KEYS,
        max_keys: Sequence[NestedKey] = DEFAULT_MAX_KEYS,
        masked_max_keys: Mapping[NestedKey, NestedKey] | None = None,
        penalty_key: NestedKey | None = DEFAULT_PENALTY_KEY,
    ):
        _num_steps("num_steps", num_steps)
        _reward_mode("reward", reward)
        super().__init__()
        self.num_steps = num_steps
        self.reward = reward
        self.action_keys = None if action_keys is None else key_list("action_keys", action_keys)
        self.any_keys = key_list("any_keys", any_keys)
        self.max_keys = key_list("max_keys", max_keys)
        masked = DEFAULT_MASKED_MAX_KEYS if masked_max_keys is None else masked_max_keys
        if not isinstance(masked, Mapping):
            raise TransformConfigError(f"masked_max_keys must map entries to their mask entries, got {masked_max_keys!r}")
        self.masked_max_keys = {unravel_key(k): unravel_key(m) for k, m in masked.items()}
        self.penalty_key = None if penalty_key is None else unravel_key(penalty_key)

    def _actions(self) -> list[NestedKey]:
        if self.action_keys is not None:
            return self.action_keys
        parent = self.parent
        if parent is None:
            raise RuntimeError("HoldCommand must be attached to an environment (TransformedEnv)")
        return list(parent.action_keys)

    def transform_observation_spec(self, observation_spec):
        """``observation_spec`` unchanged, once the order of the transforms, the entries the earlier
        transforms write and the configured entries are checked (``TransformConfigError`` naming the
        transform or the key)."""
        self._check_order()
        parent = self.parent
        if self.action_keys is not None and parent is not None:
            for key in self.action_keys:
                require_spec_key(parent.full_action_spec, key, "action_keys", type(self).__name__, "actions")
        configured = [("any_keys", k) for k in self.any_keys] + [("max_keys", k) for k in self.max_keys]
        configured += [("masked_max_keys", k) for pair in self.masked_max_keys.items() for k in pair]
        if self.penalty_key is not None:
            configured.append(("penalty_key", self.penalty_key))
        for argument, key in configured:
            if key not in _OPTIONAL:
                require_spec_key(observation_spec, key, argument, type(self).__name__, "observations")
        self._check_earlier_outputs()
        return observation_spec

    def _env_transforms(self) -> list:
        """The transforms of this transform's env in order, those of nested ``Compose`` s in their place
        (TorchRL makes the env the container of nested transforms too); [] before it has an env."""
        compose = getattr(self.container, "transform", None)
        return list(_flattened(compose)) if isinstance(compose, Compose) else []

    def _earlier_transforms(self) -> list:
        """The transforms before this one in its env (those its repeats step), in order."""
        transforms = self._env_transforms()
        return transforms[: next((i for i, t in enumerate(transforms) if t is self), 0)]

    def _aggregated(self) -> dict:
        """``{argument: entries}`` this transform aggregates over its sub-steps."""
        return {"any_keys": self.any_keys, "max_keys": self.max_keys,
                "masked_max_keys": list(self.masked_max_keys) + list(self.masked_max_keys.values()),
                "penalty_key": [] if self.penalty_key is None else [self.penalty_key]}

    def _check_earlier_outputs(self) -> None:
        """``TransformConfigError`` when a projection, monitor or phases before this transform writes a
        flag, error or penalty that this one does not aggregate (set under another key than the
        default: its earlier sub-steps' values would be lost silently), or when ``reward="last"``
        meets a monitor without a penalty entry (the earlier sub-steps' penalties could not be added)."""
        aggregated = self._aggregated()
        for t in self._earlier_transforms():
            if not isinstance(t, (ConstraintMonitor, NullSpaceProjection, ConstraintPhases)):
                continue
            if isinstance(t, ConstraintMonitor) and t.penalty_key is None and self.reward == "last":
                raise TransformConfigError(
                    "HoldCommand(reward='last') adds the earlier sub-steps' penalties from the monitor's penalty "
                    "entry, and the ConstraintMonitor has penalty_key=None: give it a penalty_key, or use "
                    "reward='sum'")
            for source, key in t._outputs().items():
                argument = _AGGREGATED_AS.get(source)
                if argument is not None and key not in aggregated[argument]:
                    raise TransformConfigError(
                        f"HoldCommand: {type(t).__name__} writes {key_name(key)} ({source}), which HoldCommand does "
                        f"not aggregate over its sub-steps; pass it in {argument} (now "
                        f"{[key_name(k) for k in aggregated[argument]]})")

    def _check_order(self) -> None:
        """``TransformConfigError`` if a transform of this package follows this one in its ``Compose``
        (nested ones included): it would run once per policy step instead of at every repeat."""
        transforms = self._env_transforms()
        later = next((transforms[i + 1:] for i, t in enumerate(transforms) if t is self), [])
        for t in later:
            if isinstance(t, EnvStepTransform):
                consequence = (f"its joint command would be reused for all {self.num_steps} control steps"
                               if isinstance(t, NullSpaceProjection) else
                               f"it would see only the last of the {self.num_steps} control steps")
                raise TransformConfigError(
                    f"HoldCommand must come after {type(t).__name__} in the Compose: the transforms placed "
                    f"after HoldCommand run once per policy step, not at every repeat ({consequence})"
                )

    def _env_inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Runs before the inner transforms' inverse passes (Compose inverts last to first): keep the
        # policy's own action for the repeats.
        if self.num_steps > 1:
            tensordict.set(_STASH, tensordict.select(*self._actions()).clone())
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.num_steps == 1:
            return next_tensordict
        actions = tensordict.get(_STASH, None)
        if actions is None:
            raise RuntimeError("HoldCommand._step ran without its inverse pass (no held action)")
        del tensordict[_STASH]
        parent = self.parent
        self._sync_repeated(parent)
        reward_keys = list(parent.reward_keys)
        done_keys = list(parent.done_keys)
        state_keys = [k for k in parent.full_state_spec.keys(True, True)]
        batch = next_tensordict.batch_size
        n = batch.numel()

        cur = next_tensordict
        reward_sum = {k: cur.get(k).clone() for k in reward_keys} if self.reward == "sum" else None
        anys = {k: cur.get(k).clone() for k in self.any_keys if cur.get(k, None) is not None}
        maxes = {k: cur.get(k).clone() for k in self.max_keys if cur.get(k, None) is not None}
        masked = {k: (torch.where(cur.get(m), cur.get(k), -torch.inf), cur.get(m).clone())
                  for k, m in self.masked_max_keys.items() if cur.get(k, None) is not None and cur.get(m, None) is not None}
        penalty = None if self.penalty_key is None else cur.get(self.penalty_key, None)
        penalty_sum = None if penalty is None else penalty.clone()
        requested = tensordict.get("_step", None)  # a partial step: the elements the caller steps
        stepped = None if requested is None else requested.reshape(n).to(torch.bool)
        for _ in range(self.num_steps - 1):
            done = torch.zeros(n, dtype=torch.bool, device=cur.device)
            for k in done_keys:
                flag = cur.get(k, None)
                if flag is not None:
                    done |= flag.reshape(n, -1).any(-1)
            active = ~done if stepped is None else stepped & ~done
            if not bool(active.any()):
                break
            partial = not bool(active.all())
            td = cur.clone(recurse=False)  # fresh structure: writes below do not reach `cur`
            for k in reward_keys:
                td.pop(k, None)
            for k in state_keys:
                if td.get(k, None) is None and tensordict.get(k, None) is not None:
                    td.set(k, tensordict.get(k))
            for k, v in actions.items(True, True):
                td.set(k, v)
            if partial:
                td.set("_step", active.reshape(batch))
            nxt = parent._step(td)
            if partial:
                merged = cur.clone(recurse=False)
                mask = active.reshape(batch)
                merged[mask] = nxt[mask]
                nxt_active = nxt
                nxt = merged
            else:
                nxt_active = nxt
            if reward_sum is not None:
                for k in reward_keys:
                    reward_sum[k] = _add_executed(reward_sum[k], nxt_active.get(k), active, batch)
            for k in anys:
                anys[k] = anys[k] | nxt.get(k)
            for k in maxes:
                maxes[k] = torch.maximum(maxes[k], nxt.get(k))
            for k, (best, seen) in masked.items():
                mask = nxt.get(self.masked_max_keys[k])
                masked[k] = (torch.maximum(best, torch.where(mask, nxt.get(k), -torch.inf)), seen | mask)
            if penalty_sum is not None:
                penalty_sum = _add_executed(penalty_sum, nxt_active.get(self.penalty_key), active, batch)
            cur = nxt
        if reward_sum is not None:
            for k, v in reward_sum.items():
                cur.set(k, v)
        elif penalty_sum is not None:
            # "last": the last sub-step's reward carries its own penalty; add the earlier ones'.
            key = self._penalized_reward_key(reward_keys)
            r = cur.get(key)
            earlier = (penalty_sum - cur.get(self.penalty_key)).reshape(r.shape)
            cur.set(key, r - earlier.to(r.dtype))
        if penalty_sum is not None:
            cur.set(self.penalty_key, penalty_sum)
        for k, v in {**anys, **maxes}.items():
            cur.set(k, v)
        for k, (best, seen) in masked.items():
            cur.set(k, torch.where(seen, best, torch.zeros_like(best)))
            cur.set(self.masked_max_keys[k], seen)
        return cur

    def _penalized_reward_key(self, reward_keys: list[NestedKey]) -> NestedKey:
        """The reward the penalty entry is subtracted from: that of the monitor writing it, else the
        env's only reward."""
        for t in self._earlier_transforms():
            if isinstance(t, ConstraintMonitor) and t.penalty_key == self.penalty_key:
                return t.reward_key
        if len(reward_keys) != 1:
            raise TransformConfigError(
                f"HoldCommand(reward='last'): no ConstraintMonitor before it writes {key_name(self.penalty_key)}, and "
                f"the env has the rewards {[key_name(k) for k in reward_keys]}: which one carries the penalty is "
                "unknown; use reward='sum'")
        return reward_keys[0]

    def _sync_repeated(self, parent) -> None:
        """Set every attribute, parameter, buffer and submodule of the clones that ``parent`` steps to
        its original's (the transforms before this one, in the same order), but for the clone's own
        place in ``parent`` (its container and parent env)."""
        originals = self._earlier_transforms()
        clones = list(_flattened(parent.transform))
        if [type(t) for t in clones] != [type(t) for t in originals]:
            raise RuntimeError(
                f"HoldCommand: the env it repeats ({[type(t).__name__ for t in clones]}) does not match the "
                f"transforms before it ({[type(t).__name__ for t in originals]})"
            )
        for original, clone in zip(originals, clones):
            if original is clone:
                continue
            for name, value in original.__dict__.items():
                if name not in _OWN_PLACE and clone.__dict__.get(name, _MISSING) is not value:
                    clone.__dict__[name] = value
            for registry in ("_parameters", "_buffers", "_modules"):
                mine, theirs = original.__dict__[registry], clone.__dict__[registry]
                if mine.keys() != theirs.keys() or any(theirs[k] is not v for k, v in mine.items()):
                    theirs.clear()
                    theirs.update(mine)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_steps={self.num_steps}, reward={self.reward!r})"


def _num_steps(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise TransformConfigError(f"{name} must be an integer ≥ 1, got {value!r}")
    return value


def _add_executed(total: torch.Tensor, value: torch.Tensor, executed: torch.Tensor, batch) -> torch.Tensor:
    """``total + value`` for the elements that executed this sub-step (``executed``: ``(N,)`` bool
    over the flattened ``batch``), ``total`` for the others."""
    live = executed.reshape(*batch, *([1] * (value.ndim - len(batch))))
    return total + torch.where(live, value, torch.zeros_like(value))


def _flattened(compose: Compose):
    """The transforms of ``compose`` in order, those of nested ``Compose`` s in their place."""
    for t in compose:
        if isinstance(t, Compose):
            yield from _flattened(t)
        else:
            yield t
