"""The arm tasks' success: the goal is reached when the distance is below success_distance."""

from __future__ import annotations

import pytest

from nullspace_rl.envs import make_env


def test_a_distance_equal_to_success_distance_is_no_success():
    """``dist < success_distance`` is a success (bonus added, termination); at exactly
    ``success_distance`` the reward is ``−α0·dist`` alone and the episode goes on."""
    env = make_env("planar_reach")
    task, physics = env.dm_env.task, env.physics
    d = task.success_distance
    task.distance = lambda physics: d
    assert task.success(physics) is False
    assert task.get_termination(physics) is None
    assert task.get_reward(physics) == pytest.approx(-task.distance_weight * d)
    task.distance = lambda physics: 0.5 * d
    assert task.success(physics) is True and task.get_termination(physics) == 0.0
    assert task.get_reward(physics) == pytest.approx(-task.distance_weight * 0.5 * d + task.success_bonus)
