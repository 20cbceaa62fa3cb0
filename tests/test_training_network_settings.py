"""The networks' layout and HoldCommand's reward mode come from conf/ (``algo.*``, ``episode.hold_reward``):
each reaches what it sets, a bad or missing one is refused by name."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.data import Bounded

from test_training import config
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.training import loop, train
from nullspace_rl.training.agents import AgentConfigError, make_agent
from nullspace_rl.transforms import HoldCommand
from nullspace_rl.transforms._common import TransformConfigError

SPEC = Bounded(-1.0, 1.0, shape=(2,))


def _agent(algo, *overrides):
    cfg = config(f"algo={algo}", *overrides)
    torch.manual_seed(0)
    return make_agent(OmegaConf.to_container(cfg.algo), 4, SPEC, OmegaConf.to_container(cfg.train))


def test_nafs_depth_and_diagonal_offset_come_from_algo():
    heads = _agent("naf", "algo.num_hidden_layers=3", "algo.diag_offset=0.25").qnet.heads
    assert sum(isinstance(m, torch.nn.Linear) for m in heads.torso) == 3
    assert heads.diag_offset == 0.25


@pytest.mark.parametrize("algo, layers", [
    ("naf", lambda a: [a.qnet.heads.value_head, a.qnet.heads.loc_head, a.qnet.heads.tril_head]),
    ("ddpg", lambda a: [a.actor.module.out, a.critic.module.out]),
])
def test_the_output_layers_start_at_algo_output_init_scale_times_the_default(algo, layers):
    """Same seed: the output layers at 0.1 are those at 1.0 scaled by 0.1, weights and biases."""
    scaled, default = (layers(_agent(algo, f"algo.output_init_scale={s}")) for s in (0.1, 1.0))
    for a, b in zip(scaled, default, strict=True):
        torch.testing.assert_close(a.weight, 0.1 * b.weight)
        torch.testing.assert_close(a.bias, 0.1 * b.bias)


def test_reinforces_variance_floor_comes_from_algo():
    policy = _agent("reinforce", "algo.min_variance=0.25").policy
    net = policy.module[0].module
    assert net.min_variance == 0.25
    _, scale = net(torch.zeros(1, 4))
    assert bool((scale >= 0.5).all())  # sqrt(softplus(.) + 0.25)


@pytest.mark.parametrize("algo, override, match", [
    ("naf", "algo.num_hidden_layers=0", "algo.num_hidden_layers must be an integer >= 1, got 0"),
    ("naf", "algo.hidden=0", "algo.hidden must be an integer >= 1, got 0"),
    ("naf", "algo.diag_offset=-1.0", "algo.diag_offset"),
    ("naf", "algo.output_init_scale=0.0", "algo.output_init_scale"),
    ("ddpg", "algo.output_init_scale=nan", "algo.output_init_scale"),
    ("reinforce", "algo.min_variance=-0.5", "algo.min_variance"),
])
def test_a_bad_network_setting_is_refused_by_name(algo, override, match):
    with pytest.raises(AgentConfigError, match=match):
        _agent(algo, override)


@pytest.mark.parametrize("algo, key", [("naf", "diag_offset"), ("ddpg", "output_init_scale"),
                                       ("reinforce", "min_variance")])
def test_a_missing_algo_setting_is_refused_by_name(algo, key):
    cfg = config(f"algo={algo}")
    settings = OmegaConf.to_container(cfg.algo)
    del settings[key]
    with pytest.raises(AgentConfigError, match=rf"algo: {algo} needs the settings \['{key}'\]"):
        make_agent(settings, 4, SPEC, OmegaConf.to_container(cfg.train))


@pytest.mark.parametrize("mode", ["last", "sum"])
def test_episode_hold_reward_sets_the_hold_commands_reward_mode(mode):
    cfg = config(f"episode.hold_reward={mode}")
    env = make_experiment_env(cfg.env, cfg.safety, **cfg.episode)
    holds = [t for t in env.transform if isinstance(t, HoldCommand)]
    assert [h.reward for h in holds] == [mode]


def test_the_training_loop_builds_its_env_with_the_episodes_hold_reward(tmp_path, monkeypatch):
    seen = []

    def recording(*args, **kwargs):
        seen.append(kwargs.get("hold_reward"))
        return make_experiment_env(*args, **kwargs)

    monkeypatch.setattr(loop, "make_experiment_env", recording)
    train(config("episode.hold_reward=sum", "train.episodes=1", "episode.max_policy_steps=2"), tmp_path)
    assert seen == ["sum"]


def test_a_bad_hold_reward_is_refused_by_name_before_the_run_records_anything(tmp_path):
    with pytest.raises(TransformConfigError, match=r"hold_reward must be one of \('last', 'sum'\), got 'mean'"):
        train(config("episode.hold_reward=mean"), tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == [".lock"]  # the run's lock, as for the other env settings
