"""``EpisodeLog``: every per-episode scalar of ``episodes.jsonl`` also reaches the CSV logger
(docs/training.md: "the same per-episode scalars"), and a resume keeps exactly the episodes before it."""

from __future__ import annotations

import json

import pytest

from nullspace_rl.evaluation import EpisodeStats
from nullspace_rl.training.episode_log import EpisodeLog, read_episodes


def _stats(episode):
    return EpisodeStats(
        episode_return=-10.0 - episode, steps=7 + episode, success=episode % 2 == 1, violated=True,
        max_error=0.05 * (episode + 1), physics_error=episode == 1, phase_switches=1, wall_s=0.5,
        qp_failed_steps=2 * episode, braked_steps=episode, final_action=[0.1, -0.2],
        constraint_max_error={"c1_top": 0.01 * (episode + 1), "left_plane": -0.2},
        final_constraint_error={"c1_top": 0.0},
    ).as_dict()


#: Every number of an episode's record (its mappings and lists aside).
SCALARS = [key for key, value in _stats(0).items() if isinstance(value, (bool, int, float))]


def _rows(path):
    """``[(step, value), ...]`` of a CSV scalar file."""
    return [tuple(float(x) for x in row.split(",")) for row in path.read_text().split()]


def _flat(rows):
    return [x for row in rows for x in row]


def test_every_episode_scalar_constraint_error_and_loss_reaches_the_csv_logger(tmp_path):
    log = EpisodeLog(tmp_path, "csv")
    for episode in range(2):
        log.write(episode, _stats(episode), {"loss_critic": 0.25 + episode, "loss_actor": -1.5})
    scalars = tmp_path / "logs" / "train" / "scalars"
    for key in SCALARS:
        expected = [(float(e), float(_stats(e)[key])) for e in range(2)]
        assert _flat(_rows(scalars / f"{key}.csv")) == pytest.approx(_flat(expected)), key
    assert _flat(_rows(scalars / "max_error" / "c1_top.csv")) == pytest.approx(_flat([(0.0, 0.01), (1.0, 0.02)]))
    assert _flat(_rows(scalars / "max_error" / "left_plane.csv")) == pytest.approx(_flat([(0.0, -0.2), (1.0, -0.2)]))
    assert _flat(_rows(scalars / "loss_critic.csv")) == pytest.approx(_flat([(0.0, 0.25), (1.0, 1.25)]))
    assert _flat(_rows(scalars / "loss_actor.csv")) == pytest.approx(_flat([(0.0, -1.5), (1.0, -1.5)]))
    records = read_episodes(tmp_path / "episodes.jsonl")
    assert [r["episode"] for r in records] == [0, 1] and records[1]["losses"] == {"loss_critic": 1.25, "loss_actor": -1.5}


def test_an_episode_without_an_active_constraint_logs_no_max_error(tmp_path):
    log = EpisodeLog(tmp_path, "csv")
    log.write(0, {**_stats(0), "max_error": None, "constraint_max_error": {}}, {})
    scalars = tmp_path / "logs" / "train" / "scalars"
    assert not (scalars / "max_error.csv").exists() and (scalars / "steps.csv").is_file()
    assert json.loads((tmp_path / "episodes.jsonl").read_text())["max_error"] is None


def test_resuming_after_k_episodes_keeps_episodes_before_k_only(tmp_path):
    log = EpisodeLog(tmp_path, "csv")
    for episode in range(4):
        log.write(episode, _stats(episode), {"loss": float(episode)})
    EpisodeLog(tmp_path, "csv", resume_from=2)
    assert [r["episode"] for r in read_episodes(tmp_path / "episodes.jsonl")] == [0, 1]
    for csv in (tmp_path / "logs").glob("**/scalars/**/*.csv"):
        assert [int(step) for step, _ in _rows(csv)] == [0, 1], csv
    EpisodeLog(tmp_path, "csv")  # a fresh start (resume_from 0) keeps nothing
    path = tmp_path / "episodes.jsonl"
    assert not path.exists() or read_episodes(path) == []


@pytest.mark.parametrize("damage", ["cut", "deleted", "garbled"])
def test_a_resume_rewrites_the_csv_scalars_of_the_episodes_it_keeps_from_the_checked_log(tmp_path, damage):
    """A CSV row cut short, deleted or garbled (by a stop, or by hand) does not outlive a resume: the
    kept episodes' rows are written again from ``episodes.jsonl``, as the logger wrote them."""
    log = EpisodeLog(tmp_path, "csv")
    for episode in range(3):
        log.write(episode, _stats(episode), {"loss_value": 0.5 + episode})
    scalars = tmp_path / "logs" / "train" / "scalars"
    intact = {p: p.read_text() for p in scalars.rglob("*.csv")}
    kept = {p: "".join(text.splitlines(keepends=True)[:2]) for p, text in intact.items()}  # episodes 0 and 1
    victim = scalars / "episode_return.csv"
    rows = victim.read_text().splitlines(keepends=True)
    victim.write_text({"cut": rows[0] + rows[1][:5], "deleted": "".join(rows[1:]), "garbled": "xx,1\n" + "".join(rows)}[damage])
    EpisodeLog(tmp_path, "csv", resume_from=2)
    assert {p: p.read_text() for p in scalars.rglob("*.csv")} == kept
