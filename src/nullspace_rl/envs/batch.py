"""Several arm environments stepped as one TorchRL env of batch ``[B]``: :class:`ArmEnvBatch`.

TorchRL's ``SerialEnv`` steps each of its envs through that env's own TorchRL step (a tensordict in
and one out per env, each copied into a shared buffer). Here the ``B`` dm_control environments of
:class:`~nullspace_rl.envs.NullspaceDMControlEnv` s are stepped one after another on the rows of the
numpy action, and their observations are written into ``(B, ...)`` arrays that make one tensordict
per step. Each element is its env as it steps alone: the same observations, reward, done flags
and physics-error handling (:meth:`NullspaceDMControlEnv.step_arrays`).

A partial step (TorchRL's ``"_step"`` mask, as ``rollout(break_when_all_done=True)`` writes it) and
a partial reset (``"_reset"``) advance or reset the masked elements only; the others keep the
entries of their last step or reset. The robot, configuration and safety stacks are those of the
first env (all ``B`` must have the same specs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.envs.wrapper import PHYSICS_ERROR_KEY, NullspaceDMControlEnv

_DONE_KEYS = ("done", "terminated", "truncated")


class ArmEnvBatch(EnvBase):
    """``envs`` (``NullspaceDMControlEnv`` s with equal specs, e.g. ``make_env`` called ``B`` times)
    as one env of batch size ``[len(envs)]``."""

    def __init__(self, envs: Sequence[NullspaceDMControlEnv]):
        envs = list(envs)
        if not envs:
            raise EnvConfigError("ArmEnvBatch needs at least one env")
        first = envs[0]
        repeated = sorted({i for i, env in enumerate(envs) for other in envs[:i] if other is env})
        if repeated:  # e.g. [make_env(...)] * B: one physics stepped B times per step
            raise EnvConfigError(f"ArmEnvBatch: envs {repeated} repeat an earlier env object; a batch needs one env "
                                 "per element (call make_env once for each)")
        for i, env in enumerate(envs):
            if not isinstance(env, NullspaceDMControlEnv) or env.batch_size != torch.Size([]):
                raise EnvConfigError(f"ArmEnvBatch: env {i} is {env!r}, not an unbatched NullspaceDMControlEnv")
            if env.wrapper_frame_skip != 1:
                raise EnvConfigError(f"ArmEnvBatch: env {i} has frame_skip={env.wrapper_frame_skip}; the batch steps "
                                     "each env once per step (frame_skip 1)")
            same = env.full_observation_spec == first.full_observation_spec and env.full_action_spec == first.full_action_spec
            if not same:
                raise EnvConfigError(f"ArmEnvBatch: env {i} has other observation or action specs than env 0")
            # the batch reports env 0's configuration (its safety_config included), and a safety layer is built on it
            differing = sorted(k for k in set(env.config) | set(first.config) if env.config.get(k) != first.config.get(k))
            if differing:
                raise EnvConfigError(f"ArmEnvBatch: env {i}'s config differs from env 0's at {', '.join(differing)}; a batch "
                                     "holds envs of one configuration")
        super().__init__(batch_size=torch.Size([len(envs)]), device=first.device)
        self.envs = envs
        self.name, self.config, self.safety_config = first.name, first.config, first.safety_config
        self.robot, self.scene_info = first.robot, first.scene_info
        batch = self.batch_size
        self.full_observation_spec = first.full_observation_spec.expand(batch)
        self.full_action_spec = first.full_action_spec.expand(batch)
        self.full_reward_spec = first.full_reward_spec.expand(batch)
        self.full_done_spec = first.full_done_spec.expand(batch)
        (self._action_key,) = first.action_keys
        (self._reward_key,) = first.reward_keys
        self._observation_keys = [k for k in first.observation_spec.keys() if k != PHYSICS_ERROR_KEY]
        # The latest entries of every element (after its last step or reset), one array per key.
        self._latest = {k: np.zeros(s.shape, dtype=_numpy_dtype(s.dtype))
                        for spec in (self.full_observation_spec, self.full_reward_spec, self.full_done_spec)
                        for k, s in spec.items()}

    @property
    def physics_error_count(self) -> int:
        """Steps of all elements that ended in a physics error so far."""
        return sum(env.physics_error_count for env in self.envs)

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Seed the envs in order, each with the seed the previous one returns (as ``SerialEnv``);
        returns the seed that follows the last env's."""
        for env in self.envs:
            seed = env.set_seed(seed, static_seed=static_seed)
        return seed

    def _set_seed(self, seed: int | None) -> None:
        self.set_seed(seed)

    def _elements(self, mask: torch.Tensor | None) -> list[int]:
        if mask is None:
            return list(range(len(self.envs)))
        return mask.reshape(len(self.envs), -1).any(-1).nonzero().flatten().tolist()

    def _write_observation(self, i: int, observation) -> None:
        for key in self._observation_keys:
            self._latest[key][i] = observation[key]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        for i in self._elements(mask):
            self._write_observation(i, self.envs[i].reset_arrays())
            self._latest[PHYSICS_ERROR_KEY][i] = False
            for k in _DONE_KEYS:
                self._latest[k][i] = False
        keys = [*self.full_observation_spec.keys(), *_DONE_KEYS]
        return TensorDict({k: torch.from_numpy(self._latest[k].copy()) for k in keys}, batch_size=self.batch_size,
                          device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self._action_key).detach().cpu().numpy()
        elements = self._elements(tensordict.get("_step", None))
        finite = np.isfinite(action).reshape(len(self.envs), -1).all(-1)  # one check for the whole batch
        bad = [i for i in elements if not finite[i]]
        if bad:  # refused before any element steps, as an env alone refuses before its step
            raise ValueError(f"action: the joint velocity command must be finite; elements {bad} are not "
                             f"(element {bad[0]}: {action[bad[0]].tolist()})")
        for i in elements:
            observation, reward, terminated, truncated, physics_error = self.envs[i].step_arrays(action[i])
            self._write_observation(i, observation)
            self._latest[self._reward_key][i] = reward
            self._latest["terminated"][i] = terminated
            self._latest["truncated"][i] = truncated
            self._latest["done"][i] = terminated or truncated
            self._latest[PHYSICS_ERROR_KEY][i] = physics_error
        return TensorDict({k: torch.from_numpy(v.copy()) for k, v in self._latest.items()}, batch_size=self.batch_size,
                          device=self.device)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close every env of the batch."""
        for env in self.envs:
            env.close(raise_if_closed=raise_if_closed)
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, batch_size={self.batch_size})"


def _numpy_dtype(dtype: torch.dtype) -> np.dtype:
    return torch.empty((), dtype=dtype).numpy().dtype

