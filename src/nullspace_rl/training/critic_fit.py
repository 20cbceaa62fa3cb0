"""How well a finished run's critic fits its own replay buffer.

For every stored transition ``(s, a, r, s')`` of a DDPG or NAF run, the critic's prediction
``Q(s, a)`` and its TD target ``r + γ (1 - terminated) V_target(s')`` (NAF: the target network's
``V``; DDPG: the target critic at the target actor's action), both computed by the run's own loss
module from the checkpoint the run saved last. The summary splits the transitions into the
terminal ones (``terminated``, e.g. the goal reached; the last transition of an episode cut by its
step limit is not terminal and counts among the others) and the others, because a critic can fit
the many ordinary transitions and still miss the few that carry the success bonus. NAF's network
is evaluated as it acts (an input normalization uses its running statistics, not the batch's); the
target network's ``V`` then uses the target copy's own running statistics, which the training's
target passes updated from the batches they saw (soft updates move only its parameters), where the
training's targets were computed with each batch's statistics.

:func:`greedy_episode_values` asks the converse question on one episode of the run's greedy policy
(no exploration noise): does the critic's ``Q(s_t, a_t)`` there agree with the discounted return
``G_t = Σ_{k=t}^{T-1} γ^{k-t} r_k`` the policy then actually collects?
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig
from torchrl.envs.utils import ExplorationType, set_exploration_type

from nullspace_rl.evaluation import run_episode
from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
from nullspace_rl.objectives import discounted_returns
from nullspace_rl.training.agents import make_agent
from nullspace_rl.training.checkpoint import load_checkpoint
from nullspace_rl.training.loop import TrainingError
from nullspace_rl.training.provenance import run_config

QUANTILES = (0.01, 0.5, 0.99)


def load_run_config(run_dir: Path) -> DictConfig:
    """The configuration of the run in ``run_dir`` (:func:`~nullspace_rl.training.provenance.run_config`:
    its settings as its accepted starts recorded them); ``TrainingError`` for a directory without one."""
    try:
        return run_config(run_dir)
    except FileNotFoundError as exc:
        raise TrainingError(str(exc)) from None


def _load_run(run_dir: Path):
    """``(cfg, env, agent)`` of the DDPG or NAF run in ``run_dir``, the agent at its last checkpoint."""
    cfg = load_run_config(run_dir)
    if "algo" not in cfg:  # e.g. an evaluation's directory, which has a Hydra config too
        raise TrainingError(f"{run_dir}: not a training run directory (its .hydra/config.yaml has no algo)")
    if cfg.algo.name not in ("ddpg", "naf"):
        raise TrainingError(f"{run_dir}: algo {cfg.algo.name!r} has no critic (only ddpg and naf runs do)")
    if not (run_dir / "checkpoint.pt").is_file():
        raise TrainingError(f"{run_dir}: no checkpoint.pt (a run saves one after each episode)")  # before building the env
    env = make_experiment_env(cfg.env, cfg.safety, **cfg.episode)
    agent = make_agent(cfg.algo, env.observation_spec[OBSERVATION_KEY].shape[-1], env.action_spec, cfg.train)
    load_checkpoint(run_dir, agent)
    return cfg, env, agent


def critic_predictions(run_dir: Path, chunk: int = 4096) -> dict[str, torch.Tensor]:
    """``{"pred", "target", "reward", "terminated"}``, one entry per transition in the run's replay:
    ``Q(s, a)``, ``r + γ (1 - terminated) V_target(s')``, ``r`` and the terminal flag."""
    run_dir = Path(run_dir)
    if chunk < 1:
        raise TrainingError(f"chunk must be >= 1, got {chunk}")
    _, env, agent = _load_run(run_dir)
    env.close()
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


def greedy_episode_values(run_dir: Path) -> dict:
    """One episode of the run's greedy policy (its actor without exploration noise, from the last
    checkpoint, the env seeded with the run's seed), and for every step ``t`` the critic's
    ``Q(s_t, a_t)`` against the discounted return ``G_t`` collected from there on.

    Returns the episode's ``steps``, ``return`` (undiscounted), ``success``, ``truncated`` (ended
    by the step limit: then ``G_t`` leaves out what follows the limit, at most ``γ^(T-t)`` times the
    value of the last state), ``q_first`` and ``return_first`` (``Q(s_0, a_0)`` and ``G_0``), the
    means of ``Q(s_t, a_t)`` and of ``G_t`` over the steps, and the mean and largest of
    ``Q(s_t, a_t) - G_t`` (positive: the critic expects more than the policy gets)."""
    run_dir = Path(run_dir)
    cfg, env, agent = _load_run(run_dir)
    try:
        env.set_seed(int(cfg.seed))
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout, stats = run_episode(env, agent.greedy, int(cfg.episode.max_policy_steps))
            q = agent.loss(rollout.select(*agent.replay_keys).clone())["pred_value"].reshape(-1).double()
    finally:
        env.close()
    reward = rollout["next", "reward"].reshape(-1).double()
    g = discounted_returns(reward, torch.zeros_like(reward, dtype=torch.bool), float(cfg.algo.gamma), time_dim=0)
    gap = q - g
    return {
        "steps": stats.steps,
        "return": stats.episode_return,
        "success": stats.success,
        "truncated": bool(rollout["next", "truncated"][-1].any()),
        "q_first": float(q[0]),
        "return_first": float(g[0]),
        "mean_q": float(q.mean()),
        "mean_discounted_return": float(g.mean()),
        "mean_q_minus_return": float(gap.mean()),
        "max_q_minus_return": float(gap.max()),
    }
