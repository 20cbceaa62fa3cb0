"""The agents' settings at their bounds, what the replay learners store, the losses an update returns
(means over its gradient steps) and gradient clipping (``algo.grad_clip``, 0: none)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from nullspace_rl.training.agents import (
    AgentConfigError,
    DDPGAgent,
    NAFAgent,
    ReinforceAgent,
    check_shadowed,
    noise_scale,
)

SPEC = Bounded(-torch.ones(2), torch.ones(2), shape=(2,))
SCHEDULE = {"noise_scale": 0.5, "noise_scale_end": 0.1, "exploration_end": 10}
NOISE = dict(theta=0.15, sigma=0.2, dt=1.0)


def _ddpg_cfg(**kw):
    return {**dict(gamma=0.99, tau=0.01, actor_lr=1e-3, critic_lr=1e-3, hidden=8, output_init_scale=0.1,
                   batch_size=4, buffer_size=100,
                   store_violating=True, updates_per_episode=1, grad_clip=0.0, noise=NOISE), **kw}


def _naf_cfg(**kw):
    return {**dict(gamma=0.99, tau=0.01, lr=1e-3, hidden=8, num_hidden_layers=2, output_init_scale=0.1,
                   diag_offset=1e-3, batch_size=4, buffer_size=100, store_violating=True,
                   updates_per_episode=1, grad_clip=0.0, input_norm="none", noise=NOISE), **kw}


def _episode(steps, violation=None, physics_error=None, seed=1):
    g = torch.Generator().manual_seed(seed)
    nxt = {"observation": torch.randn(steps, 3, generator=g), "reward": torch.randn(steps, 1, generator=g),
           "done": torch.zeros(steps, 1, dtype=torch.bool), "terminated": torch.zeros(steps, 1, dtype=torch.bool)}
    if violation is not None:
        nxt["violation"] = violation
    if physics_error is not None:
        nxt["physics_error"] = physics_error
    return TensorDict({"observation": torch.randn(steps, 3, generator=g),
                       "action": torch.rand(steps, 2, generator=g) * 2 - 1, "next": nxt}, [steps])


def test_noise_scale_is_constant_at_its_end_without_a_decay_period():
    assert noise_scale(0, 1.0, 0.2, 0) == 0.2
    assert noise_scale(3, 1.0, 0.2, -1) == 0.2


def test_noise_scale_is_linear_between_start_and_end():
    assert noise_scale(1, 1.0, 0.0, 4) == pytest.approx(0.75)
    assert noise_scale(3, 0.5, 0.1, 4) == pytest.approx(0.2)


def test_the_smallest_allowed_counts_are_accepted():
    """batch_size and updates_per_episode of 1, a buffer exactly one batch large, exploration_end 0."""
    agent = DDPGAgent(3, SPEC, _ddpg_cfg(batch_size=1, updates_per_episode=1, buffer_size=1),
                      {**SCHEDULE, "exploration_end": 0})
    assert (agent.batch_size, agent.updates_per_episode, agent.replay._storage.max_size) == (1, 1, 1)
    assert DDPGAgent(3, SPEC, _ddpg_cfg(batch_size=4, buffer_size=4), SCHEDULE).batch_size == 4


@pytest.mark.parametrize("key, value", [("batch_size", 0), ("updates_per_episode", 0), ("buffer_size", 0),
                                        ("batch_size", 2.0), ("batch_size", True)])
def test_counts_below_one_or_not_integers_are_refused_by_name(key, value):
    with pytest.raises(AgentConfigError, match=rf"algo.{key} must be an integer >= 1, got {value!r}"):
        DDPGAgent(3, SPEC, _ddpg_cfg(**{key: value}), SCHEDULE)


def test_a_buffer_smaller_than_a_batch_is_refused():
    with pytest.raises(AgentConfigError, match=r"algo.buffer_size \(3\) must hold at least one batch"):
        DDPGAgent(3, SPEC, _ddpg_cfg(batch_size=4, buffer_size=3), SCHEDULE)


def test_the_schedule_sets_the_batch_size_in_place_of_algo():
    agent = DDPGAgent(3, SPEC, _ddpg_cfg(batch_size=4), {**SCHEDULE, "batch_size": 6, "updates_per_episode": 3})
    assert (agent.batch_size, agent.updates_per_episode) == (6, 3)
    with pytest.raises(AgentConfigError, match=r"train.batch_size must be an integer >= 1"):
        DDPGAgent(3, SPEC, _ddpg_cfg(), {**SCHEDULE, "batch_size": 0})


def test_naf_batch_normalization_needs_two_transitions_a_batch():
    assert NAFAgent(3, SPEC, _naf_cfg(input_norm="batch", batch_size=2), SCHEDULE).batch_size == 2
    with pytest.raises(AgentConfigError, match=r"the batch size must be at least 2, got 1"):
        NAFAgent(3, SPEC, _naf_cfg(input_norm="batch", batch_size=1), SCHEDULE)
    assert NAFAgent(3, SPEC, _naf_cfg(input_norm="none", batch_size=1), SCHEDULE).batch_size == 1


def test_a_shadowed_setting_is_refused_only_when_set_and_the_schedule_sets_it_too():
    defaults = {"batch_size": 8, "updates_per_episode": 2}
    check_shadowed({"batch_size": 8, "updates_per_episode": 2}, defaults, {"batch_size": 64})  # at its default
    check_shadowed({"batch_size": 16, "updates_per_episode": 5}, defaults, {})  # the schedule sets neither
    check_shadowed({"batch_size": 16}, defaults, {"batch_size": None})  # null in the schedule: not set
    check_shadowed({"batch_size": 16}, {}, {"batch_size": 64})  # no default to compare with
    with pytest.raises(AgentConfigError, match=r"algo.updates_per_episode=5: .*train.updates_per_episode=9"):
        check_shadowed({"batch_size": 8, "updates_per_episode": 5}, defaults, {"updates_per_episode": 9})
    with pytest.raises(AgentConfigError, match=r"algo.batch_size=8: .*train.batch_size=64"):
        check_shadowed({"batch_size": 8}, defaults, {"batch_size": 64}, overridden=["batch_size"])


def test_a_transition_is_left_out_if_any_of_its_violation_or_physics_error_entries_is_set():
    """Flags of shape ``(T, 2)``: any set entry leaves the transition out, violations (with
    ``store_violating`` false) and physics errors alike."""
    violation = torch.tensor([[False, False], [False, True], [False, False], [False, False]])
    physics = torch.tensor([[False], [False], [True], [False]])
    agent = DDPGAgent(3, SPEC, _ddpg_cfg(store_violating=False), SCHEDULE)
    episode = _episode(4, violation=violation, physics_error=physics)
    agent.store(episode)
    stored = agent.replay[:]
    torch.testing.assert_close(stored["observation"], episode["observation"][[0, 3]])


def test_with_store_violating_only_physics_errors_are_left_out():
    violation = torch.tensor([[True], [False], [True]])
    physics = torch.tensor([[False], [True], [False]])
    agent = DDPGAgent(3, SPEC, _ddpg_cfg(store_violating=True), SCHEDULE)
    episode = _episode(3, violation=violation, physics_error=physics)
    agent.store(episode)
    torch.testing.assert_close(agent.replay[:]["observation"], episode["observation"][[0, 2]])


def _loss_calls(agent):
    calls = []
    agent.loss.register_forward_hook(lambda module, args, out: calls.append(out.detach().clone()))
    return calls


@pytest.mark.parametrize("make", [lambda: DDPGAgent(3, SPEC, _ddpg_cfg(updates_per_episode=3), SCHEDULE),
                                  lambda: NAFAgent(3, SPEC, _naf_cfg(updates_per_episode=3), SCHEDULE)],
                         ids=["ddpg", "naf"])
def test_an_update_returns_the_mean_of_each_loss_over_its_gradient_steps(make):
    torch.manual_seed(0)
    agent = make()
    calls = _loss_calls(agent)
    losses = agent.update(_episode(8))
    assert len(calls) == 3 and set(losses) == set(agent.loss_names)
    for name in agent.loss_names:
        assert losses[name] == pytest.approx(sum(float(c[name]) for c in calls) / 3, rel=1e-6)


def test_reinforce_returns_its_two_losses_and_minimizes_their_sum(monkeypatch):
    """The step's gradient is that of ``loss_actor + loss_entropy``."""
    torch.manual_seed(0)
    agent = ReinforceAgent(3, SPEC, dict(gamma=0.99, lr=1e-3, hidden=8, min_variance=0.0, entropy_coeff=0.5,
                                         grad_clip=0.0), SCHEDULE)
    seen = []
    real_step = agent.optimizer.step

    def step():
        seen.append([p.grad.detach().clone() for p in agent.loss.parameters() if p.grad is not None])
        return real_step()

    monkeypatch.setattr(agent.optimizer, "step", step)
    episode = _episode(6)
    episode["sample_log_prob"] = torch.zeros(6)  # replaced below by the policy's own
    with torch.no_grad():
        out = agent.policy(episode.select("observation").clone())
    episode["action"] = out["action"]
    probe = ReinforceAgent(3, SPEC, dict(gamma=0.99, lr=1e-3, hidden=8, min_variance=0.0, entropy_coeff=0.5,
                                         grad_clip=0.0), SCHEDULE)
    probe.loss.load_state_dict(agent.loss.state_dict())
    expected_losses = probe.loss(episode.detach())
    (expected_losses["loss_actor"] + expected_losses["loss_entropy"]).backward()
    expected = [p.grad for p in probe.loss.parameters() if p.grad is not None]
    losses = agent.update(episode)
    assert set(losses) == {"loss_actor", "loss_entropy"}
    assert losses["loss_entropy"] == pytest.approx(float(expected_losses["loss_entropy"].detach()), rel=1e-6)
    for a, b in zip(seen[0], expected, strict=True):
        torch.testing.assert_close(a, b)


def test_reinforce_leaves_out_a_transition_that_ended_in_a_physics_error():
    """As the replay learners do: the update is the one on the episode without it."""
    cfg = dict(gamma=0.99, lr=1e-3, hidden=8, min_variance=0.0, entropy_coeff=0.5, grad_clip=0.0)
    episode = _episode(5, physics_error=torch.tensor([[False]] * 4 + [[True]]))
    episode["next", "done"][-1] = episode["next", "terminated"][-1] = True
    torch.manual_seed(0)
    agent = ReinforceAgent(3, SPEC, cfg, SCHEDULE)
    torch.manual_seed(0)
    without = ReinforceAgent(3, SPEC, cfg, SCHEDULE)
    assert agent.update(episode) == without.update(episode[:4].exclude(("next", "physics_error")))
    only = _episode(1, physics_error=torch.tensor([[True]]))
    assert agent.update(only) == {}


def _clip_calls(monkeypatch):
    calls = []
    real = torch.nn.utils.clip_grad_norm_

    def record(params, max_norm, *a, **kw):
        params = list(params)
        calls.append((len(params), max_norm))
        return real(params, max_norm, *a, **kw)

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", record)
    return calls


def test_ddpg_clips_each_networks_gradient_norm_only_with_a_positive_grad_clip(monkeypatch):
    calls = _clip_calls(monkeypatch)
    DDPGAgent(3, SPEC, _ddpg_cfg(grad_clip=0.0, updates_per_episode=2), SCHEDULE).update(_episode(8))
    assert calls == []
    agent = DDPGAgent(3, SPEC, _ddpg_cfg(grad_clip=0.5, updates_per_episode=2), SCHEDULE)
    agent.update(_episode(8))
    groups = [(len(agent.critic_params), 0.5), (len(agent.actor_params), 0.5)]
    assert calls == groups * 2  # critic then actor, at each of the 2 steps


def test_reinforce_clips_its_gradient_norm_only_with_a_positive_grad_clip(monkeypatch):
    calls = _clip_calls(monkeypatch)

    def agent(clip):
        torch.manual_seed(0)
        return ReinforceAgent(3, SPEC, dict(gamma=0.99, lr=1e-3, hidden=8, min_variance=0.0, entropy_coeff=0.0,
                                            grad_clip=clip),
                              SCHEDULE)

    def episode(a):
        ep = _episode(5)
        with torch.no_grad():
            out = a.policy(ep.select("observation").clone())
        ep["action"] = out["action"]
        return ep

    a = agent(0.0)
    a.update(episode(a))
    assert calls == []
    a = agent(0.25)
    a.update(episode(a))
    assert [max_norm for _, max_norm in calls] == [0.25]
