"""A replay agent learns only once its replay holds a whole minibatch, and its Ornstein–Uhlenbeck
noise must contract (|1 − θ·dt| < 1, i.e. θ·dt < 2, with equality refused) and its scale may only
decay over the episodes."""

import pytest
import torch
from torchrl.data import Bounded

from test_training import _random_episode, _small_ddpg

from nullspace_rl.training import AgentConfigError
from nullspace_rl.training.agents import DDPGAgent


def _params(agent):
    return [p.detach().clone() for p in agent.loss.parameters()]


def test_no_update_until_the_replay_holds_a_batch():
    """batch_size 4: after 3 stored transitions update() makes no step (no losses, parameters as they
    were); the 4th transition makes the first batch and the update takes its steps."""
    agent = _small_ddpg(updates_per_episode=2, batch_size=4)
    before = _params(agent)
    assert agent.update(_random_episode(3)) == {}
    assert len(agent.replay) == 3
    assert all(torch.equal(a, b) for a, b in zip(before, _params(agent), strict=True))
    assert not agent.actor_optimizer.state and not agent.critic_optimizer.state
    losses = agent.update(_random_episode(1))
    assert set(losses) == {"loss_actor", "loss_value"}
    assert any(not torch.equal(a, b) for a, b in zip(before, _params(agent), strict=True))


def _ddpg(theta=0.15, dt=1.0, start=1.0, end=0.0):
    algo = dict(gamma=0.99, tau=0.01, actor_lr=1e-3, critic_lr=1e-3, hidden=16, output_init_scale=0.1,
                batch_size=4, buffer_size=100,
                store_violating=True, updates_per_episode=1, grad_clip=0.0, noise=dict(theta=theta, sigma=0.2, dt=dt))
    return DDPGAgent(3, Bounded(-1.0, 1.0, shape=(2,)), algo, dict(noise_scale=start, noise_scale_end=end, exploration_end=10))


@pytest.mark.parametrize("theta, dt", [(2.0, 1.0), (4.0, 0.5)])
def test_ou_noise_on_the_stability_bound_is_refused(theta, dt):
    """θ·dt = 2 gives x ← −x + noise: no decay, the spread grows without bound."""
    with pytest.raises(AgentConfigError, match=r"theta \* dt must be below 2"):
        _ddpg(theta, dt)


def test_ou_noise_just_inside_the_bound_is_accepted():
    assert _ddpg(1.99, 1.0).exploration is not None


@pytest.mark.parametrize("start, end", [(0.3, 0.5), (1.0, 1.2)])
def test_a_noise_scale_that_would_grow_is_refused(start, end):
    """train.noise_scale_end above train.noise_scale, by however little, is refused by name."""
    with pytest.raises(AgentConfigError, match=r"train.noise_scale_end \(%s\) must not exceed" % end):
        _ddpg(start=start, end=end)


def test_a_constant_noise_scale_is_accepted():
    agent = _ddpg(start=0.4, end=0.4)
    agent.begin_episode(5)
    assert agent.exploration.ou.eps.item() == pytest.approx(0.4)
