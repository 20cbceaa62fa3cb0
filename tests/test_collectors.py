"""The safe envs under TorchRL's collectors (docs/transforms.md, "With TorchRL's collectors").

A collector steps the env with ``step_and_maybe_reset``: each finished element is reset while the
others go on, and the data it returns must be the transitions the env played, the safety layer's
entries included.
"""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose

from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env

ROOT = Path(__file__).resolve().parents[1]


def experiment_config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def env_factory(cfg, max_policy_steps: int, num_envs: int = 1):
    """A picklable constructor of the experiment env (what a multi-process collector needs)."""
    return functools.partial(make_experiment_env, cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                             max_policy_steps=max_policy_steps, num_envs=num_envs)


def linear_policy(env) -> TensorDictModule:
    """A deterministic policy: ``tanh(W · observation + b)`` with fixed random weights."""
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(env.observation_spec[OBSERVATION_KEY].shape[-1],
                                              env.action_spec.shape[-1]), torch.nn.Tanh())
    return TensorDictModule(net, in_keys=[OBSERVATION_KEY], out_keys=["action"])


def test_a_collector_returns_the_transitions_a_rollout_plays():
    """Over three episodes (truncated after 4 policy steps), the collector's batch equals
    ``env.rollout`` of the same policy on a fresh env entry by entry, the resets included."""
    make = env_factory(experiment_config("env=planar_reach"), max_policy_steps=4)
    played = make().rollout(12, policy=linear_policy(make()), break_when_any_done=False)
    collector = Collector(make(), linear_policy(make()), frames_per_batch=12, total_frames=12,
                          auto_register_policy_transforms=False)  # a policy without memory: no InitTracker
    try:
        (collected,) = list(collector)
    finally:
        collector.shutdown()
    assert played["next", "done"].squeeze(-1).tolist() == [False, False, False, True] * 3
    keys = set(played.keys(True, True))
    assert ("next", "nullspace", "failed_level") in keys and ("next", "constraint_errors") in keys
    for key in keys:
        assert torch.equal(collected[key], played[key]), key


def test_a_replay_buffer_takes_the_package_transforms_of_an_experiment_env():
    """docs/transforms.md, "Outside an env they are identities": TorchRL's StepCounter refuses to be
    called outside its env, so the buffer gets this package's transforms alone."""
    env = env_factory(experiment_config("env=planar_reach"), max_policy_steps=20)()
    data = env.rollout(5, policy=linear_policy(env)).reshape(-1)
    ours = Compose(*[t.clone() for t in env.transform if type(t).__module__.startswith("nullspace_rl")])
    assert [type(t).__name__ for t in ours] == ["NullSpaceProjection", "ConstraintMonitor", "ConstraintPhases",
                                                "HoldCommand"]
    buffer = ReplayBuffer(storage=LazyTensorStorage(10), transform=ours, batch_size=4)
    buffer.extend(data)
    assert torch.equal(buffer[:5]["action"], data["action"])
    assert buffer.sample().batch_size == (4,)
    with_counter = ReplayBuffer(storage=LazyTensorStorage(10), transform=env.transform[:-1].clone(), batch_size=4)
    with_counter.extend(data)
    with pytest.raises(NotImplementedError, match="StepCounter cannot be called independently"):
        with_counter.sample()


def test_a_batch_collector_resets_only_the_elements_that_finished():
    """Baseline episodes on a batch of 3 end at their own violations: a finished element starts
    its next episode at the start pose, at rest, in phase 0 with a step count of 0; the others carry
    on from their own last state."""
    torch.manual_seed(3)  # the collector's random policy
    make = env_factory(experiment_config("env=planar_reach", "safety=baseline"), max_policy_steps=20, num_envs=3)
    start = make().reset()["joint_position"]
    collector = Collector(make(), None, frames_per_batch=90, total_frames=90)
    try:
        (data,) = list(collector)
    finally:
        collector.shutdown()
    done = data["next", "done"].squeeze(-1)
    assert data.shape == (3, 30)
    partial = (done[:, :-1].any(0) & ~done[:, :-1].all(0)).nonzero().flatten().tolist()
    assert partial, "no step at which some elements finished and others did not"
    for b in range(3):
        for t in range(29):
            now, nxt = data[b, t + 1], data[b, t]["next"]
            if done[b, t]:
                assert now["step_count"].item() == 0 and now["phase"].item() == 0
                assert torch.equal(now["joint_position"], start[b])
                assert not now["joint_velocity"].any()
            else:
                assert now["step_count"].item() == nxt["step_count"].item()
                assert torch.equal(now["joint_position"], nxt["joint_position"])
                assert torch.equal(now["joint_velocity"], nxt["joint_velocity"])
    assert data["next", "violation"].any(), "the baseline's random commands violated nothing"


def test_a_partial_reset_keeps_the_phase_of_the_elements_left_alone():
    """panda_book has two constraint phases: resetting element 1 of a batch returns it to phase C0
    and leaves element 0 in the phase (and with the fired switches) it had reached."""
    make = env_factory(experiment_config("env=panda_book"), max_policy_steps=20, num_envs=2)
    env = make()
    start = env.reset()["joint_position"].clone()
    state = env.rand_step(env.reset())["next"]
    assert not torch.equal(state["joint_position"], start)
    state["phase"][0] = 1  # as a switch to C1 in element 0 would leave it
    state["phase_switches_fired"][0] = True
    q_before = state["joint_position"].clone()
    out = env.reset(state.set("_reset", torch.tensor([[False], [True]])))
    assert out["phase"].flatten().tolist() == [1, 0]
    assert out["phase_switches_fired"].tolist() == [[True], [False]]
    assert out["step_count"].flatten().tolist() == [1, 0]
    assert torch.equal(out["joint_position"][0], q_before[0])
    assert torch.equal(out["joint_position"][1], start[1])


def test_a_multiprocess_collector_runs_a_safe_env_in_each_worker():
    """Two worker processes, each building its own env from a picklable constructor: every
    collected null-space transition stays below the violation threshold."""
    cfg = experiment_config("env=planar_reach")
    torch.manual_seed(0)
    collector = MultiSyncCollector([env_factory(cfg, max_policy_steps=8)] * 2, None,
                                   frames_per_batch=32, total_frames=32)
    try:
        (data,) = list(collector)
    finally:
        collector.shutdown()
    assert data.shape == (2, 16)
    assert data["next", "step_count"].squeeze(-1)[:, :8].tolist() == [list(range(1, 9))] * 2
    assert not data["next", "violation"].any()
    assert (data["next", "max_constraint_error"] <= cfg.safety.threshold).all()
