"""An experiment's environment from configuration: a task env, the safety layer, the policy's view.

:func:`make_experiment_env` composes, from the Hydra groups ``env`` (a ``conf/env/*.yaml``) and
``safety`` (``conf/safety/*.yaml``):

1. the dm_control task (:func:`nullspace_rl.envs.make_env`), stepping at the controller rate;
2. the safety layer (:func:`nullspace_rl.transforms.make_safe_env`): null-space projection or the
   baseline, the constraint monitor, the constraint phases, and the command hold that makes one
   policy step out of ``control_rate / policy_rate`` controller steps;
3. ``StepCounter`` (at most ``max_policy_steps`` policy steps: truncation), the policy's
   observation ``observation`` (the env's float observations concatenated in the alphabetical order
   of their keys, ``CatTensors``' default: ``goal_error`` or ``corner_error`` before
   ``joint_position`` and ``joint_velocity``; float32) and
   ``DoubleToFloat`` for the action.

With ``num_envs > 1`` the task envs are an :class:`~nullspace_rl.envs.ArmEnvBatch` of that many
copies (stepped one after another, one tensordict per batch step) under one safety layer: every
controller step solves the QPs of the whole batch in one call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import CatTensors, DoubleToFloat, StepCounter, TransformedEnv

from nullspace_rl.control import QP_SETTINGS
from nullspace_rl.envs import ArmEnvBatch, make_env
from nullspace_rl.hqp import SOLVERS
from nullspace_rl.transforms import SAFETY_MODES, make_safe_env

#: The observation the policies read.
OBSERVATION_KEY = "observation"


class ExperimentConfigError(ValueError):
    """An experiment-level setting (rates, episode length, safety mode) is invalid."""


#: The settings of a ``safety`` group (``conf/safety/*.yaml``), all required.
SAFETY_KEYS = ("mode", "threshold", "penalty_weight", "terminate", "regularization", "qp_solver", "qp", "command_bound")


def check_safety_keys(safety_cfg: Mapping) -> None:
    """``ExperimentConfigError`` naming the ``safety`` settings missing from ``safety_cfg`` or unknown
    to it (a mistyped key would otherwise be ignored), a ``mode`` or ``qp_solver`` that is not one
    of its choices, or a ``qp`` that is not a mapping of :data:`~nullspace_rl.control.QP_SETTINGS`
    (the other settings are checked under their own names where they are used)."""
    keys = set(safety_cfg)
    missing = [k for k in SAFETY_KEYS if k not in keys]
    unknown = sorted(keys - set(SAFETY_KEYS))
    if missing or unknown:
        raise ExperimentConfigError(
            "safety: " + "; ".join(([f"missing {missing}"] if missing else []) + ([f"unknown {unknown}"] if unknown else []))
            + f" (its settings are {list(SAFETY_KEYS)})"
        )
    for key, choices in (("mode", SAFETY_MODES), ("qp_solver", SOLVERS)):
        if safety_cfg[key] not in choices:
            raise ExperimentConfigError(f"safety.{key} must be one of {list(choices)}, got {safety_cfg[key]!r}")
    qp = safety_cfg["qp"]
    if not isinstance(qp, Mapping):
        raise ExperimentConfigError(f"safety.qp must be a mapping of the hierarchical QP's settings, got {qp!r}")
    unknown = sorted((k for k in qp if k not in QP_SETTINGS), key=str)
    if unknown:
        raise ExperimentConfigError(f"safety.qp: unknown {unknown}; known: {list(QP_SETTINGS)}")


def _plain(value):
    """A config node as plain Python values (the controllers keep them, and are pickled with them)."""
    return OmegaConf.to_container(value, resolve=True) if isinstance(value, DictConfig) else value


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ExperimentConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def policy_steps_per_decision(control_timestep: float, policy_rate_hz: float) -> int:
    """Controller steps per policy decision; the controller period must divide the policy period."""
    if (isinstance(policy_rate_hz, bool) or not isinstance(policy_rate_hz, (int, float, np.integer, np.floating))
            or not math.isfinite(policy_rate_hz) or policy_rate_hz <= 0):
        raise ExperimentConfigError(f"policy_rate_hz must be a finite positive number, got {policy_rate_hz!r}")
    ratio = 1.0 / (policy_rate_hz * control_timestep)
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-6:
        raise ExperimentConfigError(
            f"policy_rate_hz={policy_rate_hz} needs a whole number of controller steps of "
            f"env.control_timestep={control_timestep} s per decision (got {ratio:.4g})"
        )
    return steps


def policy_observation_keys(base_env) -> list[str]:
    """The base env's floating-point observation keys, in spec order (flags such as
    ``physics_error`` are left out); the policy's ``observation`` concatenates them sorted by key."""
    spec = base_env.observation_spec
    return [k for k in spec.keys(True, True) if spec[k].dtype.is_floating_point]


def make_experiment_env(env_cfg: Mapping, safety_cfg: Mapping, *, policy_rate_hz: float, max_policy_steps: int,
                        hold_reward: str = "last", num_envs: int = 1) -> TransformedEnv:
    """The env an agent trains and is evaluated on (see the module docstring); batch size
    ``[num_envs]`` when ``num_envs > 1``, else ``[]``. ``policy_rate_hz``, ``max_policy_steps`` and
    ``hold_reward`` (the :class:`~nullspace_rl.transforms.HoldCommand` reward mode) are an episode's
    settings (``conf/episode/``)."""
    max_policy_steps = _positive_int("max_policy_steps", max_policy_steps)
    num_envs = _positive_int("num_envs", num_envs)
    check_safety_keys(safety_cfg)
    task = make_env(cfg=env_cfg)
    base = task if num_envs == 1 else ArmEnvBatch([task, *(make_env(cfg=env_cfg) for _ in range(num_envs - 1))])
    dt = float(task.config["control_timestep"])
    safety = task.safety_config
    env = make_safe_env(
        base,
        task.robot,
        safety["phases"],
        switches=safety.get("switches", ()) or (),
        safety=safety_cfg["mode"],
        dt=dt,
        policy_steps=policy_steps_per_decision(dt, policy_rate_hz),
        threshold=safety_cfg["threshold"],
        penalty_weight=safety_cfg["penalty_weight"],
        terminate=safety_cfg["terminate"],
        regularization=safety_cfg["regularization"],
        qp_solver=safety_cfg["qp_solver"],
        qp_settings=_plain(safety_cfg["qp"]),
        command_bound=safety_cfg["command_bound"],
        hold_reward=hold_reward,
    )
    env.append_transform(StepCounter(max_steps=max_policy_steps))
    obs_keys = policy_observation_keys(task)
    env.append_transform(CatTensors(in_keys=obs_keys, out_key=OBSERVATION_KEY, del_keys=False))
    env.append_transform(DoubleToFloat(in_keys=[OBSERVATION_KEY], in_keys_inv=["action"]))
    return env
