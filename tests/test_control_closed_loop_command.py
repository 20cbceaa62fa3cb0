"""What the closed loop commands, its timestep check, and stack spec refusals naming the entry."""

from __future__ import annotations

import copy
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from nullspace_rl.control import HierarchicalController, StackSpecError, build_levels, run_closed_loop, velocity_actuators
from nullspace_rl.robot import Robot, asset_path

STACK = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "stack" / "planar3_table1.yaml").levels
START = np.array([0.3, -0.8, -1.3])
DT = 0.01


def _setup(timestep=None):
    model = mujoco.MjModel.from_xml_path(asset_path("planar3"))
    if timestep is not None:
        model.opt.timestep = timestep
    data = mujoco.MjData(model)
    robot = Robot.from_model(model)
    controller = HierarchicalController(robot, build_levels(robot, STACK, DT), DT)
    data.qpos[robot.qpos_indices] = START
    return model, data, robot, controller


def test_closed_loop_commands_the_measured_velocity_plus_qdd_dt():
    """The velocity actuators get q̇_cmd = q̇ + q̈·dt, q̈ solved at the measured (q, q̇): a moving arm
    keeps its velocity unless the controller changes it (ctrl = q̈·dt alone would stop it)."""
    model, data, robot, controller = _setup()
    data.qvel[robot.qvel_indices] = [0.4, -0.3, 0.2]
    mujoco.mj_forward(model, data)
    q0, qd0 = data.qpos[robot.qpos_indices].copy(), data.qvel[robot.qvel_indices].copy()
    a = np.array([0.5, -0.3])
    reference = copy.deepcopy(controller).solve(torch.from_numpy(q0), torch.from_numpy(qd0), torch.from_numpy(a))
    expected = qd0 + reference.qdd[0].numpy() * DT
    log = run_closed_loop(model, data, controller, 1, DT, command=lambda k: a)
    assert log.steps == 1 and log.physics_error is None
    np.testing.assert_allclose(data.ctrl[velocity_actuators(model, robot)], expected, rtol=0, atol=1e-9)


def test_closed_loop_refuses_a_period_that_is_not_a_whole_number_of_physics_steps():
    """dt = 0.01 s on a 0.004 s timestep would run 2 substeps (0.008 s): refused by name."""
    model, data, _, controller = _setup(timestep=0.004)
    with pytest.raises(ValueError, match=r"control_dt=0.01 must be a whole multiple of the physics timestep 0.004"):
        run_closed_loop(model, data, controller, 1, DT)


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"type": "plane", "points": {"link": "link3", "offset": [0.1, 0.2]}, "normal": [0, 1, 0], "offset": 0.0},
         r"levels\[0\]\[0\]\.points\.offset: expected 3 finite numbers, got \[0\.1, 0\.2\]"),
        ({"type": "plane", "points": {"link": "link3", "offset": [[0.1, 0.2, 0.0]]}, "normal": [0, 1, 0], "offset": 0.0},
         r"levels\[0\]\[0\]\.points\.offset: expected 3 finite numbers"),
        ({"type": "self_collision", "point": "ee", "capsules": [{"link": "link1", "start": [0, 0, 0], "end": [1, 0, 0],
                                                                 "radius": 0.1, "spacing": 0.1, "colour": 1}]},
         r"levels\[0\]\[0\]\.capsules\[0\]: unknown keys \['colour'\]"),
        ({"type": "plane", "points": "ee", "normal": [0, 1, 0], "offset": 0.0, "kp": -1.0},
         r"levels\[0\]\[0\] \(plane 'plane'\): kp"),  # an unnamed task is named after its type
    ],
)
def test_more_spec_errors_name_the_entry(spec, match):
    robot = Robot.from_model(mujoco.MjModel.from_xml_path(asset_path("planar3")))
    with pytest.raises(StackSpecError, match=match):
        build_levels(robot, [[spec]], DT)
