"""REINFORCE: discounted returns across episode boundaries, the per-episode loss, the Gaussian policy, learning."""

import math
import re

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import IndependentNormal
from torchrl.objectives import ReinforceLoss

from nullspace_rl.objectives import (
    DeterministicActor,
    EpisodicReinforceLoss,
    GaussianPolicyNet,
    ObjectiveConfigError,
    check_finite_losses,
    discounted_returns,
    make_reinforce_policy,
)


def naive_returns(rewards, gamma):
    out, g = [], 0.0
    for r in reversed(rewards):
        g = r + gamma * g
        out.append(g)
    return out[::-1]


def test_discounted_returns_stop_at_episode_ends():
    reward = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]).unsqueeze(-1)
    done = torch.tensor([False, False, True, False, True, False, False]).unsqueeze(-1)
    expected = sum((naive_returns(r, 0.9) for r in ([1.0, 2.0, 3.0], [4.0, 5.0], [6.0, 7.0])), [])
    got = discounted_returns(reward, done, 0.9)
    assert got.shape == reward.shape
    torch.testing.assert_close(got.squeeze(-1), torch.tensor(expected))
    # batched rows [B, T, 1], and time in another dimension
    rows = torch.stack([reward, reward.flip(0)])
    dones = torch.stack([done, done])
    got_rows = discounted_returns(rows, dones, 0.9)
    torch.testing.assert_close(got_rows[0], got)
    torch.testing.assert_close(discounted_returns(reward.T, done.T, 0.9, time_dim=-1), got.T)
    no_end = discounted_returns(reward, torch.zeros_like(done), 1.0).squeeze(-1)  # gamma = 1: plain sums
    torch.testing.assert_close(no_end, torch.tensor([28.0, 27.0, 25.0, 22.0, 18.0, 13.0, 7.0]))


def test_a_time_dim_the_reward_does_not_have_is_refused():
    with pytest.raises(ObjectiveConfigError, match=r"time_dim -2 is not a dimension of reward, shape \(3,\)"):
        discounted_returns(torch.ones(3), torch.zeros(3, dtype=torch.bool), 0.9)
    torch.testing.assert_close(discounted_returns(torch.ones(2), torch.zeros(2, dtype=torch.bool), 0.5, time_dim=-1),
                               torch.tensor([1.5, 1.0]))


def test_a_non_finite_reward_stays_in_its_episode():
    reward = torch.tensor([1.0, 1.0, math.inf, 2.0]).unsqueeze(-1)
    done = torch.tensor([False, True, False, True]).unsqueeze(-1)
    got = discounted_returns(reward, done, 0.9).squeeze(-1)
    torch.testing.assert_close(got, torch.tensor([1.9, 1.0, math.inf, 2.0]))


def episode_data(policy, lengths, *, obs_dim=3, seed=0):
    """Concatenated episodes of the given lengths, actions sampled from the policy."""
    g = torch.Generator().manual_seed(seed)
    n = sum(lengths)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[torch.tensor(lengths).cumsum(0) - 1] = True
    with torch.no_grad():
        td = policy(TensorDict({"observation": torch.randn(n, obs_dim, generator=g)}, [n]))
    td["next"] = TensorDict({"reward": torch.randn(n, 1, generator=g), "done": done}, [n])
    return td.exclude("loc", "scale")


@pytest.fixture
def policy():
    torch.manual_seed(0)
    return make_reinforce_policy(3, 2, -1.0, 1.0, hidden=16)


def reference_episode_loss(policy, td, gamma, coeff):
    """(-sum_t log pi(a_t|s_t) G_t - coeff * sum_t H_t) / T for one episode, written out."""
    out = policy.module[0](td.clone())
    dist = torch.distributions.Normal(out["loc"], out["scale"])
    log_prob = dist.log_prob(td["action"]).sum(-1)
    entropy = dist.entropy().sum(-1)
    returns = torch.tensor(naive_returns(td["next", "reward"].squeeze(-1).tolist(), gamma))
    return (-(log_prob * returns).sum() - coeff * entropy.sum()) / td.shape[0]


def test_one_episode_is_the_reference_loss(policy):
    td = episode_data(policy, [6])
    loss = EpisodicReinforceLoss(policy, gamma=0.9, entropy_coeff=0.01)
    out = check_finite_losses(loss(td))
    expected = reference_episode_loss(policy, td, 0.9, 0.01)
    torch.testing.assert_close(out["loss_actor"] + out["loss_entropy"], expected)
    assert int(out["num_episodes"]) == 1
    torch.testing.assert_close(out["return_mean"], td["returns"][0, 0])
    (out["loss_actor"] + out["loss_entropy"]).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())


def test_concatenated_episodes_average_the_per_episode_losses(policy):
    td = episode_data(policy, [3, 5, 2])
    loss = EpisodicReinforceLoss(policy, gamma=0.9, entropy_coeff=0.01)
    out = loss(td.clone())
    pieces = [td[0:3], td[3:8], td[8:10]]
    expected = sum(reference_episode_loss(policy, p, 0.9, 0.01) for p in pieces) / 3
    torch.testing.assert_close(out["loss_actor"] + out["loss_entropy"], expected)
    assert int(out["num_episodes"]) == 3
    # the same episodes as rows of a [B, T] batch (each row ends its episode) give the same loss
    rows = torch.stack([td[0:5], td[5:10]])
    rows["next", "done"] = torch.tensor([[0, 0, 0, 0, 1], [0, 0, 0, 0, 1]], dtype=torch.bool).unsqueeze(-1)
    flat = td.clone()
    flat["next", "done"] = rows["next", "done"].reshape(10, 1)
    torch.testing.assert_close(loss(rows)["loss_actor"], loss(flat)["loss_actor"])


def test_precomputed_returns_and_renamed_keys(policy):
    td = episode_data(policy, [4])
    td.rename_key_(("next", "reward"), ("next", "r"))
    td.rename_key_(("next", "done"), ("next", "end"))
    td["G"] = torch.ones(4, 1)
    loss = EpisodicReinforceLoss(policy, entropy_coeff=0.0)
    loss.set_keys(reward="r", done="end", returns="G")
    assert {("next", "r"), ("next", "end"), "action", "observation"} == set(loss.in_keys)
    out = loss(td)
    log_prob = policy.get_dist(td).log_prob(td["action"])
    torch.testing.assert_close(out["loss_actor"], -log_prob.mean())
    assert out["loss_entropy"] == 0
    td["G"] = torch.ones(4, 2)
    with pytest.raises(ObjectiveConfigError, match="shape"):
        loss(td)


def test_loss_reads_the_actors_action_key():
    torch.manual_seed(0)
    policy = make_reinforce_policy(3, 2, hidden=8, action_key="command")
    loss = EpisodicReinforceLoss(policy)
    assert loss.tensor_keys.action == "command" and "command" in loss.in_keys
    td = episode_data(policy, [3])
    assert "command" in td.keys()
    check_finite_losses(loss(td))


def test_policy_is_the_reference_gaussian():
    torch.manual_seed(0)
    policy = make_reinforce_policy(3, 2, [-1.0, -2.0], [1.0, 2.0], hidden=128)
    net = policy.module[0].module
    assert isinstance(net, GaussianPolicyNet)
    assert [type(m).__name__ for m in net.hidden] == ["Linear", "ReLU"] and net.hidden[0].out_features == 128
    obs = torch.randn(512, 3)
    td = policy(TensorDict({"observation": obs}, [512]))
    variance = F.softplus(net.variance_head(net.hidden(obs)))
    torch.testing.assert_close(td["scale"] ** 2, variance)
    assert isinstance(policy.get_dist(td), IndependentNormal)
    assert not torch.allclose(td["action"], td["loc"])  # sampled
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = policy(TensorDict({"observation": obs}, [512]))
    torch.testing.assert_close(greedy["action"], greedy["loc"])
    entropy = policy.get_dist(td).entropy()
    torch.testing.assert_close(entropy, (0.5 * torch.log(2 * math.pi * math.e * variance)).sum(-1))


def test_deterministic_actor_takes_the_mean_under_any_exploration_type():
    torch.manual_seed(0)
    policy = make_reinforce_policy(3, 2, -1.0, 1.0)
    greedy = DeterministicActor(policy)
    obs = torch.randn(64, 3)
    sampled = policy(TensorDict({"observation": obs}, [64]))
    for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(kind):
            td = greedy(TensorDict({"observation": obs}, [64]))
        torch.testing.assert_close(td["action"], td["loc"])
        torch.testing.assert_close(td["loc"], sampled["loc"])
    assert not torch.allclose(sampled["action"], sampled["loc"])  # the wrapped policy still samples
    assert list(greedy.parameters()) == list(policy.parameters())  # shared, not copied
    assert greedy.in_keys == policy.in_keys and greedy.out_keys == policy.out_keys
    with pytest.raises(ObjectiveConfigError, match="probabilistic"):
        DeterministicActor(torch.nn.Linear(3, 2))


def test_torchrl_reinforce_loss_needs_a_critic(policy):
    """The reason EpisodicReinforceLoss exists (see its module docstring)."""
    with pytest.raises(TypeError):
        ReinforceLoss(policy, None)


def test_reinforce_learns_a_one_step_contextual_problem():
    """Reward -(clip(a) + s)^2, one-step episodes: the policy mean moves to a*(s) = -s."""
    torch.manual_seed(0)
    policy = make_reinforce_policy(1, 1, -1.0, 1.0, hidden=128)
    loss = EpisodicReinforceLoss(policy, gamma=0.99, entropy_coeff=1e-4)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    s = torch.linspace(-0.8, 0.8, 17).unsqueeze(-1)

    def mean_error():
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return (policy(TensorDict({"observation": s}, [17]))["action"].clamp(-1, 1) + s).abs().mean()

    initial = mean_error()
    n = 256
    for _ in range(200):
        obs = torch.rand(n, 1, generator=g) * 1.6 - 0.8
        with torch.no_grad():
            td = policy(TensorDict({"observation": obs}, [n]))
        reward = -(td["action"].clamp(-1, 1) + obs) ** 2  # the environment clips
        td["next"] = TensorDict({"reward": reward, "done": torch.ones(n, 1, dtype=torch.bool)}, [n])
        out = check_finite_losses(loss(td))
        optim.zero_grad()
        (out["loss_actor"] + out["loss_entropy"]).backward()
        torch.nn.utils.clip_grad_norm_(loss.parameters(), 40.0)
        optim.step()
    final = mean_error()
    assert initial > 0.3
    assert final < 0.1 and final < initial / 3


def test_bad_arguments(policy):
    with pytest.raises(ObjectiveConfigError, match="gamma"):
        EpisodicReinforceLoss(policy, gamma=0.0)
    with pytest.raises(ObjectiveConfigError, match="gamma"):
        EpisodicReinforceLoss(policy, gamma=1.01)
    with pytest.raises(ObjectiveConfigError, match="entropy_coeff"):
        EpisodicReinforceLoss(policy, entropy_coeff=-1e-4)
    with pytest.raises(ObjectiveConfigError, match="probabilistic"):
        EpisodicReinforceLoss(torch.nn.Linear(3, 2))
    with pytest.raises(NotImplementedError):
        EpisodicReinforceLoss(policy).make_value_estimator()
    with pytest.raises(ObjectiveConfigError, match="same shape"):
        discounted_returns(torch.zeros(4, 1), torch.zeros(5, 1, dtype=torch.bool), 0.9)
    with pytest.raises(ObjectiveConfigError, match="gamma"):
        discounted_returns(torch.zeros(4, 1), torch.zeros(4, 1, dtype=torch.bool), -0.5)
    with pytest.raises(ObjectiveConfigError, match="obs_dim"):
        make_reinforce_policy(0, 2)
    with pytest.raises(ObjectiveConfigError, match="action_high"):
        make_reinforce_policy(3, 2, -1.0, [1.0, 1.0, 1.0])
    with pytest.raises(ObjectiveConfigError, match="min_variance"):
        make_reinforce_policy(3, 2, min_variance=-1.0)
    with pytest.raises(ObjectiveConfigError, match="observation"):
        policy(TensorDict({"observation": torch.randn(4, 2)}, [4]))
    td = episode_data(policy, [2, 2])
    with pytest.raises(ObjectiveConfigError, match=r"\[T\] or \[B, T\]"):
        EpisodicReinforceLoss(policy)(td.reshape(2, 1, 2))


def test_empty_episodes_and_integer_rewards_are_refused_by_name(policy):
    loss = EpisodicReinforceLoss(policy, gamma=0.9)
    td = episode_data(policy, [3])
    for empty in (td[:0], td[:0].unsqueeze(0)):
        with pytest.raises(ObjectiveConfigError, match=r"empty tensordict, batch size \((1, )?0,?\)"):
            loss(empty)
    assert discounted_returns(torch.zeros(0, 1), torch.zeros(0, 1, dtype=torch.bool), 0.9).shape == (0, 1)
    with pytest.raises(ObjectiveConfigError, match="reward must have a floating dtype, got torch.int64"):
        discounted_returns(torch.ones(3, 1, dtype=torch.int64), torch.tensor([[False], [False], [True]]), 0.5)


@pytest.mark.parametrize("key", ["observation", "action", ("next", "reward"), ("next", "done")])
def test_a_missing_entry_is_named(policy, key):
    td = episode_data(policy, [3])
    del td[key]
    with pytest.raises(KeyError, match=re.escape(repr(key))):
        EpisodicReinforceLoss(policy)(td)
