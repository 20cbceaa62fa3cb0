"""How an experiment env's episodes end: at ``max_policy_steps`` (a truncation), and at a violation
only with ``safety.terminate=true``."""

from __future__ import annotations

import pytest
import torch
from test_experiment import cfg

from nullspace_rl.evaluation import run_episode
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.policies import load_policy


def test_an_episode_is_truncated_after_max_policy_steps():
    c = cfg("planar_reach", "nullspace")
    env = make_experiment_env(c.env, c.safety, policy_rate_hz=c.episode.policy_rate_hz, max_policy_steps=4)
    still = load_policy("constant", env, command=[0.0, 0.0])  # the arm stays at its start: no success, no violation
    rollout = env.rollout(10, policy=still, break_when_any_done=True)
    assert rollout.shape == (4,)
    nxt = rollout["next"]
    assert nxt["done"].flatten().tolist() == [False, False, False, True]
    assert nxt["truncated"].flatten().tolist() == [False, False, False, True]
    assert not nxt["terminated"].any() and not nxt["violation"].any()


@pytest.mark.parametrize("terminate", [True, False])
def test_a_violation_ends_the_episode_only_with_terminate(terminate):
    """The baseline pushed at full command along +x crosses a workspace plane within its first policy
    steps (the monitor flags it); with ``terminate=true`` that step ends the episode as a termination, with
    ``terminate=false`` the episode runs to its length and the violation is still reported."""
    c = cfg("planar_reach", "baseline", f"safety.terminate={str(terminate).lower()}")
    env = make_experiment_env(c.env, c.safety, policy_rate_hz=c.episode.policy_rate_hz, max_policy_steps=12)
    rollout, stats = run_episode(env, load_policy("constant", env, command=[1.0, 0.0]), 12)
    violation = rollout["next", "violation"].flatten()
    first = int(violation.nonzero()[0])
    assert 0 < first < 11
    terminated = rollout["next", "terminated"].flatten()
    if terminate:
        assert rollout.shape == (first + 1,) and terminated[-1] and not terminated[:-1].any()
    else:
        assert rollout.shape == (12,) and not terminated.any() and rollout["next", "truncated"][-1].item()
    assert stats.violated and stats.max_error > c.safety.threshold and not stats.success
