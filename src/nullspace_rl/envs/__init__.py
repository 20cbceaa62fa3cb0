"""The paper's three tasks as dm_control environments, exposed to TorchRL.

>>> from nullspace_rl.envs import make_env
>>> env = make_env("planar_reach")          # or "panda_reach", "panda_book"
>>> td = env.rollout(10)                    # action: joint velocity command (rad/s)

- :func:`make_env` → :class:`NullspaceDMControlEnv` (a torchrl ``DMControlWrapper``); :func:`make_dm_env`
  → :class:`ArmEnvironment`, the dm_control ``control.Environment`` (with ``robot``, ``config``,
  ``scene_info``). Registry: :data:`ENV_NAMES`.
- Every number comes from ``conf/env/<name>.yaml`` (see :mod:`nullspace_rl.envs.config` for how the
  file is found, and for passing a configuration mapping instead). The ``safety`` section holds the
  constraint stacks per phase (:mod:`nullspace_rl.envs.safety`); the envs only draw them and check
  the start pose against them, the transforms consume them (``env.safety_config``).
- The action is the joint velocity command; the null-space projection (policy command → joint
  velocity command) is a transform on top (:mod:`nullspace_rl.transforms`), as are the constraint
  monitor (penalty, violation termination) and the episode length.
- Scene elements are visual only (no contacts): :mod:`nullspace_rl.envs.scene`.
- :class:`ArmEnvBatch`: several such envs stepped as one TorchRL env of batch ``[B]``.
- Tasks, observations and rewards: :mod:`nullspace_rl.envs.tasks`; physics errors and done
  signalling: :mod:`nullspace_rl.envs.wrapper`.
"""

from nullspace_rl.envs.batch import ArmEnvBatch
from nullspace_rl.envs.config import CONF_DIR_ENV, default_conf_dir, env_config_path, load_env_config
from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.envs.factory import ENV_NAMES, ENVS, ArmEnvironment, arm_reach, available_envs, make_dm_env, make_env
from nullspace_rl.envs.ik import IKResult, solve_site_ik
from nullspace_rl.envs.safety import build_phases, initial_phase, phases, rl_level_index
from nullspace_rl.envs.tasks import BookTask, ReachTask, VelocityArmTask
from nullspace_rl.envs.wrapper import PHYSICS_ERROR_KEY, NullspaceDMControlEnv

__all__ = [
    "ArmEnvBatch",
    "ArmEnvironment",
    "CONF_DIR_ENV",
    "ENVS",
    "ENV_NAMES",
    "BookTask",
    "EnvConfigError",
    "IKResult",
    "NullspaceDMControlEnv",
    "PHYSICS_ERROR_KEY",
    "ReachTask",
    "VelocityArmTask",
    "arm_reach",
    "available_envs",
    "build_phases",
    "default_conf_dir",
    "env_config_path",
    "initial_phase",
    "load_env_config",
    "make_dm_env",
    "make_env",
    "phases",
    "rl_level_index",
    "solve_site_ik",
]
