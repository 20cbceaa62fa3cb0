"""Policies to run on an experiment env: uniformly random commands, scripted commands, or a saved
checkpoint.

Scripted commands are reference behaviours to compare a learned policy with:

- ``"constant"``: the same command ``a`` at every step;
- ``"toward_goal"``: ``a = b · (g − p) / ‖g − p‖``, the largest command of the action bound ``b``
  pointing from the end effector ``p`` to the goal ``g`` (read from the env's ``goal_error``
  ``p − g``, so the reaching tasks only).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs.utils import RandomPolicy

from nullspace_rl.settings import vector

SCRIPTED = ("random", "constant", "toward_goal")
GOAL_ERROR_KEY = "goal_error"


class _Constant(torch.nn.Module):
    def __init__(self, command: torch.Tensor):
        super().__init__()
        self.register_buffer("command", command)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.command.expand(*observation.shape[:-1], self.command.shape[-1])


class _TowardGoal(torch.nn.Module):
    def __init__(self, bound: torch.Tensor, dtype: torch.dtype):
        super().__init__()
        self.register_buffer("bound", bound)
        self.dtype = dtype

    def forward(self, goal_error: torch.Tensor) -> torch.Tensor:
        direction = -goal_error / torch.linalg.vector_norm(goal_error, dim=-1, keepdim=True).clamp_min(1e-12)
        return (self.bound * direction).to(self.dtype)


def load_policy(spec: str, env, command: Sequence[float] | None = None) -> TensorDictModuleBase:
    """The policy named by ``spec``: one of :data:`SCRIPTED` (see the module docstring; ``command``
    is the constant command), otherwise a checkpoint path written by training (see
    :mod:`nullspace_rl.training.checkpoint`), whose greedy actor is returned."""
    spec = str(spec)
    action_spec = env.action_spec
    if command is not None and spec != "constant":
        raise ValueError(f"command is the command of policy=constant; policy={spec} does not take one")
    if spec == "random":
        return RandomPolicy(action_spec)
    if spec == "constant":
        if command is None:
            raise ValueError("policy=constant needs command=[a_1, ..., a_d]")
        a = torch.as_tensor(vector("command", command), dtype=action_spec.dtype)
        if a.shape != action_spec.shape[-1:]:
            raise ValueError(f"command: {a.numel()} numbers for an action of shape {tuple(action_spec.shape)}")
        if not bool(action_spec.is_in(a.expand(action_spec.shape))):
            raise ValueError(f"command {a.tolist()} lies outside the action bounds "
                             f"[{action_spec.space.low.tolist()}, {action_spec.space.high.tolist()}]")
        return TensorDictModule(_Constant(a), in_keys=["observation"], out_keys=["action"])
    if spec == "toward_goal":
        if GOAL_ERROR_KEY not in env.observation_spec.keys():
            raise ValueError(f"policy=toward_goal needs the env's {GOAL_ERROR_KEY!r} observation "
                             f"(the reaching tasks); this env has {sorted(map(str, env.observation_spec.keys()))}")
        bound = action_spec.space.high.to(torch.float64)
        return TensorDictModule(_TowardGoal(bound, action_spec.dtype), in_keys=[GOAL_ERROR_KEY], out_keys=["action"])
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"policy: no checkpoint file {spec!r} (or one of {list(SCRIPTED)})")
    from nullspace_rl.training.checkpoint import load_actor

    return load_actor(path, env)
