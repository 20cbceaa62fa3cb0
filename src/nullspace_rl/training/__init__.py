"""Training: Algorithm 1 (:func:`train`), the three agents, checkpoints and per-episode logs."""

from nullspace_rl.training.agents import ALGOS, AgentConfigError, check_shadowed, make_agent
from nullspace_rl.training.checkpoint import CheckpointError, load_actor, save_policy
from nullspace_rl.training.loop import TrainingError, train

__all__ = [
    "ALGOS", "AgentConfigError", "CheckpointError", "TrainingError", "check_shadowed", "load_actor", "make_agent",
    "save_policy", "train",
]
