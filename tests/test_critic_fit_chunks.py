"""critic_predictions covers every transition of the replay, whatever the chunk size: one entry per
stored transition, in storage order, when the last chunk holds a single transition or the chunk is 1."""

from __future__ import annotations

import torch

from test_critic_fit import trained

from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
from nullspace_rl.training import make_agent
from nullspace_rl.training.checkpoint import load_checkpoint
from nullspace_rl.training.critic_fit import critic_predictions


def test_every_transition_is_predicted_for_any_chunk_size(tmp_path):
    cfg = trained(tmp_path, "algo=ddpg", "seed=3")
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    agent = make_agent(cfg.algo, env.observation_spec[OBSERVATION_KEY].shape[-1], env.action_spec, cfg.train)
    env.close()
    load_checkpoint(tmp_path, agent)
    n = len(agent.replay)
    assert n == 12  # 2 episodes of 6 steps
    data = agent.replay.storage[:n]
    reward = data["next", "reward"].reshape(-1)
    terminated = data["next", "terminated"].reshape(-1)
    whole = critic_predictions(tmp_path, chunk=4096)
    for chunk in (1, n - 1, n):  # n - 1: the last chunk is one transition
        p = critic_predictions(tmp_path, chunk=chunk)
        assert p["pred"].shape == (n,) and p["target"].shape == (n,)
        torch.testing.assert_close(p["reward"], reward)
        torch.testing.assert_close(p["terminated"], terminated)
        torch.testing.assert_close(p["pred"], whole["pred"])
