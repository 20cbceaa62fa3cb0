"""train(): the step named when an action is not finite, the seed's range, and the run summary's rates."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import pytest
import torch

from test_training import config
from nullspace_rl.training import TrainingError, loop, train
from nullspace_rl.training.loop import check_run_settings
from nullspace_rl.training.provenance import read_run_info
from nullspace_rl.training.episode_log import read_episodes


def test_a_non_finite_action_later_in_the_episode_is_named_by_its_step(tmp_path, monkeypatch):
    """The policy's action turns NaN at its third call: the run stops naming episode 0, step 2 (counted from 0)."""

    real = loop.make_agent

    def agent_turning_nan(*args, **kwargs):
        agent = real(*args, **kwargs)
        explore, calls = agent.explore, []

        def nan_from_the_third(td):
            td = explore(td)
            calls.append(1)
            if len(calls) >= 3:
                td["action"] = torch.full_like(td["action"], float("nan"))
            return td

        agent.explore = nan_from_the_third
        return agent

    monkeypatch.setattr(loop, "make_agent", agent_turning_nan)
    with pytest.raises(TrainingError, match=r"^episode 0, step 2: the policy's action is not finite"):
        train(config("train.episodes=1"), tmp_path)


@pytest.mark.parametrize("seed", [0, 64, 2**31, 2**32 - 1])
def test_every_seed_numpy_takes_is_accepted(seed):
    """Seeds in [0, 2**32) pass the run's checks, the largest one included."""

    check_run_settings(config(f"seed={seed}"))


@pytest.mark.parametrize("seed", [2**32, 2**33, -1])
def test_a_seed_outside_numpys_range_is_refused(seed):
    """A seed of 2**32 or more (or below 0) is refused by name before anything runs."""

    with pytest.raises(TrainingError, match=r"seed must lie in \[0, 2\*\*32\)"):
        check_run_settings(config(f"seed={seed}"))


def test_the_summary_rates_are_over_the_last_20_episodes_and_over_all(tmp_path, monkeypatch):
    """success_rate_last20 is the success fraction of the last 20 episodes, violation_rate that of all of them."""

    real = loop.episode_stats
    played = []

    def stats(*args, **kwargs):
        s = real(*args, **kwargs)
        i = len(played)
        played.append(i)
        # episode 0 succeeds (outside the last 20 of 21), episodes 2, 3 and 4 succeed; 1 and 20 violate
        return dataclasses.replace(s, success=i in (0, 2, 3, 4), violated=i in (1, 20))

    monkeypatch.setattr(loop, "episode_stats", stats)
    summary = train(config("train.episodes=21", "episode.max_policy_steps=2", "++algo.updates_per_episode=1"), tmp_path)
    assert len(played) == 21 and summary["episodes"] == 21
    assert summary["success_rate_last20"] == pytest.approx(3 / 20)
    assert summary["violation_rate"] == pytest.approx(2 / 21)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert [r["success"] for r in read_episodes(tmp_path / "episodes.jsonl")].count(True) == 4


def test_the_run_uses_the_configured_number_of_torch_threads(tmp_path, monkeypatch):
    """torch_threads is applied to torch before the run builds anything (recorded here, not applied)."""
    set_to = []
    monkeypatch.setattr(torch, "set_num_threads", set_to.append)
    train(config("train.episodes=1", "torch_threads=3"), tmp_path)
    assert set_to[:1] == [3]


def test_each_episode_handed_to_the_update_marks_its_first_step(tmp_path, monkeypatch):
    """The rollouts carry InitTracker's is_init (what resets the OU noise): True at each episode's first step only."""

    real, seen = loop.make_agent, []

    def recording(*args, **kwargs):
        agent = real(*args, **kwargs)
        update = agent.update

        def record(played):
            seen.append(played["is_init"].reshape(-1).tolist())
            return update(played)

        agent.update = record
        return agent

    monkeypatch.setattr(loop, "make_agent", recording)
    train(config("train.episodes=2", "episode.max_policy_steps=3"), tmp_path)
    assert seen == [[True, False, False], [True, False, False]]


def test_a_finished_run_resumed_with_its_own_length_plays_nothing_and_finishes_again(tmp_path):
    """resume=true with train.episodes equal to the episodes done: accepted, no episode is played, the summary is rewritten."""
    first = train(config("train.episodes=2"), tmp_path)
    log = (tmp_path / "episodes.jsonl").read_text()
    again = train(config("train.episodes=2", "resume=true"), tmp_path)
    assert again["episodes"] == 2 and again["success_rate_last20"] == first["success_rate_last20"]
    assert (tmp_path / "episodes.jsonl").read_text() == log
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0, 2]
    assert json.loads((tmp_path / "summary.json").read_text()) == again


def test_an_episode_ends_at_its_first_done_step(tmp_path):
    """One env at a time: the rollout stops at the episode's end (here a success at the first step), not at max_policy_steps."""
    summary = train(config("train.episodes=2", "env.reward.success_distance=10.0"), tmp_path)
    records = read_episodes(tmp_path / "episodes.jsonl")
    assert [(r["steps"], r["success"]) for r in records] == [(1, True), (1, True)]
    assert summary["success_rate_last20"] == 1.0


def test_episodes_played_together_share_the_play_time_equally(tmp_path, monkeypatch):
    """With parallel_episodes=2 each episode's wall_s is half the batch's play plus its own update (a clock ticking 1 s a call)."""
    ticks = iter(range(10**6))
    monkeypatch.setattr(loop, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    summary = train(config("train.episodes=2", "train.parallel_episodes=2", "episode.max_policy_steps=3"), tmp_path)
    # play: 1 tick over 2 episodes; each update: 1 tick
    assert [r["wall_s"] for r in read_episodes(tmp_path / "episodes.jsonl")] == [1.5, 1.5]
    assert summary["wall_s"] == 3.0


def test_a_run_resumed_over_records_without_newer_fields_still_sums_them(tmp_path):
    """Records written before physics_error and qp_failed_steps existed count as 0 in the summary of a resumed run."""
    train(config("train.episodes=1"), tmp_path)
    log = tmp_path / "episodes.jsonl"
    old = [{k: v for k, v in json.loads(line).items() if k not in ("physics_error", "qp_failed_steps")}
           for line in log.read_text().splitlines()]
    log.write_text("".join(json.dumps(r) + "\n" for r in old))
    summary = train(config("train.episodes=2", "resume=true"), tmp_path)
    assert summary["episodes"] == 2
    assert summary["physics_errors"] == 0 and summary["qp_failed_steps"] == 0
