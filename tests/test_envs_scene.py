"""The drawn scene geometry, read back from the compiled models, matches the configuration."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch

from nullspace_rl.envs import EnvConfigError, build_phases, load_env_config, make_dm_env, make_env

F64 = torch.float64


@pytest.fixture(scope="module")
def envs():
    return {name: make_env(name) for name in ("planar_reach", "panda_reach", "panda_book")}


def _geom(env, name):
    model = env.physics.model.ptr
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    assert gid >= 0, name
    data = env.physics.data.ptr
    return model, data, gid


def _tasks(env, phase="C0"):
    return {t["name"]: t for level in env.safety_config["phases"][phase]["levels"] for t in level}


def test_scene_elements_are_visual_only(envs):
    """Every geom that is not part of the robot asset generates no contacts."""
    for env in envs.values():
        model = env.physics.model.ptr
        robot_bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in env.robot.link_names}
        robot_bodies.add(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base"))
        scene = [g for g in range(model.ngeom) if model.geom_bodyid[g] not in robot_bodies]
        assert scene
        for g in scene:
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0, model.geom(g).name


def test_planar_planes_cylinders_goal(envs):
    env = envs["planar_reach"]
    tasks = _tasks(env)
    draw = env.config["scene"]["constraints"]
    for name in ("back_plane", "front_plane", "left_plane", "right_plane"):
        model, data, g = _geom(env, f"draw_C0_{name}")
        n = np.asarray(tasks[name]["normal"])
        np.testing.assert_allclose(data.geom_xpos[g], tasks[name]["offset"] * n, atol=1e-12)  # centre (0, 0, 0)
        np.testing.assert_allclose(data.geom_xmat[g].reshape(3, 3)[:, 2], n, atol=1e-12)
        np.testing.assert_allclose(model.geom_size[g], [*draw["plane_half_size"], draw["plane_half_thickness"]])
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and model.geom_rgba[g, 3] < 1
    # the four walls at +-0.6 m
    xs = sorted(float(np.abs(_geom(env, f"draw_C0_{n}")[1].geom_xpos[_geom(env, f"draw_C0_{n}")[2]]).max())
                for n in ("back_plane", "front_plane", "left_plane", "right_plane"))
    np.testing.assert_allclose(xs, [0.6] * 4)
    for name, center in (("obstacle_1", (0.3, 0.2)), ("obstacle_2", (0.2, -0.1)), ("obstacle_3", (0.4, -0.4))):
        model, data, g = _geom(env, f"draw_C0_{name}")
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        np.testing.assert_allclose(data.geom_xpos[g][:2], center)
        assert model.geom_size[g, 0] == pytest.approx(0.1) == tasks[name]["radius"]
        np.testing.assert_allclose(data.geom_xmat[g].reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-12)
    model = env.physics.model.ptr
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "goal")
    np.testing.assert_allclose(env.physics.data.site_xpos[sid], [-0.2, -0.5, 0.0])
    assert model.site_size[sid, 0] == pytest.approx(env.config["reward"]["success_distance"])


def test_panda_reach_box_base_and_reset_point(envs):
    env = envs["panda_reach"]
    env.reset()
    tasks = _tasks(env)
    expected = {"down_plane": (0, 0, 0.7), "up_plane": (0, 0, 1.3), "left_plane": (-0.3, 0, 1.0),
                "right_plane": (0.3, 0, 1.0), "back_plane": (0, -0.3, 1.0), "front_plane": (0, 0.3, 1.0)}
    for name, pos in expected.items():
        model, data, g = _geom(env, f"draw_C0_{name}")
        np.testing.assert_allclose(data.geom_xpos[g], pos, atol=1e-12)
        np.testing.assert_allclose(data.geom_xmat[g].reshape(3, 3)[:, 2], tasks[name]["normal"], atol=1e-12)
        np.testing.assert_allclose(model.geom_size[g][:2], [0.3, 0.3])
    model = env.physics.model.ptr
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    np.testing.assert_allclose(env.physics.data.xpos[base], env.config["robot"]["base"]["pos"])
    np.testing.assert_allclose(env.physics.data.xmat[base].reshape(3, 3)[:, 0], [-1, 0, 0], atol=1e-12)  # 180 deg
    # the reset end effector and the goal lie inside the workspace box
    ee = env.physics.named.data.site_xpos["ee"]
    for p in (ee, np.asarray(env.config["goal"])):
        assert -0.3 < p[0] < 0.3 and -0.3 < p[1] < 0.3 and 0.7 < p[2] < 1.3
    np.testing.assert_allclose(ee, [0.152, 0.0, 0.880], atol=2e-3)
    model, data, g = _geom(env, "table")
    table = env.config["scene"]["table"]
    np.testing.assert_allclose(data.geom_xpos[g], table["pos"])
    np.testing.assert_allclose(model.geom_size[g], table["half_size"])
    assert data.geom_xpos[g][2] + model.geom_size[g][2] == pytest.approx(env.config["robot"]["base"]["pos"][2])


def test_book_cuboids_lines_cabinet(envs):
    env = envs["panda_book"]
    for phase, name in (("C0", "c0_cuboid"), ("C1", "c1_cuboid")):
        spec = _tasks(env, phase)[name]
        model, data, g = _geom(env, f"draw_{phase}_{name}")
        lo, hi = np.asarray(spec["lower"]), np.asarray(spec["upper"])
        np.testing.assert_allclose(data.geom_xpos[g], (lo + hi) / 2)
        np.testing.assert_allclose(model.geom_size[g], (hi - lo) / 2)
    np.testing.assert_allclose(_tasks(env, "C0")["c0_cuboid"]["upper"], [0.2, 0.2, 0.9])
    np.testing.assert_allclose(_tasks(env, "C1")["c1_cuboid"]["lower"], [-0.2, -0.45, 0.56])
    for i, (y, z) in enumerate(env.config["target_lines"]):
        model, data, g = _geom(env, f"target_line_{i}")
        np.testing.assert_allclose(data.geom_xpos[g], [0.0, y, z], atol=1e-12)
        np.testing.assert_allclose(np.abs(data.geom_xmat[g].reshape(3, 3)[:, 2]), [1, 0, 0], atol=1e-12)
    # cabinet: shelf tops at their heights, side panels' inner faces at x = +-0.32, back at y = -0.72
    cab = env.config["scene"]["cabinet"]
    t = cab["board_half_thickness"]
    for k, h in enumerate(cab["shelf_heights"]):
        model, data, g = _geom(env, f"cabinet_shelf_{k}")
        assert data.geom_xpos[g][2] + model.geom_size[g][2] == pytest.approx(h)
        np.testing.assert_allclose(data.geom_xpos[g][:2], [0.0, -0.4], atol=1e-12)
    for side in ("left", "right"):
        model, data, g = _geom(env, f"cabinet_side_{side}")
        assert abs(data.geom_xpos[g][0]) - t == pytest.approx(0.32)
    model, data, g = _geom(env, "cabinet_back")
    assert data.geom_xpos[g][1] + t == pytest.approx(-0.72)


def test_book_is_held_as_configured(envs):
    env = envs["panda_book"]
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    book = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "book")
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand")
    assert model.body_parentid[book] == hand and model.body_jntnum[book] == 0  # welded to the hand
    assert model.body_mass[book] == pytest.approx(0.453)
    np.testing.assert_allclose(model.body_pos[book], [0.0, 0.0, 0.08])
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "book")
    np.testing.assert_allclose(model.geom_size[g] * 2, [0.032, 0.14, 0.20])
    for i, c in enumerate(env.config["book"]["corners"]):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"book_corner_{i}")
        np.testing.assert_allclose(model.site_pos[sid], c)
        assert model.site_bodyid[sid] == book
    # book x axis in the hand frame = the C1 alignment task's local axis
    rot_hand = data.xmat[hand].reshape(3, 3)
    rot_book = data.xmat[book].reshape(3, 3)
    align = _tasks(env, "C1")["book_x_along_world_x"]
    np.testing.assert_allclose(rot_hand.T @ rot_book[:, 0], align["local_axis"], atol=1e-12)


def test_book_reset_pose(envs):
    """Upright, world-aligned book; end effector inside C0 with margin; not yet switched to C1; every
    C0 constraint and the controller joint limits satisfied."""
    env = envs["panda_book"]
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    book = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "book")
    np.testing.assert_allclose(data.xmat[book].reshape(3, 3), np.eye(3), atol=1e-3)
    ee = env.physics.named.data.site_xpos["ee"]
    np.testing.assert_allclose(ee, [0.0, 0.02, 0.55], atol=1e-3)
    lo, hi = np.array([-0.2, -0.1, 0.0]), np.array([0.2, 0.2, 0.9])
    assert np.all(ee - lo > 0.1) and np.all(hi - ee > 0.1)
    corners = np.array([env.physics.named.data.site_xpos[f"book_corner_{i}"] for i in range(4)])
    height = env.safety_config["switches"][0]["condition"]["of"][0]["height"]
    assert not np.all(corners[:, 2] > height)  # the switch to C1 cannot fire yet
    q = torch.tensor(env.config["start_q"], dtype=F64)
    lim = env.robot.limits
    assert torch.all(q - lim.position_lower > 0.3) and torch.all(lim.position_upper - q > 0.3)
    built = build_phases(env.robot, env.safety_config, env.config["control_timestep"])
    state = env.robot.state(q)
    for level in built["C0"]:
        for task in level:
            if not task.equality:
                assert task.error(state).max() <= 0.0, task.name


def _with_task(name, phase, level, index, **values):
    cfg = load_env_config(name)
    cfg["safety"]["phases"][phase]["levels"][level][index].update(values)
    return cfg


def _with_extra_task(name, phase, level, task):
    cfg = load_env_config(name)
    cfg["safety"]["phases"][phase]["levels"][level].append(task)
    return cfg


BAD_SCENE = {
    # case: (name, cfg, overrides, the config key the message must name)
    "box lower above upper": ("panda_book", _with_task("panda_book", "C1", 1, 0, lower=[0.2, -0.45, 0.56],
                                                       upper=[-0.2, 0.2, 0.8]), {}, "safety.phases.C1.levels[1][0]"),
    "negative cylinder radius": ("planar_reach", _with_task("planar_reach", "C0", 1, 4, radius=-0.1), {},
                                 "safety.phases.C0.levels[1][4].radius"),
    "negative sphere radius": ("planar_reach", _with_extra_task("planar_reach", "C0", 1, {
        "type": "sphere", "name": "ball", "points": "ee", "center": [0.3, 0.2, 0.0], "radius": -0.1}), {},
        "safety.phases.C0.levels[1][7].radius"),
    "negative table half size": ("panda_reach", None, {"scene": {"table": {"half_size": [0.35, -0.4, 0.25]}}},
                                 "scene.table.half_size"),
    "negative target line radius": ("panda_book", None, {"scene": {"target_line": {"radius": -0.004}}},
                                    "scene.target_line.radius"),
    "book mass not a number": ("panda_book", None, {"book": {"mass": "heavy"}}, "book.mass"),
    "base yaw not a number": ("panda_book", None, {"robot": {"base": {"yaw_deg": "ninety"}}}, "robot.base.yaw_deg"),
    "cabinet width not a number": ("panda_book", None, {"scene": {"cabinet": {"half_width": "wide"}}},
                                   "scene.cabinet.half_width"),
    "colour of an unknown phase": ("panda_book", None, {"scene": {"constraints": {"phase_rgba": {"C2": [1, 0, 0, 1]}}}},
                                   "scene.constraints.phase_rgba.C2"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENE))
def test_bad_scene_value_is_refused_naming_its_key(case):
    name, cfg, overrides, key = BAD_SCENE[case]
    with pytest.raises(EnvConfigError, match=re.escape(key)):
        make_dm_env(name, cfg, **overrides)



FRAMES = """
from nullspace_rl.envs import make_env
physics = make_env("planar_reach").physics
print(physics.model.vis.global_.offwidth, physics.model.vis.global_.offheight)
frame = physics.render(height=600, width=800, camera_id=0)
print(frame.shape, frame.std() > 0)
pixels = make_env("planar_reach", env_kwargs={"from_pixels": True, "pixels_only": False,
                                              "render_kwargs": {"width": 800, "height": 600, "camera_id": 0}})
print(tuple(pixels.reset()["pixels"].shape), flush=True)
"""


def test_a_frame_wider_than_mujocos_default_framebuffer_renders():
    """The scenes are built in code, so there is no XML in which to enlarge MuJoCo's 640 × 480
    offscreen framebuffer: it is made 1920 × 1080, and an 800 × 600 frame renders, through
    ``physics.render`` and through ``from_pixels`` (in a process of its own, as the render script
    runs: OpenGL contexts are not shared with the test process)."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    done = subprocess.run([sys.executable, "-c", FRAMES], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:3] == ["1920 1080", "(600, 800, 3) True", "(600, 800, 3)"]
