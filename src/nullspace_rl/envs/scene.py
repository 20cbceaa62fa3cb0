"""Scene MJCF models: a shipped robot asset plus visual-only scene elements (dm_control PyMJCF).

The robot asset (``nullspace_rl.robot.asset_path``) is loaded as the root model, and scene elements
are added to its worldbody, so every name stays unprefixed (``ee``, ``joint1``, ``goal``, ...).

**Everything added is visual only** (``contype = conaffinity = 0``): workspace planes, obstacles,
cuboids, the table, the cabinet and the held book generate no contacts. The constraints of the
safety stack, not contacts, keep the robot away; so a baseline without those constraints is
*measured* violating them (the monitor reads the simulator state) rather than being stopped by a
collision. Gravity on the book is compensated like the arm's links (``gravcomp = 1``).

**Drawing the constraints.** The geometry of the constraints is not repeated in the scene config: it
is read from the safety stacks (``safety.phases.<phase>.levels``), so what is drawn is what the
controller and the monitor use. Every ``plane``, ``cylinder``, ``box`` and ``sphere`` task of every
phase gets a geom named ``draw_<phase>_<task name>`` (spheres: ``..._<k>``):

- plane ``n·p ≥ d``: a thin box of half-size ``(h_u, h_v, t)`` (``scene.constraints.plane_half_size``,
  ``plane_half_thickness``), centred at the projection of ``scene.constraints.center`` onto the plane,
  its z axis along ``n``; its x axis is horizontal (``z × n``, or world x when ``n`` is vertical);
- cylinder: radius ``r`` along its axis, half-height ``h/2`` (finite) or
  ``scene.constraints.cylinder_half_height`` centred at ``center`` (infinite);
- box: the cuboid ``lower ≤ p ≤ upper`` itself; sphere: the sphere(s).

Colours: ``scene.constraints.phase_rgba[<phase>]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from dm_control import mjcf

from nullspace_rl.envs.config import require
from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.robot import RobotModelError, asset_path

_VISUAL = {"contype": 0, "conaffinity": 0}
_DEFAULT_RGBA = (0.3, 0.5, 1.0, 0.2)


# --------------------------------------------------------------------------------------------- helpers
def yaw_quat(yaw_deg: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw_deg`` degrees about the world z axis."""
    half = math.radians(float(yaw_deg)) / 2.0
    return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])


def float_array(value) -> np.ndarray:
    """``value`` (a number, or lists of numbers) as a float64 array; ValueError for anything else,
    strings included, which numpy would parse (``"0.01"`` would then stay a string in the config)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":  # "U": strings, "b": flags, "O": ragged or mixed
        raise ValueError(f"expected numbers, got {value!r}")
    return arr.astype(np.float64)


def _vec(value, n: int, key: str, positive: bool = False) -> np.ndarray:
    """``value`` as ``n`` finite floats (each ``> 0`` if ``positive``), or an error naming ``key``."""
    try:
        arr = float_array(value).reshape(-1)
    except (TypeError, ValueError):
        raise EnvConfigError(f"{key}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise EnvConfigError(f"{key}: expected {n} finite numbers, got {value!r}")
    if positive and not np.all(arr > 0):
        raise EnvConfigError(f"{key}: expected {n} positive numbers, got {value!r}")
    return arr


def scalar(value, key: str, positive: bool = False) -> float:
    """``value`` as a finite float (``> 0`` if ``positive``), or an error naming ``key`` (``True`` and
    ``False`` are not numbers here)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):  # float("0.01") would pass, and stay a string in the config
        raise EnvConfigError(f"{key}: expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise EnvConfigError(f"{key}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or (positive and not v > 0):
        raise EnvConfigError(f"{key}: expected a finite{' positive' if positive else ''} number, got {value!r}")
    return v


def plane_frame(normal, offset: float, center) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(pos, x axis, y axis)`` of the box drawing the plane ``n·p = d`` (see the module docstring)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    c = np.asarray(center, dtype=np.float64)
    pos = c - (n @ c - float(offset)) * n
    if abs(n[2]) < 0.9:
        u = np.cross([0.0, 0.0, 1.0], n)
    else:
        u = np.array([1.0, 0.0, 0.0]) - n[0] * n
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    return pos, u, v


def look_at(pos, target) -> np.ndarray:
    """``xyaxes`` of a camera at ``pos`` looking at ``target`` (image up as close to world z as possible)."""
    f = np.asarray(target, dtype=np.float64) - np.asarray(pos, dtype=np.float64)
    norm = np.linalg.norm(f)
    if not norm > 0:
        raise EnvConfigError("scene.camera: pos and target must differ")
    f = f / norm
    up = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    return np.concatenate([right, np.cross(right, f)])


#: The offscreen framebuffer of a scene (width, height): frames up to this size, through
#: ``from_pixels`` or ``env.physics.render``; MuJoCo's default, 640 × 480, would refuse an 800 px one.
#: It is only allocated when the scene is first rendered.
OFFSCREEN_SIZE = (1920, 1080)


def new_scene(robot_asset: str, model_name: str) -> mjcf.RootElement:
    """The shipped robot asset as the root of a new scene model, with an offscreen framebuffer of at
    least :data:`OFFSCREEN_SIZE`."""
    try:
        path = asset_path(robot_asset)
    except (RobotModelError, TypeError) as exc:
        raise EnvConfigError(f"robot.asset: {exc}") from None
    model = mjcf.from_path(path)
    model.model = model_name
    visual = model.visual.get_children("global")
    visual.offwidth = max(visual.offwidth or 640, OFFSCREEN_SIZE[0])
    visual.offheight = max(visual.offheight or 480, OFFSCREEN_SIZE[1])
    return model


def place_base(model: mjcf.RootElement, base: Mapping | None) -> None:
    """Move the robot's ``base`` body to ``base.pos``, turned by ``base.yaw_deg`` about world z."""
    if not base:
        return
    body = model.find("body", "base")
    if body is None:
        raise EnvConfigError("robot.base: the robot asset has no body named 'base' to place")
    if "pos" in base:
        body.pos = _vec(base["pos"], 3, "robot.base.pos")
    if "yaw_deg" in base:
        body.quat = yaw_quat(scalar(base["yaw_deg"], "robot.base.yaw_deg"))
        body.axisangle = None
        body.euler = None


def add_view(model: mjcf.RootElement, scene: Mapping) -> None:
    """Light, camera ``overview`` (at ``pos`` looking at ``target``) and an optional visual floor at z = 0."""
    light = scene.get("light")
    if light:
        model.worldbody.add(
            "light", name="light", pos=_vec(light["pos"], 3, "scene.light.pos"),
            dir=_vec(light["dir"], 3, "scene.light.dir"), directional="true",
        )
    cam = scene.get("camera")
    if cam:
        pos = _vec(cam["pos"], 3, "scene.camera.pos")
        target = _vec(cam["target"], 3, "scene.camera.target")
        model.worldbody.add("camera", name="overview", pos=pos, xyaxes=look_at(pos, target))
    floor = scene.get("floor")
    if floor:
        model.worldbody.add(
            "geom", name="floor", type="plane", size=[*_vec(floor["half_size"], 2, "scene.floor.half_size", positive=True), 0.1],
            rgba=_vec(floor["rgba"], 4, "scene.floor.rgba"), **_VISUAL,
        )


def add_box(parent, name: str, pos, half_size, rgba, key: str, **attrs):
    return parent.add(
        "geom", name=name, type="box", pos=_vec(pos, 3, f"{key}.pos"),
        size=_vec(half_size, 3, f"{key}.half_size", positive=True), rgba=_vec(rgba, 4, f"{key}.rgba"),
        **_VISUAL, **attrs,
    )


def add_goal_marker(model: mjcf.RootElement, goal, radius: float, rgba) -> None:
    """Site ``goal``: a sphere of the success radius at the goal (a 2-D goal is drawn at z = 0)."""
    g = np.zeros(3)
    try:
        arr = float_array(goal).reshape(-1)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape[0] > 3:
        raise EnvConfigError(f"goal: expected at most 3 numbers (x, y, z), got {goal!r}")
    g[: arr.shape[0]] = arr
    model.worldbody.add("site", name="goal", type="sphere", pos=g, size=[float(radius)],
                        rgba=_vec(rgba, 4, "scene.goal_rgba"))


# ------------------------------------------------------------------------------- constraint drawings
def draw_constraints(model: mjcf.RootElement, safety: Mapping, drawing: Mapping) -> dict[tuple[str, str], list[str]]:
    """Draw every plane / cylinder / box / sphere task of every phase; returns ``(phase, task) → geom names``."""
    center = _vec(drawing.get("center", [0.0, 0.0, 0.0]), 3, "scene.constraints.center")
    plane_half = _vec(drawing.get("plane_half_size", [0.5, 0.5]), 2, "scene.constraints.plane_half_size", positive=True)
    thickness = scalar(drawing.get("plane_half_thickness", 0.002), "scene.constraints.plane_half_thickness",
                        positive=True)
    cyl_half = scalar(drawing.get("cylinder_half_height", 0.05), "scene.constraints.cylinder_half_height",
                       positive=True)
    colors = drawing.get("phase_rgba", {}) or {}
    phase_specs = require(safety, "phases")
    unknown = sorted(str(k) for k in colors if k not in phase_specs)
    if unknown:
        raise EnvConfigError(
            f"scene.constraints.phase_rgba.{unknown[0]}: no such phase; phases: {[str(k) for k in phase_specs]}"
        )
    drawn: dict[tuple[str, str], list[str]] = {}
    for phase, spec in phase_specs.items():
        rgba = _vec(colors.get(phase, _DEFAULT_RGBA), 4, f"scene.constraints.phase_rgba.{phase}")
        for p, level in enumerate(spec.get("levels", []) or []):
            for i, task in enumerate(level or []):
                key = f"safety.phases.{phase}.levels[{p}][{i}]"
                kind = task.get("type") if isinstance(task, Mapping) else None
                if kind not in ("plane", "cylinder", "box", "sphere"):
                    continue
                tname = task.get("name", kind)
                name = f"draw_{phase}_{tname}"
                names = [name]
                try:
                    if kind == "plane":
                        normal = _vec(task["normal"], 3, f"{key}.normal")
                        if not np.linalg.norm(normal) > 0:
                            raise EnvConfigError(f"{key}.normal: must be non-zero, got {task['normal']!r}")
                        pos, u, v = plane_frame(normal, scalar(task["offset"], f"{key}.offset"), center)
                        model.worldbody.add("geom", name=name, type="box", pos=pos, xyaxes=[*u, *v],
                                            size=[*plane_half, thickness], rgba=rgba, **_VISUAL)
                    elif kind == "cylinder":
                        axis = _vec(task.get("axis", [0.0, 0.0, 1.0]), 3, f"{key}.axis")
                        if not np.linalg.norm(axis) > 0:
                            raise EnvConfigError(f"{key}.axis: must be non-zero, got {task['axis']!r}")
                        axis = axis / np.linalg.norm(axis)
                        c = _vec(task["center"], 3, f"{key}.center")
                        h = task.get("height")
                        half = cyl_half if h is None else scalar(h, f"{key}.height", positive=True) / 2.0
                        pos = c if h is None else c + half * axis
                        radius = scalar(task["radius"], f"{key}.radius", positive=True)
                        model.worldbody.add("geom", name=name, type="cylinder", pos=pos, zaxis=axis,
                                            size=[radius, half], rgba=rgba, **_VISUAL)
                    elif kind == "box":
                        lo = _vec(task["lower"], 3, f"{key}.lower")
                        hi = _vec(task["upper"], 3, f"{key}.upper")
                        if not np.all(lo < hi):
                            raise EnvConfigError(f"{key}: lower must be < upper on every axis, got lower "
                                                 f"{lo.tolist()}, upper {hi.tolist()}")
                        model.worldbody.add("geom", name=name, type="box", pos=(lo + hi) / 2,
                                            size=(hi - lo) / 2, rgba=rgba, **_VISUAL)
                    else:  # sphere
                        centers = np.asarray(task["center"], dtype=np.float64).reshape(-1, 3)
                        radii = np.broadcast_to(np.asarray(task["radius"], dtype=np.float64), (len(centers),))
                        if not np.all(radii > 0):
                            raise EnvConfigError(f"{key}.radius: must be positive, got {task['radius']!r}")
                        names = [f"{name}_{k}" for k in range(len(centers))]
                        for k, (c, r) in enumerate(zip(centers, radii)):
                            model.worldbody.add("geom", name=names[k], type="sphere", pos=c, size=[float(r)],
                                                rgba=rgba, **_VISUAL)
                except EnvConfigError:
                    raise
                except (KeyError, TypeError, ValueError) as exc:
                    raise EnvConfigError(f"{key} ({kind} {tname!r}): cannot draw it: {exc!r}") from None
                drawn[(phase, tname)] = names
    return drawn


# ------------------------------------------------------------------------------------ book and cabinet
def add_cabinet(model: mjcf.RootElement, cab: Mapping) -> None:
    """Body ``cabinet`` (static) with side, back panels and shelf boards, all visual only.

    In the cabinet frame: side panels' inner faces at ``x = ±half_width``, back panel's inner face at
    ``y = +half_depth`` (open front at ``y = −half_depth``), each shelf board's top surface at its
    height in ``shelf_heights`` (the highest is the cabinet's top).
    """
    w = scalar(cab["half_width"], "scene.cabinet.half_width", positive=True)
    d = scalar(cab["half_depth"], "scene.cabinet.half_depth", positive=True)
    t = scalar(cab["board_half_thickness"], "scene.cabinet.board_half_thickness", positive=True)
    shelves = cab["shelf_heights"]
    if isinstance(shelves, (str, Mapping)) or not isinstance(shelves, Sequence) or not shelves:
        raise EnvConfigError(f"scene.cabinet.shelf_heights: expected a list of heights, got {shelves!r}")
    heights = [scalar(h, f"scene.cabinet.shelf_heights[{k}]", positive=True) for k, h in enumerate(shelves)]
    top = max(heights)
    rgba = _vec(cab["rgba"], 4, "scene.cabinet.rgba")
    body = model.worldbody.add("body", name="cabinet", pos=_vec(cab["pos"], 3, "scene.cabinet.pos"),
                               quat=yaw_quat(scalar(cab.get("yaw_deg", 0.0), "scene.cabinet.yaw_deg")))
    for side, sx in (("left", -1.0), ("right", 1.0)):
        body.add("geom", name=f"cabinet_side_{side}", type="box", pos=[sx * (w + t), 0.0, top / 2],
                 size=[t, d, top / 2], rgba=rgba, **_VISUAL)
    body.add("geom", name="cabinet_back", type="box", pos=[0.0, d + t, top / 2], size=[w + 2 * t, t, top / 2],
             rgba=rgba, **_VISUAL)
    for k, h in enumerate(heights):
        body.add("geom", name=f"cabinet_shelf_{k}", type="box", pos=[0.0, 0.0, h - t], size=[w, d, t],
                 rgba=rgba, **_VISUAL)


def add_book(model: mjcf.RootElement, book: Mapping) -> list[str]:
    """Body ``book`` welded to the hand, geom ``book``, corner sites ``book_corner_<i>``; returns their names."""
    attach_to = book.get("attach_to", "hand")
    if not isinstance(attach_to, str):
        raise EnvConfigError(f"book.attach_to: expected the name of a body of the robot, got {attach_to!r}")
    hand = model.find("body", attach_to)
    if hand is None:
        raise EnvConfigError(f"book.attach_to: the robot has no body {book.get('attach_to', 'hand')!r}")
    size = _vec(book["size"], 3, "book.size", positive=True)
    mass = scalar(book["mass"], "book.mass", positive=True)
    body = hand.add("body", name="book", pos=_vec(book["pos"], 3, "book.pos"),
                    xyaxes=_vec(book["xyaxes"], 6, "book.xyaxes"), gravcomp=1)
    body.add("geom", name="book", type="box", size=size / 2, mass=mass, rgba=_vec(book["rgba"], 4, "book.rgba"),
             **_VISUAL)
    corners = book["corners"]
    if not isinstance(corners, Sequence) or len(corners) == 0:
        raise EnvConfigError(f"book.corners: expected a list of 3-vectors, got {corners!r}")
    names = []
    for i, c in enumerate(corners):
        c = _vec(c, 3, f"book.corners[{i}]")
        if np.any(np.abs(c) > size / 2 + 1e-9):
            raise EnvConfigError(f"book.corners[{i}] = {c.tolist()} lies outside the book (size {size.tolist()})")
        names.append(f"book_corner_{i}")
        body.add("site", name=names[-1], pos=c, size=[0.008], rgba=[1.0, 0.2, 0.2, 1.0])
    return names


def add_target_lines(model: mjcf.RootElement, lines, style: Mapping) -> list[str]:
    """Capsules ``target_line_<i>`` along world x through each line's ``(y, z)``."""
    half = scalar(style["half_length"], "scene.target_line.half_length", positive=True)
    radius = scalar(style["radius"], "scene.target_line.radius", positive=True)
    rgba = _vec(style["rgba"], 4, "scene.target_line.rgba")
    names = []
    for i, yz in enumerate(lines):
        y, z = _vec(yz, 2, f"target_lines[{i}]")
        names.append(f"target_line_{i}")
        model.worldbody.add("geom", name=names[-1], type="capsule", fromto=[-half, y, z, half, y, z],
                            size=[radius], rgba=rgba, **_VISUAL)
    return names
