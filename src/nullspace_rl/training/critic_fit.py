"""How well a finished run's critic fits its own replay buffer.

For every stored transition ``(s, a, r, s')`` of a DDPG or NAF run, the critic's prediction
``Q(s, a)`` and its TD target ``r + γ (1 - terminated) V_target(s')`` (NAF: the target network's
``V``; DDPG: the target critic at the target actor's action), both computed by the run's own loss
module from the checkpoint the run saved last. The summary splits the transitions into the
terminal ones (an episode's last, e.g. the goal reached) and the others, because a critic can fit
the many ordinary transitions and still miss the few that carry the success bonus. NAF's network
is evaluated as it acts (an input normalization uses its running statistics, not the batch's).
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
from nullspace_rl.training.agents import make_agent
from nullspace_rl.training.checkpoint import load_checkpoint
from nullspace_rl.training.loop import TrainingError

QUANTILES = (0.01, 0.5, 0.99)


def load_run_config(run_dir: Path) -> DictConfig:
    """The configuration Hydra saved for the run in ``run_dir``."""
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        raise TrainingError(f"{run_dir}: not a training run directory (no {path.relative_to(run_dir)})")
    return OmegaConf.load(path)


def critic_predictions(run_dir: Path, chunk: int = 4096) -> dict[str, torch.Tensor]:
    """``{"pred", "target", "reward", "terminated"}``, one entry per transition in the run's replay:
    ``Q(s, a)``, ``r + γ (1 - terminated) V_target(s')``, ``r`` and the terminal flag."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    if cfg.algo.name not in ("ddpg", "naf"):
        raise TrainingError(f"{run_dir}: algo {cfg.algo.name!r} has no critic (only ddpg and naf runs do)")
    if chunk < 1:
        raise TrainingError(f"chunk must be >= 1, got {chunk}")
    if not (run_dir / "checkpoint.pt").is_file():
        raise TrainingError(f"{run_dir}: no checkpoint.pt (a run saves one after each episode)")  # before building the env
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    agent = make_agent(cfg.algo, env.observation_spec[OBSERVATION_KEY].shape[-1], env.action_spec, cfg.train)
    env.close()
    load_checkpoint(run_dir, agent)
    n = len(agent.replay)
    if n == 0:
        raise TrainingError(f"{run_dir}: the replay buffer is empty")
    parts: dict[str, list[torch.Tensor]] = {"pred": [], "target": [], "reward": [], "terminated": []}
    with torch.no_grad():
        for start in range(0, n, chunk):
            batch = agent.replay.storage[start:min(start + chunk, n)].clone()
            out = agent.loss(batch)
            parts["pred"].append(out["pred_value"].reshape(-1))
            parts["target"].append(out["target_value"].reshape(-1))
            parts["reward"].append(batch["next", "reward"].reshape(-1))
            parts["terminated"].append(batch["next", "terminated"].reshape(-1))
    return {k: torch.cat(v) for k, v in parts.items()}


def _group(pred: torch.Tensor, target: torch.Tensor, reward: torch.Tensor) -> dict:
    if pred.numel() == 0:
        return {"count": 0}
    return {
        "count": int(pred.numel()),
        "mean_reward": float(reward.mean()),
        "mean_pred": float(pred.mean()),
        "mean_target": float(target.mean()),
        "rms_td_error": float((pred - target).pow(2).mean().sqrt()),
    }


def summarize_fit(pred: torch.Tensor, target: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor) -> dict:
    """For the terminal and the other transitions: their count, mean reward, mean ``Q(s, a)``, mean
    TD target and root-mean-square TD error; and the quantiles ``QUANTILES`` of ``Q(s, a)`` over all."""
    term = terminated.bool()
    q = torch.quantile(pred.double(), torch.tensor(QUANTILES, dtype=torch.float64))
    return {
        "transitions": int(term.numel()),
        "terminal": _group(pred[term], target[term], reward[term]),
        "other": _group(pred[~term], target[~term], reward[~term]),
        "pred_quantiles": {str(k): float(v) for k, v in zip(QUANTILES, q)},
    }


def critic_fit(run_dir: Path, chunk: int = 4096) -> dict:
    """:func:`summarize_fit` of :func:`critic_predictions` of the run in ``run_dir``."""
    return summarize_fit(**critic_predictions(run_dir, chunk))
