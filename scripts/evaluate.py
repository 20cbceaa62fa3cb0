"""Run a policy for N episodes on a task and report violations and successes.

    python scripts/evaluate.py env=panda_reach safety=baseline policy=random episodes=20
    python scripts/evaluate.py env=planar_reach policy=/path/to/policy.pt
    python scripts/evaluate.py env=planar_reach policy=constant command=[-1.0,-0.5] episodes=1
    python scripts/evaluate.py env=planar_reach policy=toward_goal episodes=1

Writes ``episodes.jsonl`` (one line per episode) into the Hydra run directory and prints, as its
last line, JSON ``{"env", "safety", "episodes", "violation_rate", "max_error", "success_rate", ...}``.
``violation_rate`` is the fraction of episodes in which any constraint's error exceeded the
threshold (``safety.threshold``), measured at every controller step.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from nullspace_rl.evaluation import run_episode, summarize
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.policies import load_policy

log = logging.getLogger(__name__)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if int(cfg.episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
    torch.manual_seed(cfg.seed)
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    env.set_seed(int(cfg.seed))
    policy = load_policy(cfg.policy, env, command=cfg.command)
    out = Path(HydraConfig.get().runtime.output_dir)
    stats = []
    with open(out / "episodes.jsonl", "w") as f:
        for i in range(int(cfg.episodes)):
            _, s = run_episode(env, policy, int(cfg.episode.max_policy_steps))
            stats.append(s)
            f.write(json.dumps({"episode": i, **s.as_dict()}) + "\n")
            f.flush()
            log.info("episode %d: return %.1f, %d steps, success %s, violated %s, max error %.4f",
                     i, s.episode_return, s.steps, s.success, s.violated, s.max_error)
    summary = {"env": cfg.env.name, "safety": cfg.safety.mode, **summarize(stats), "policy": str(cfg.policy)}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
