"""Rewards (eq. 10, 11 without the constraint term) against MuJoCo's site positions; success bonus and
termination at configurations constructed numerically (IK)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nullspace_rl.envs import make_env, solve_site_ik

F64 = torch.float64


@pytest.fixture(scope="module")
def envs():
    return {name: make_env(name) for name in ("planar_reach", "panda_reach", "panda_book")}


def _expected_distance(env) -> float:
    xpos = env.physics.named.data.site_xpos
    if env.name == "panda_book":
        lines = np.asarray(env.config["target_lines"])
        corners = np.array([xpos[f"book_corner_{i}"] for i in range(4)])
        return float(np.linalg.norm(corners[:, 1:] - lines, axis=1).sum())
    goal = np.asarray(env.config["goal"])
    return float(np.linalg.norm(xpos["ee"][: goal.shape[0]] - goal))


def _step(env, td, action):
    td = td.clone()
    td["action"] = torch.as_tensor(action, dtype=F64)
    return env.step(td)["next"]


@pytest.mark.parametrize("name", ["planar_reach", "panda_reach", "panda_book"])
def test_reward_is_minus_alpha0_distance(envs, name):
    env = envs[name]
    alpha0 = env.config["reward"]["distance_weight"]
    td = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(6):
        action = rng.uniform(-0.5, 0.5, env.robot.dof) * env.robot.limits.velocity.numpy()
        td = _step(env, td, action)
        dist = _expected_distance(env)
        assert dist > env.config["reward"]["success_distance"]
        assert td["reward"].item() == pytest.approx(-alpha0 * dist, rel=1e-12, abs=1e-12)
        assert not td["done"].item() and not td["terminated"].item() and not td["truncated"].item()
    # The goal-related observation is what the reward measures.
    key = "corner_error" if name == "panda_book" else "goal_error"
    err = td[key].numpy()
    sites = env.physics.named.data.site_xpos
    if name == "panda_book":
        assert np.linalg.norm(err.reshape(4, 2), axis=1).sum() == pytest.approx(_expected_distance(env))
        corners = np.array([sites[f"book_corner_{i}"][1:] for i in range(4)])  # (y, z) of each corner
        np.testing.assert_allclose(err.reshape(4, 2), corners - np.asarray(env.config["target_lines"]), atol=1e-6)
    else:
        assert np.linalg.norm(err) == pytest.approx(_expected_distance(env))
        goal = np.asarray(env.config["goal"])
        np.testing.assert_allclose(err, sites["ee"][: goal.size] - goal, atol=1e-6)  # the error's sign: ee − goal


def _success_pose(env) -> np.ndarray:
    robot = env.robot
    model = env.physics.model.ptr
    lo, hi = robot.limits.position_lower.numpy(), robot.limits.position_upper.numpy()
    if env.name == "panda_book":
        corners = np.asarray(env.config["book"]["corners"])
        lines = np.asarray(env.config["target_lines"])
        # the book upright at x = 0, its corners on their lines (the book frame is world-aligned there)
        targets = np.column_stack([np.zeros(4), lines])
        center = targets.mean(axis=0)
        np.testing.assert_allclose(targets - center, corners, atol=1e-12)
        guess = [0.065, 0.346, 0.121, -1.186, 1.764, 3.323, 2.119]  # documented in conf/env/panda_book.yaml
        sites = [f"book_corner_{i}" for i in range(4)]
    else:
        goal = np.zeros(3)
        goal[: len(env.config["goal"])] = env.config["goal"]
        targets, sites, guess = [goal], ["ee"], env.config["start_q"]
    result = solve_site_ik(model, sites, targets, guess, robot.qpos_indices, robot.qvel_indices, lo, hi,
                           posture_weight=0.1)
    assert result.error < 1e-4, result  # reachable within the controller's joint limits
    return result.q


@pytest.mark.parametrize("name", ["planar_reach", "panda_reach", "panda_book"])
def test_success_bonus_and_termination(envs, name):
    env = envs[name]
    cfg = env.config["reward"]
    q = _success_pose(env)
    td = env.reset()
    physics = env.physics
    physics.data.qpos[env.robot.qpos_indices] = q
    physics.data.qvel[:] = 0.0
    physics.forward()
    out = _step(env, td, np.zeros(env.robot.dof))
    dist = _expected_distance(env)
    assert dist < cfg["success_distance"]
    assert out["reward"].item() == pytest.approx(-cfg["distance_weight"] * dist + cfg["success_bonus"], abs=1e-9)
    assert out["done"].item() and out["terminated"].item()
    assert not out["truncated"].item() and not out["physics_error"].item()
    # A rollout stops there (success is a termination).
    td0 = env.reset()
    physics.data.qpos[env.robot.qpos_indices] = q
    physics.forward()
    zero = torch.zeros(env.robot.dof, dtype=F64)
    roll = env.rollout(5, policy=lambda td: td.set("action", zero), auto_reset=False, tensordict=td0)
    assert roll.shape[0] == 1 and roll["next", "terminated"].all()
