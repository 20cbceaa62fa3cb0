"""Scene drawing of a finite cylinder and validation of the book's corners; the state a physics
error returns to, read from MuJoCo."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from nullspace_rl.envs import EnvConfigError, make_dm_env, make_env
from nullspace_rl.envs.config import load_env_config

F64 = torch.float64


def test_a_finite_cylinder_is_drawn_from_its_base_centre_along_its_axis():
    """A finite cylinder task is the solid ``rho <= r, 0 <= z <= h`` above its centre ``c``: the drawn
    geom's end caps (from MuJoCo's geom frame) are at ``c`` and ``c + h a``."""
    cfg = load_env_config("planar_reach")
    task = cfg["safety"]["phases"]["C0"]["levels"][1][4]
    assert task["type"] == "cylinder"
    task.update(height=0.2)
    env = make_dm_env("planar_reach", cfg)
    named = env.physics.named
    name = f"draw_C0_{task['name']}"
    pos, axis = named.data.geom_xpos[name], named.data.geom_xmat[name].reshape(3, 3)[:, 2]
    radius, half = named.model.geom_size[name][:2]
    c, a = np.asarray(task["center"], dtype=float), np.asarray(task["axis"], dtype=float)
    a = a / np.linalg.norm(a)
    np.testing.assert_allclose(sorted([tuple(pos - half * axis), tuple(pos + half * axis)]),
                               sorted([tuple(c), tuple(c + 0.2 * a)]), atol=1e-9)
    assert (radius, half) == pytest.approx((task["radius"], 0.1))


def test_a_book_corner_outside_the_book_is_refused():
    cfg = load_env_config("panda_book")
    size = np.asarray(cfg["book"]["size"], dtype=float)
    corners = [list(c) for c in cfg["book"]["corners"]]
    corners[0] = [0.0, 0.0, float(0.75 * size[2])]  # beyond the half extent size/2 along z, within size
    with pytest.raises(EnvConfigError, match=re.escape("book.corners[0]") + ".*outside the book"):
        make_dm_env("panda_book", cfg, book={"corners": corners})


def test_a_physics_error_returns_the_state_after_the_previous_step():
    """After three steps of motion, a physics error restores MuJoCo's state (positions, velocities,
    time) to the one after the third step, and the step reports that state."""
    env = make_env("planar_reach")
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.full((env.robot.dof,), 0.5, dtype=F64)
        td = env.step(td)["next"]
    physics = env.physics
    qpos, qvel, time = physics.data.qpos.copy(), physics.data.qvel.copy(), float(physics.data.time)
    assert np.abs(qpos[env.robot.qpos_indices] - np.asarray(env.config["start_q"])).max() > 1e-3  # it moved
    physics.data.qvel[env.robot.qvel_indices[0]] = np.nan
    td["action"] = torch.zeros(env.robot.dof, dtype=F64)
    out = env.step(td)["next"]
    assert out["physics_error"].item() and out["terminated"].item()
    np.testing.assert_allclose(physics.data.qpos, qpos, atol=1e-12)
    np.testing.assert_allclose(physics.data.qvel, qvel, atol=1e-12)
    assert float(physics.data.time) == time
    np.testing.assert_allclose(out["joint_position"].numpy(), qpos[env.robot.qpos_indices], atol=1e-12)
