"""TorchRL view of the dm_control environments: :class:`NullspaceDMControlEnv`.

On top of torchrl's :class:`~torchrl.envs.DMControlWrapper`:

- **Physics errors end the episode, not the run.** When MuJoCo reports an unstable or invalid state
  during a step (``dm_control.rl.control.PhysicsError``), the step returns ``done = terminated = True``,
  ``truncated = False`` and ``physics_error = True``; its observation and reward are those of the last
  valid state (the physics is restored to the state after the previous step or reset, so nothing
  non-finite leaves the environment). The event is counted in :attr:`physics_error_count` and logged
  once as a warning; the next reset starts a normal episode.
- ``physics_error`` (bool, shape ``(1,)``) is an entry of the observation spec, False on every other
  step and at reset.
- **Done signalling.** Success is a termination (the task returns discount 0); the environment has no
  time limit, so it never truncates (the episode length is the transforms' job).
- The robot (:attr:`robot`, a :class:`~nullspace_rl.robot.Robot` of the very model simulated) and the
  safety stacks (:attr:`safety_config`) travel with the environment for the transforms to use.
"""

from __future__ import annotations

import logging

import dm_env
import numpy as np
import torch
from dm_control.rl import control
from dm_control.rl.control import PhysicsError
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical
from torchrl.envs import DMControlWrapper

log = logging.getLogger(__name__)

PHYSICS_ERROR_KEY = "physics_error"


class NullspaceDMControlEnv(DMControlWrapper):
    """A :class:`DMControlWrapper` that survives physics errors and carries the robot and safety stacks.

    Build it with :func:`nullspace_rl.envs.make_env` (or wrap :func:`~nullspace_rl.envs.make_dm_env`'s
    environment: ``NullspaceDMControlEnv(make_dm_env("planar_reach"))``). Extra attributes, taken from
    that environment unless given:

    - ``name``: the registry name; ``config``: the full resolved env configuration (``dict``);
    - ``safety_config``: ``config["safety"]`` (phases of constraint stacks, see ``conf/env/*.yaml``);
    - ``robot``: the :class:`~nullspace_rl.robot.Robot` of the simulated model (same kinematics);
    - ``physics``, ``dm_env``: the dm_control physics and environment underneath;
    - ``physics_error_count``: number of steps that ended in a physics error so far.
    """

    #: (state, time, ctrl) after the last successful reset or step.
    _last_valid = None
    physics_error_count = 0

    def __init__(self, env=None, *, name: str | None = None, config: dict | None = None, robot=None,
                 scene_info: dict | None = None, **kwargs):
        super().__init__(env, **kwargs)
        inner = self._control_env()  # an ArmEnvironment (make_dm_env) carries all four
        self.name = name if name is not None else getattr(inner, "name", None)
        self.config = config if config is not None else getattr(inner, "config", {})
        self.safety_config = self.config.get("safety", {})
        self.robot = robot if robot is not None else getattr(inner, "robot", None)
        self.scene_info = dict(scene_info if scene_info is not None else getattr(inner, "scene_info", {}))
        self.physics_error_count = 0

    # ---------------------------------------------------------------------------------------- access
    @property
    def dm_env(self):
        return self._env

    @property
    def physics(self):
        return self._env.physics

    def _control_env(self) -> control.Environment:
        env = self._env
        while not isinstance(env, control.Environment) and hasattr(env, "_env"):
            env = env._env
        return env

    # ----------------------------------------------------------------------------------------- specs
    def _make_specs(self, env) -> None:
        super()._make_specs(env)
        self.observation_spec[PHYSICS_ERROR_KEY] = Categorical(
            n=2, shape=(*self.batch_size, 1), dtype=torch.bool, device=self.device
        )

    def _flag(self, value: bool) -> torch.Tensor:
        return torch.full((*self.batch_size, 1), value, dtype=torch.bool, device=self.device)

    # ---------------------------------------------------------------------------------- reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        out = super()._reset(tensordict, **kwargs)
        out.set(PHYSICS_ERROR_KEY, self._flag(False))
        self._remember_valid_state()
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        try:
            out = super()._step(tensordict)
        except PhysicsError as exc:
            return self._physics_error_step(exc)
        out.set(PHYSICS_ERROR_KEY, self._flag(False))
        self._remember_valid_state()
        return out

    def step_arrays(self, action: np.ndarray) -> tuple[dict, float, bool, bool, bool]:
        """One step of the dm_control env on a numpy action, outside TorchRL: its observation
        (dm_control's dict of arrays), reward, ``terminated``, ``truncated`` and ``physics_error``,
        physics errors handled as in :meth:`step` (:class:`~nullspace_rl.envs.ArmEnvBatch` steps its
        envs so)."""
        try:
            timestep = self._env.step(action)
        except PhysicsError as exc:
            observation, reward = self.recover_from_physics_error(exc)
            return observation, reward, True, False, True
        self._remember_valid_state()
        observation, reward, terminated, truncated, _, _ = self._output_transform(timestep)  # TorchRL's reading
        # A step after the episode's end is dm_control's reset, without a reward: 0, as TorchRL reads it.
        return observation, 0.0 if reward is None else reward, terminated, truncated, False

    def reset_arrays(self) -> dict:
        """Reset the dm_control env outside TorchRL; its first observation (dm_control's dict)."""
        observation = self._env.reset().observation
        self._remember_valid_state()
        return observation

    def _remember_valid_state(self) -> None:
        physics = self._env.physics
        self._last_valid = (
            physics.get_state().copy(),
            float(physics.data.time),
            physics.data.ctrl.copy(),
        )

    def recover_from_physics_error(self, exc: Exception) -> tuple[dict, float]:
        """Count and log ``exc``, restore the state after the last successful step or reset and make
        dm_control's next step a reset; returns the task's observation (dm_control's dict) and its
        reward (0 if not finite) in that state."""
        self.physics_error_count += 1
        log.warning(
            "%s: physics error (%s); the episode ends (terminated, physics_error=True), the last valid state is "
            "returned; %d physics error(s) so far",
            self.name, str(exc).strip(), self.physics_error_count,
        )
        physics = self._env.physics
        task = self._env.task
        with physics.suppress_physics_errors():
            if self._last_valid is not None:
                state, time, ctrl = self._last_valid
                physics.set_state(state)
                physics.data.time = time
                physics.data.ctrl[:] = ctrl
            physics.forward()
        # dm_control's Environment would otherwise step on from here: make its next step a reset.
        self._control_env()._reset_next_step = True
        observation = task.get_observation(physics)
        if hasattr(self._env, "_add_pixel_observation"):  # from_pixels: dm_control's pixels.Wrapper
            step = dm_env.TimeStep(dm_env.StepType.LAST, 0.0, 0.0, observation)
            observation = self._env._add_pixel_observation(step).observation
        reward = task.get_reward(physics)
        return observation, reward if np.isfinite(reward) else 0.0

    def _physics_error_step(self, exc: Exception) -> TensorDictBase:
        observation, reward = self.recover_from_physics_error(exc)
        source = self.read_obs(observation)
        source[self.reward_key] = self.read_reward(reward)
        source["done"] = self._flag(True)
        source["terminated"] = self._flag(True)
        source["truncated"] = self._flag(False)
        source[PHYSICS_ERROR_KEY] = self._flag(True)
        out = TensorDict(source, batch_size=self.batch_size)
        if self.device is not None:
            out = out.to(self.device)
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, robot={self.robot!r}, batch_size={self.batch_size})"
