"""critic_fit: a finished run's critic against its own replay, checked against the networks directly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
from nullspace_rl.training import TrainingError, make_agent, train
from nullspace_rl.training.checkpoint import load_checkpoint
from nullspace_rl.training.critic_fit import critic_fit, critic_predictions, greedy_episode_values, summarize_fit

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["train.episodes=2", "episode.max_policy_steps=6", "++algo.batch_size=4", "++algo.updates_per_episode=3",
         "progress_bar=false"]


def trained(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*SMALL, *overrides], return_hydra_config=False)
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))  # as Hydra saves it
    train(cfg, tmp_path)
    return cfg


def test_naf_predictions_are_q_and_the_td_target_of_the_networks(tmp_path):
    cfg = trained(tmp_path, "algo=naf", "seed=5")
    p = critic_predictions(tmp_path, chunk=5)  # several chunks, the last one short
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    agent = make_agent(cfg.algo, env.observation_spec[OBSERVATION_KEY].shape[-1], env.action_spec, cfg.train)
    load_checkpoint(tmp_path, agent)
    data = agent.replay.storage[: len(agent.replay)]
    assert len(agent.replay) == 12 and p["pred"].shape == (12,)
    with torch.no_grad():
        q = agent.qnet(data.select("observation", "action").clone())["state_action_value"].reshape(-1)
        nxt = data["next"].select("observation").clone()
        with agent.loss.target_value_network_params.to_module(agent.qnet):
            v_next = agent.qnet(nxt)["state_value"].reshape(-1)
    r = data["next", "reward"].reshape(-1)
    term = data["next", "terminated"].reshape(-1).to(r.dtype)
    torch.testing.assert_close(p["pred"].double(), q.double())
    torch.testing.assert_close(p["target"].double(), (r + cfg.algo.gamma * (1 - term) * v_next).double())
    torch.testing.assert_close(p["reward"], r)


def test_summary_groups_terminal_and_other_transitions():
    pred = torch.tensor([1.0, 2.0, 3.0, 10.0])
    target = torch.tensor([1.0, 4.0, 3.0, 13.0])
    reward = torch.tensor([-1.0, -2.0, -3.0, 500.0])
    fit = summarize_fit(pred, target, reward, torch.tensor([False, False, False, True]))
    assert fit["transitions"] == 4
    assert fit["terminal"] == {"count": 1, "mean_reward": 500.0, "mean_pred": 10.0, "mean_target": 13.0, "rms_td_error": 3.0}
    assert fit["other"] == {"count": 3, "mean_reward": -2.0, "mean_pred": 2.0, "mean_target": pytest.approx(8 / 3),
                            "rms_td_error": pytest.approx((4 / 3) ** 0.5)}
    assert fit["pred_quantiles"]["0.5"] == pytest.approx(2.5)
    assert summarize_fit(pred, target, reward, torch.zeros(4, dtype=torch.bool))["terminal"] == {"count": 0}


def test_terminal_targets_of_a_ddpg_run_are_its_rewards(tmp_path):
    trained(tmp_path, "algo=ddpg", "env.reward.success_distance=10.0")  # every episode ends at its first step
    p = critic_predictions(tmp_path)
    assert p["terminated"].all() and p["pred"].numel() == 2
    torch.testing.assert_close(p["target"].double(), p["reward"].double())  # nothing bootstrapped after the goal
    fit = critic_fit(tmp_path)
    assert fit["terminal"]["count"] == 2 and fit["other"] == {"count": 0}


def test_greedy_episode_of_naf_values_its_first_state_at_v(tmp_path):
    cfg = trained(tmp_path, "algo=naf", "seed=3")
    out = greedy_episode_values(tmp_path)
    assert out["steps"] == cfg.episode.max_policy_steps and out["truncated"] and not out["success"]
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    agent = make_agent(cfg.algo, env.observation_spec[OBSERVATION_KEY].shape[-1], env.action_spec, cfg.train)
    load_checkpoint(tmp_path, agent)
    env.set_seed(int(cfg.seed))
    with torch.no_grad():
        rollout = env.rollout(cfg.episode.max_policy_steps, policy=agent.greedy, break_when_any_done=True)
        v0 = agent.qnet(rollout[0].select("observation").clone())["state_value"]
    r = rollout["next", "reward"].reshape(-1).double()
    gamma = float(cfg.algo.gamma)
    assert out["return"] == pytest.approx(float(r.sum()))
    assert out["return_first"] == pytest.approx(float(sum(gamma**k * r[k] for k in range(r.numel()))))
    assert out["q_first"] == pytest.approx(float(v0), rel=1e-5, abs=1e-6)  # NAF: Q(s, μ(s)) = V(s)
    assert out["max_q_minus_return"] >= out["mean_q_minus_return"]
    assert out["mean_q"] - out["mean_discounted_return"] == pytest.approx(out["mean_q_minus_return"])


def test_greedy_episode_that_reaches_the_goal_at_once_compares_q_with_its_reward(tmp_path):
    trained(tmp_path, "algo=ddpg", "env.reward.success_distance=10.0")
    out = greedy_episode_values(tmp_path)
    assert out["steps"] == 1 and out["success"] and not out["truncated"]
    assert out["return_first"] == pytest.approx(out["return"])
    assert out["mean_q_minus_return"] == pytest.approx(out["q_first"] - out["return"])


def test_runs_without_a_critic_or_a_run_directory_are_refused(tmp_path):
    with pytest.raises(TrainingError, match="not a training run directory"):
        critic_fit(tmp_path)
    evaluation = tmp_path / "evaluation"
    (evaluation / ".hydra").mkdir(parents=True)
    (evaluation / ".hydra" / "config.yaml").write_text("policy: random\nepisodes: 1\n")  # an evaluation's
    with pytest.raises(TrainingError, match=r"not a training run directory \(its .hydra/config.yaml has no algo\)"):
        critic_fit(evaluation)
    trained(tmp_path, "algo=reinforce")
    with pytest.raises(TrainingError, match="'reinforce' has no critic"):
        critic_fit(tmp_path)


def test_script_prints_the_fit_as_json(tmp_path):
    trained(tmp_path, "algo=naf")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_critic.py"), f"run={tmp_path}"], cwd=tmp_path,
                          env={**os.environ, "MUJOCO_GL": "osmesa"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["run"] == str(tmp_path) and out["transitions"] == 12 and "greedy_episode" not in out
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_critic.py"), f"run={tmp_path}",
                           "greedy_episode=true"], cwd=tmp_path, env={**os.environ, "MUJOCO_GL": "osmesa"},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["greedy_episode"]["steps"] == 6
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # the run is only read
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_critic.py"), f"run={tmp_path}",
                           "greedy_episode=maybe"], cwd=tmp_path, env={**os.environ, "MUJOCO_GL": "osmesa"},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "greedy_episode must be true or false, got 'maybe'" in proc.stderr
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_critic.py"), f"run={tmp_path}",
                           "+greedy_episodes=true"], cwd=tmp_path, env={**os.environ, "MUJOCO_GL": "osmesa"},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "unknown settings ['greedy_episodes']" in proc.stderr  # not ignored
    with pytest.raises(TrainingError, match="chunk must be >= 1, got 0"):
        critic_fit(tmp_path, chunk=0)
    (tmp_path / "checkpoint.pt").unlink()
    with pytest.raises(TrainingError, match="no checkpoint.pt"):
        critic_fit(tmp_path)
