"""Policies to run on an experiment env: uniformly random commands, or a saved checkpoint."""

from __future__ import annotations

from pathlib import Path

from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import RandomPolicy


def load_policy(spec: str, env) -> TensorDictModuleBase:
    """``"random"``: uniform commands in the env's action bounds; otherwise a checkpoint path
    written by training (see :mod:`nullspace_rl.training.checkpoint`), whose greedy actor is returned."""
    if str(spec) == "random":
        return RandomPolicy(env.action_spec)
    path = Path(str(spec))
    if not path.is_file():
        raise FileNotFoundError(f"policy: no checkpoint file {str(path)!r} (or use policy=random)")
    from nullspace_rl.training.checkpoint import load_actor

    return load_actor(path, env)
