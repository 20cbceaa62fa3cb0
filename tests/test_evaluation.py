"""Episode statistics and their summary on hand-made rollouts, checked against hand computation."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from nullspace_rl.evaluation import EpisodeStats, episode_stats, summarize

T = 5


def _flags(*on):
    return torch.tensor([[i in on] for i in range(T)])


def _rollout(**next_entries):
    nxt = {
        # constraint "a" active at steps 0-2, "b" at steps 2-4; the errors of inactive steps are large
        # and must not count
        "constraint_errors": torch.tensor([[-0.10, 0.90], [0.25, 0.90], [-0.05, -0.30], [0.90, 0.01], [0.90, -0.02]],
                                          dtype=torch.float64),
        "constraint_active": torch.tensor([[True, False], [True, False], [True, True], [False, True], [False, True]]),
        "max_constraint_error": torch.tensor([[-0.10], [0.25], [-0.05], [0.01], [-0.02]], dtype=torch.float64),
        "reward": torch.tensor([[-1.0], [-2.0], [0.5], [-3.0], [10.0]]),
        "success": _flags(4),
        "violation": _flags(1),
        "physics_error": _flags(),
        "phase_switched": _flags(1, 3),
        "nullspace": {"qp_failed": _flags(1, 2), "braked": _flags(2)},
    }
    nxt.update(next_entries)
    action = torch.arange(2 * T, dtype=torch.float32).reshape(T, 2)
    return TensorDict({"next": TensorDict(nxt, [T]), "action": action}, [T])


def test_episode_stats_of_a_hand_made_episode():
    s = episode_stats(_rollout(), ["a", "b"], 2.5)
    assert s.steps == 5
    assert s.episode_return == pytest.approx(-1.0 - 2.0 + 0.5 - 3.0 + 10.0)  # every step's reward, the first too
    assert s.max_error == pytest.approx(0.25)  # the largest over the episode, not the last step's
    assert s.violated is True  # a violation at step 1 of 5 counts though the episode goes on
    assert s.success is True  # reached at the last step
    assert s.physics_error is False
    assert s.phase_switches == 2  # two switches (a chain C0 -> C1 -> C2), each counted
    assert (s.qp_failed_steps, s.braked_steps) == (2, 1)
    assert s.constraint_max_error == pytest.approx({"a": 0.25, "b": 0.01})
    assert s.final_constraint_error == pytest.approx({"b": -0.02})
    assert s.final_action == [8.0, 9.0]
    assert s.wall_s == 2.5


def test_success_is_the_goal_reached_at_the_end_and_violation_any_step():
    """An episode that started at the goal and left it is no success; a violation at the first step only
    still marks the episode violated."""
    s = episode_stats(_rollout(success=_flags(0), violation=_flags(0)), ["a", "b"], 0.0)
    assert s.success is False and s.violated is True
    s = episode_stats(_rollout(success=_flags(), violation=_flags()), ["a", "b"], 0.0)
    assert s.success is False and s.violated is False


def _stats(ret, violated, success, max_error, qp_failed=0, physics_error=False):
    return EpisodeStats(episode_return=ret, steps=3, success=success, violated=violated, max_error=max_error,
                        physics_error=physics_error, phase_switches=0, wall_s=1.0, qp_failed_steps=qp_failed)


def test_summarize_rates_over_hand_made_episodes():
    stats = [_stats(1.0, True, True, 0.1, qp_failed=2), _stats(2.0, True, False, 0.3),
             _stats(6.0, False, False, None, qp_failed=1, physics_error=True), _stats(-1.0, False, False, -0.2)]
    out = summarize(stats)
    assert out["episodes"] == 4
    assert out["violation_rate"] == pytest.approx(2 / 4)
    assert out["success_rate"] == pytest.approx(1 / 4)
    assert out["max_error"] == pytest.approx(0.3)  # the largest of all episodes (None ones left out)
    assert out["mean_return"] == pytest.approx((1.0 + 2.0 + 6.0 - 1.0) / 4)
    assert out["qp_failed_steps"] == 3 and out["physics_errors"] == 1
    with pytest.raises(ValueError, match="no episodes"):
        summarize([])


def test_split_episodes_ends_each_element_at_its_first_done_of_any_done_entry():
    """A ``[B, T]`` rollout: element 0 done (top-level ``done``) at step 1, element 1 done only through
    a nested done entry at step 2, element 2 never done (all T steps)."""
    from nullspace_rl.evaluation import split_episodes

    b, t = 3, 4
    done = torch.zeros(b, t, 1, dtype=torch.bool)
    done[0, 1] = True
    done[0, 3] = True  # TorchRL's copies after the end
    nested = torch.zeros(b, t, 1, dtype=torch.bool)
    nested[1, 2] = True
    rollout = TensorDict({
        "step": torch.arange(t).expand(b, t).clone(),
        "next": TensorDict({"done": done, "agent": TensorDict({"done": nested}, [b, t])}, [b, t]),
    }, [b, t])
    episodes = split_episodes(rollout)
    assert [e.shape[0] for e in episodes] == [2, 3, 4]
    for e in episodes:
        assert e["step"].tolist() == list(range(e.shape[0]))
