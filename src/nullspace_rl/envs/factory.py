"""Registry of the three environments and the factories :func:`make_dm_env` / :func:`make_env`.

>>> from nullspace_rl.envs import make_env
>>> env = make_env("planar_reach")                       # conf/env/planar_reach.yaml
>>> env = make_env("panda_reach", control_timestep=0.02)  # top-level override (mappings merge)
>>> env = make_env("panda_book", cfg=hydra_cfg.env)       # a configuration mapping, used as given

Construction refuses, with an :class:`~nullspace_rl.envs.EnvConfigError` naming the key or value:
an unknown environment name, unknown config keys, a control timestep that is not a whole multiple
of the physics timestep, an end effector that is not a site on the robot (reaching), a goal whose
length is not the number of axes of the RL task (initial phase), a goal (or target line) out of the
arm's reach, a start pose outside the robot limit set's joint limits, a start pose violating a
constraint of the initial phase (at any level: the monitor measures them all; at rest), and
malformed stacks or phase switches (each switch's condition built as the phase transform builds it).

Reach check: the arm cannot place a point farther from its first joint's anchor than
``R = Σ‖a_{i+1} − a_i‖ + ‖p − a_n‖`` (``a_i`` the joint anchors in chain order, ``p`` the point; each
term is invariant under joint motion). A goal farther than ``R`` is refused; for the book, each
target line farther than ``R`` of its corner (distance in ``(y, z)``). It is a necessary condition,
not a sufficient one (joint limits are not accounted for).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from dm_control import mjcf
from dm_control.rl import control

from nullspace_rl.envs import safety as safety_mod
from nullspace_rl.envs import scene as scene_mod
from nullspace_rl.envs.config import ANY, LEAF, check_keys, load_env_config, require
from nullspace_rl.envs.errors import EnvConfigError
from nullspace_rl.envs.tasks import BookTask, ReachTask, VelocityArmTask
from nullspace_rl.envs.wrapper import NullspaceDMControlEnv
from nullspace_rl.robot import Robot, RobotModelError
from nullspace_rl.tasks import AccelerationCommand

# ------------------------------------------------------------------------------------------- schemas
_XYZ = {"pos": LEAF, "dir": LEAF}
_COMMON_SCHEMA: dict = {
    "name": LEAF,
    "robot": {"asset": LEAF, "end_effector": LEAF, "limits": LEAF, "base": {"pos": LEAF, "yaw_deg": LEAF}},
    "control_timestep": LEAF,
    "start_q": LEAF,
    "reward": {"distance_weight": LEAF, "success_distance": LEAF, "success_bonus": LEAF},
    "scene": {
        "light": _XYZ,
        "camera": {"pos": LEAF, "target": LEAF},
        "floor": {"half_size": LEAF, "rgba": LEAF},
        "constraints": {
            "center": LEAF, "plane_half_size": LEAF, "plane_half_thickness": LEAF, "cylinder_half_height": LEAF,
            "phase_rgba": {ANY: LEAF},
        },
    },
    "safety": {"phases": {ANY: {"levels": LEAF}}, "switches": LEAF},
}


def _extend(base: dict, extra: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _extend(out[k], v)
        else:
            out[k] = v
    return out


_REACH_SCHEMA = _extend(_COMMON_SCHEMA, {
    "goal": LEAF,
    "scene": {"goal_rgba": LEAF, "table": {"pos": LEAF, "half_size": LEAF, "rgba": LEAF}},
})
_BOOK_SCHEMA = _extend(_COMMON_SCHEMA, {
    "book": {"attach_to": LEAF, "size": LEAF, "mass": LEAF, "pos": LEAF, "xyaxes": LEAF, "rgba": LEAF, "corners": LEAF},
    "target_lines": LEAF,
    "scene": {
        "cabinet": {
            "pos": LEAF, "yaw_deg": LEAF, "half_width": LEAF, "half_depth": LEAF, "shelf_heights": LEAF,
            "board_half_thickness": LEAF, "rgba": LEAF,
        },
        "target_line": {"half_length": LEAF, "radius": LEAF, "rgba": LEAF},
    },
})


# ----------------------------------------------------------------------------------------- builders
class _Keyed(Mapping):
    """A read-only view of a configuration whose missing keys raise ``KeyError`` with their dotted
    path (``scene.table.rgba``), for the scene builders' error messages."""

    def __init__(self, data: Mapping, path: str = ""):
        self._data, self._path = data, path

    def __getitem__(self, key):
        path = f"{self._path}.{key}" if self._path else str(key)
        try:
            value = self._data[key]
        except KeyError:
            raise KeyError(path) from None
        return _Keyed(value, path) if isinstance(value, Mapping) else value

    def __iter__(self):
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)


def _scene_common(cfg: Mapping) -> mjcf.RootElement:
    model = scene_mod.new_scene(require(cfg, "robot.asset"), cfg.get("name", "scene"))
    scene_mod.place_base(model, cfg["robot"].get("base"))
    scene_mod.add_view(model, cfg.get("scene", {}) or {})
    return model


def _reach_scene(cfg: Mapping) -> tuple[mjcf.RootElement, dict]:
    model = _scene_common(cfg)
    scene = cfg.get("scene", {}) or {}
    info: dict[str, Any] = {}
    table = scene.get("table")
    if table:
        scene_mod.add_box(model.worldbody, "table", table["pos"], table["half_size"], table["rgba"], "scene.table")
        info["table"] = "table"
    info["constraints"] = scene_mod.draw_constraints(model, cfg["safety"], scene.get("constraints", {}) or {})
    scene_mod.add_goal_marker(model, require(cfg, "goal"), float(require(cfg, "reward.success_distance")),
                              scene.get("goal_rgba", [0.1, 0.8, 0.1, 0.6]))
    info["goal"] = "goal"
    return model, info


def _book_scene(cfg: Mapping) -> tuple[mjcf.RootElement, dict]:
    model = _scene_common(cfg)
    scene = cfg.get("scene", {}) or {}
    info: dict[str, Any] = {"corners": scene_mod.add_book(model, require(cfg, "book"))}
    if scene.get("cabinet"):
        scene_mod.add_cabinet(model, scene["cabinet"])
        info["cabinet"] = "cabinet"
    info["target_lines"] = scene_mod.add_target_lines(
        model, require(cfg, "target_lines"), require(cfg, "scene.target_line")
    )
    info["constraints"] = scene_mod.draw_constraints(model, cfg["safety"], scene.get("constraints", {}) or {})
    return model, info


def _reach_task(physics, robot: Robot, cfg: Mapping, info: dict, end_effector: str) -> VelocityArmTask:
    return ReachTask(physics, robot, cfg["start_q"], cfg["goal"], cfg["reward"], end_effector=end_effector)


def _book_task(physics, robot: Robot, cfg: Mapping, info: dict, end_effector: str) -> VelocityArmTask:
    return BookTask(physics, robot, cfg["start_q"], info["corners"], cfg["target_lines"], cfg["reward"])


@dataclass(frozen=True)
class EnvEntry:
    """How one registered environment is built."""

    schema: dict
    scene: Callable[[Mapping], tuple[mjcf.RootElement, dict]]
    task: Callable[..., VelocityArmTask]
    description: str


#: The registered environments.
ENVS: dict[str, EnvEntry] = {
    "planar_reach": EnvEntry(_REACH_SCHEMA, _reach_scene, _reach_task,
                             "3-DOF planar arm reaching a goal among planes and cylinders (paper Table I)"),
    "panda_reach": EnvEntry(_REACH_SCHEMA, _reach_scene, _reach_task,
                            "Franka Panda reaching a goal inside a workspace box"),
    "panda_book": EnvEntry(_BOOK_SCHEMA, _book_scene, _book_task,
                           "Franka Panda putting a held book into a cabinet's top layer (two constraint phases)"),
}
ENV_NAMES = tuple(ENVS)


def available_envs() -> list[str]:
    return list(ENV_NAMES)


# ------------------------------------------------------------------------------------------ checks
def _number(cfg: Mapping, key: str, positive: bool = True) -> float:
    return scene_mod.scalar(require(cfg, key), key, positive)


def _check_numbers(cfg: Mapping) -> float:
    _number(cfg, "reward.distance_weight")
    _number(cfg, "reward.success_distance")
    _number(cfg, "reward.success_bonus", positive=False)
    return _number(cfg, "control_timestep")


def _check_timestep(dt: float, physics) -> int:
    h = float(physics.model.opt.timestep)
    n = round(dt / h)
    if n < 1 or abs(n * h - dt) > 1e-9:
        raise EnvConfigError(
            f"control_timestep = {dt} must be a whole multiple of the physics timestep {h} (e.g. {max(n, 1) * h:g})"
        )
    return n


def _check_actuators(physics, robot: Robot) -> None:
    from nullspace_rl.control import velocity_actuators

    try:
        velocity_actuators(physics.model.ptr, robot)  # one velocity actuator per joint
    except ValueError as exc:
        raise EnvConfigError(f"robot.asset: {exc}") from None


def _check_start(q, robot: Robot, limits_name: str) -> np.ndarray:
    try:
        q = scene_mod.float_array(q)
    except (TypeError, ValueError):
        raise EnvConfigError(f"start_q must be {robot.dof} numbers, got {q!r}") from None
    if q.shape != (robot.dof,) or not np.all(np.isfinite(q)):
        raise EnvConfigError(f"start_q must be {robot.dof} finite numbers, got {q.tolist()}")
    outside = robot.limits.joints_outside(q)
    if outside:
        i = outside[0]
        lo, hi = float(robot.limits.position_lower[i]), float(robot.limits.position_upper[i])
        raise EnvConfigError(
            f"start_q[{i}] = {q[i]} is outside the joint limits [{lo}, {hi}] of {robot.joint_names[i]!r} "
            f"(limit set {limits_name!r})"
        )
    return q


def arm_reach(model: mujoco.MjModel, robot: Robot, site: str) -> tuple[np.ndarray, float]:
    """``(first joint anchor, R)``: no configuration puts ``site`` farther than ``R`` from the anchor.

    Raises :class:`~nullspace_rl.robot.RobotModelError` if ``site`` is not a site on the robot.
    """
    robot.site(site)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names]
    anchors = np.array([data.xanchor[j] for j in joint_ids])
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    links = np.linalg.norm(np.diff(anchors, axis=0), axis=1).sum()
    reach = float(links + np.linalg.norm(data.site_xpos[sid] - anchors[-1]))
    return anchors[0].copy(), reach


def _check_end_effector_site(robot: Robot, end_effector: str) -> None:
    """The reach tasks track the end effector as a site: refuse a body name or a site off the robot."""
    try:
        robot.site(end_effector)
    except RobotModelError as exc:
        raise EnvConfigError(
            f"robot.end_effector = {end_effector!r}: the reach tasks need a site on the robot ({exc})"
        ) from None


def _rl_task(safety: Mapping, built: Mapping) -> AccelerationCommand:
    """The RL task of the initial phase."""
    phase = safety_mod.initial_phase(safety)
    level = built[phase][safety_mod.rl_level_index(safety_mod.phases(safety)[phase])]
    return next(task for task in level if isinstance(task, AccelerationCommand))


def _check_goal(cfg: Mapping, physics, robot: Robot, end_effector: str, rl_task: AccelerationCommand) -> None:
    """A goal of one finite number per axis of the RL task, within the arm's reach; the RL task must
    command the end effector (the point whose distance to the goal is rewarded) along the leading
    world axes (x, y[, z]), in which the reach task measures the goal."""
    site = robot.site(end_effector)
    link, offset = rl_task.points.links[0], rl_task.points.offsets[0].detach().cpu().numpy()
    if link != site.link or not np.allclose(offset, site.offset.detach().cpu().numpy(), rtol=0.0, atol=1e-12):
        raise EnvConfigError(
            f"robot.end_effector = {end_effector!r} (on link {site.link!r} at {site.offset.tolist()}) is not the point "
            f"the RL task {rl_task.name!r} of the initial phase commands (on link {link!r} at {offset.tolist()}): the "
            f"reward would measure one point while the policy moves another; set the RL task's point in the env's "
            f"safety config to the same site"
        )
    dim = rl_task.dim
    axes = rl_task.axes.detach().cpu().numpy()
    if not np.array_equal(axes, np.eye(3)[:dim]):
        raise EnvConfigError(
            f"the reach task measures its goal along the first {dim} world axes; the RL task of the initial "
            f"phase must command those axes ({np.eye(3)[:dim].astype(int).tolist()}), got axes {axes.tolist()}"
        )
    model = physics.model.ptr
    value = require(cfg, "goal")
    try:
        goal = scene_mod.float_array(value)
    except (TypeError, ValueError):
        goal = None
    if goal is None or goal.shape != (dim,) or not np.all(np.isfinite(goal)):
        raise EnvConfigError(
            f"goal must be {dim} finite numbers, one per axis of the RL task of the initial phase, got {value!r}"
        )
    anchor, reach = arm_reach(model, robot, end_effector)
    point = anchor.copy()
    point[: goal.shape[0]] = goal
    dist = float(np.linalg.norm(point - anchor))
    if dist > reach:
        raise EnvConfigError(
            f"goal = {goal.tolist()} is outside the reachable workspace: {dist:.3f} m from the first joint at "
            f"{anchor.round(3).tolist()}, farther than the arm's reach {reach:.3f} m"
        )


def _check_lines(cfg: Mapping, physics, robot: Robot, corners: list[str]) -> None:
    try:
        lines = scene_mod.float_array(require(cfg, "target_lines"))
    except (TypeError, ValueError):
        lines = None
    if lines is None or lines.shape != (len(corners), 2) or not np.all(np.isfinite(lines)):
        raise EnvConfigError(
            f"target_lines must hold one (y, z) pair per book corner ({len(corners)}), got {cfg['target_lines']!r}"
        )
    for i, (corner, yz) in enumerate(zip(corners, lines)):
        anchor, reach = arm_reach(physics.model.ptr, robot, corner)
        dist = float(np.linalg.norm(yz - anchor[1:]))
        if dist > reach:
            raise EnvConfigError(
                f"target_lines[{i}] = {yz.tolist()} is outside the reachable workspace of {corner!r}: {dist:.3f} m "
                f"from the first joint, farther than its reach {reach:.3f} m"
            )


# ----------------------------------------------------------------------------------------- factory
class ArmEnvironment(control.Environment):
    """A dm_control ``control.Environment`` that also carries what it was built from.

    - ``name``; ``config``: the resolved configuration (``dict``); ``robot``: the
      :class:`~nullspace_rl.robot.Robot` of the simulated model;
    - ``scene_info``: names of the scene elements: ``constraints`` (``(phase, task) → geom names``),
      ``goal`` / ``table`` (reaching), ``corners`` / ``target_lines`` / ``cabinet`` (book).
    """

    def __init__(self, physics, task, *, name: str, config: dict, robot: Robot, scene_info: dict, **kwargs):
        super().__init__(physics, task, **kwargs)
        self.name = name
        self.config = config
        self.robot = robot
        self.scene_info = scene_info


def make_dm_env(name: str | None = None, cfg: Any = None, **overrides) -> ArmEnvironment:
    """The dm_control environment of ``name`` (no time limit; control timestep from the config)."""
    if name is None:
        if isinstance(cfg, (str, os.PathLike)):
            cfg = load_env_config(str(cfg), cfg)  # a YAML file: its own name (a missing one is named)
        if isinstance(cfg, Mapping) and "name" in cfg:
            name = cfg["name"]
        else:
            raise EnvConfigError(f"give an environment name (or a cfg with a name); known: {list(ENV_NAMES)}")
    if name not in ENVS:
        raise EnvConfigError(f"unknown environment {name!r}; known: {list(ENV_NAMES)}")
    entry = ENVS[name]
    config = load_env_config(name, cfg, overrides)
    if config.get("name", name) != name:
        raise EnvConfigError(f"name: the configuration is for {config['name']!r}, not {name!r}")
    config["name"] = name
    check_keys(config, entry.schema)
    dt = _check_numbers(config)
    require(config, "robot.asset")
    require(config, "start_q")
    safety_mod.initial_phase(require(config, "safety"))  # structure of safety.phases
    safety_mod.check_task_names(config["safety"])

    try:
        model, info = entry.scene(_Keyed(config))
    except KeyError as exc:
        raise EnvConfigError(f"{name}: missing config key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, EnvConfigError):
            raise
        raise EnvConfigError(f"{name}: a scene value is malformed: {exc}") from None
    try:
        physics = mjcf.Physics.from_mjcf_model(model)
    except Exception as exc:  # a malformed scene element (mjcf / MuJoCo compile error)
        raise EnvConfigError(f"{name}: the scene does not compile: {exc}") from None
    limits = config["robot"].get("limits", "hardware")
    end_effector = config["robot"].get("end_effector", "ee")
    reach_task = "goal" in entry.schema
    try:
        robot = Robot.from_model(physics.model.ptr, end_effector=end_effector, limits=limits)
    except (RobotModelError, TypeError) as exc:
        raise EnvConfigError(f"robot.end_effector = {end_effector!r}, robot.limits = {limits!r}: {exc}") from None
    if reach_task:
        _check_end_effector_site(robot, end_effector)
    _check_timestep(dt, physics)
    _check_actuators(physics, robot)
    q0 = _check_start(config["start_q"], robot, str(limits))
    built = safety_mod.build_phases(robot, config["safety"], dt)
    if reach_task:
        _check_goal(config, physics, robot, end_effector, _rl_task(config["safety"], built))
    else:
        _check_lines(config, physics, robot, info["corners"])
    safety_mod.check_switches(robot, config["safety"], built)
    safety_mod.check_start_pose(robot, config["safety"], built, q0)

    task = entry.task(physics, robot, config, info, end_effector)
    return ArmEnvironment(physics, task, name=name, config=config, robot=robot, scene_info=info,
                          time_limit=float("inf"), control_timestep=dt)


def make_env(
    name: str | None = None, cfg: Any = None, *, env_kwargs: Mapping | None = None, **overrides
) -> NullspaceDMControlEnv:
    """The TorchRL environment of ``name`` (see :func:`make_dm_env` for ``cfg`` and ``overrides``).

    ``env_kwargs`` go to :class:`NullspaceDMControlEnv` (torchrl's ``device``, ``from_pixels``, ...).
    """
    return NullspaceDMControlEnv(make_dm_env(name, cfg, **overrides), **dict(env_kwargs or {}))
