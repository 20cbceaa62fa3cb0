"""``episodes.jsonl`` lines: a last line cut short by a stopped process is dropped on resuming, any
other damage is refused by file and line; reading a log refuses every damaged line, the last too."""

from __future__ import annotations

import json

import pytest

from nullspace_rl.evaluation import EpisodeStats
from nullspace_rl.training.episode_log import EpisodeLog, check_logger, read_episodes


def _stats(episode):
    return EpisodeStats(episode_return=-1.0 * episode, steps=3, success=False, violated=False, max_error=0.1,
                        physics_error=False, phase_switches=0, wall_s=0.1, constraint_max_error={"c": 0.1}).as_dict()


def _log(tmp_path, episodes):
    log = EpisodeLog(tmp_path, "csv")
    for episode in range(episodes):
        log.write(episode, _stats(episode), {"loss": 1.0})
    return tmp_path / "episodes.jsonl"


def test_resuming_drops_a_last_line_cut_short_and_keeps_the_episodes_before(tmp_path):
    path = _log(tmp_path, 3)
    path.write_text(path.read_text() + '{"episode": 3, "episode_ret')
    EpisodeLog(tmp_path, "csv", resume_from=3)
    assert [r["episode"] for r in read_episodes(path)] == [0, 1, 2]


def test_resuming_refuses_a_damaged_line_that_is_not_the_last(tmp_path):
    """A line that does not parse followed by whole ones is damage, not a write cut short: refused
    naming the line, and the episodes after it are not silently dropped."""
    path = _log(tmp_path, 3)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text(lines[0] + lines[1][:15] + "\n" + lines[2])
    with pytest.raises(ValueError, match=r"episodes.jsonl, line 2: not a JSON record"):
        EpisodeLog(tmp_path, "csv", resume_from=3)


def test_reading_refuses_a_last_line_cut_short(tmp_path):
    """read_episodes has no resume to excuse a cut-short line: the last line is refused like any other."""
    path = _log(tmp_path, 2)
    path.write_text(path.read_text() + '{"episode": 2, "ep')
    with pytest.raises(ValueError, match=r"episodes.jsonl, line 3: not a JSON record"):
        read_episodes(path)


def test_reading_returns_every_record_in_order(tmp_path):
    path = _log(tmp_path, 3)
    records = read_episodes(path)
    assert [r["episode"] for r in records] == [0, 1, 2]
    assert records[2]["episode_return"] == -2.0 and records[2]["losses"] == {"loss": 1.0}


def test_resuming_after_zero_episodes_without_a_log_starts_one(tmp_path):
    """A first start, with no ``episodes.jsonl`` yet, writes its first record to a new file."""
    log = EpisodeLog(tmp_path, "csv")
    log.write(0, _stats(0), {})
    assert json.loads((tmp_path / "episodes.jsonl").read_text())["episode"] == 0


def test_the_csv_logger_is_accepted():
    check_logger("csv")


def test_the_tensorboard_logger_needs_its_package():
    """``tensorboard`` is accepted where the package imports, else refused naming the extra to install."""
    try:
        import torch.utils.tensorboard  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match=r"logger=tensorboard needs the tensorboard package"):
            check_logger("tensorboard")
    else:
        check_logger("tensorboard")


def test_an_unknown_logger_is_refused_by_name():
    with pytest.raises(ValueError, match=r"logger: unknown logger 'wandb'"):
        check_logger("wandb")
