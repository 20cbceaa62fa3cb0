"""The 3-DOF planar arm under the Table I stack, driven by random task-space commands.

The hierarchical QP runs at ``control_rate_hz`` on the simulator's joint state; a new random
end-effector acceleration command (uniform in ``[-command_bound, command_bound]²``) is drawn at
``command_rate_hz`` and held in between. Prints the largest error of every constraint over the run
(``> 0`` means the constraint was violated by that much) and, as the last line, the same as JSON. If
the physics becomes unstable the run stops there, says so (``physics_error``) and exits with status 1.

    python scripts/demo_controller.py duration_s=10 seed=3
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import hydra
import mujoco
import numpy as np
from omegaconf import DictConfig

from nullspace_rl.control import HierarchicalController, build_levels, run_closed_loop
from nullspace_rl.robot import Robot, asset_path
from nullspace_rl.settings import file_settings, integer, known, real, vector


@hydra.main(config_path="../conf", config_name="demo_controller", version_base="1.3")
def main(cfg: DictConfig) -> None:
    known("", cfg, file_settings(Path(__file__).resolve().parents[1] / "conf" / "demo_controller.yaml"))
    control_rate = real("control_rate_hz", cfg.control_rate_hz, positive=True)
    command_rate = real("command_rate_hz", cfg.command_rate_hz, positive=True)
    duration = real("duration_s", cfg.duration_s, positive=True)
    bound = real("command_bound", cfg.command_bound, low=0.0)
    seed = integer("seed", cfg.seed, 0)
    hold = control_rate / command_rate
    if hold < 1 or hold != round(hold):  # each command held for a whole number of control steps
        raise ValueError(f"command_rate_hz ({cfg.command_rate_hz}) must divide control_rate_hz ({cfg.control_rate_hz})")
    hold = round(hold)
    model = mujoco.MjModel.from_xml_path(asset_path(cfg.robot))
    data = mujoco.MjData(model)
    robot = Robot.from_model(model)
    start_q = vector("start_q", cfg.start_q, robot.dof)
    outside = robot.limits.joints_outside(start_q)
    if outside:
        lower, upper = robot.limits.position_lower.tolist(), robot.limits.position_upper.tolist()
        raise ValueError(f"start_q: joints {outside} outside the joint limits [{lower}, {upper}], got {start_q.tolist()}")
    control_dt = 1.0 / control_rate
    controller = HierarchicalController(
        robot, build_levels(robot, cfg.stack.levels, control_dt), control_dt, regularization=cfg.regularization,
        solver=cfg.qp_solver,
    )
    data.qpos[robot.qpos_indices] = start_q
    mujoco.mj_forward(model, data)

    rng = np.random.default_rng(seed)
    dim = controller.command_task.dim
    commands = rng.uniform(-bound, bound, size=(int(duration * command_rate) + 1, dim))
    steps = int(round(duration * control_rate))
    if steps < 1:
        raise ValueError(f"duration_s ({duration}) is shorter than one control period ({control_dt} s)")

    start = time.perf_counter()
    log = run_closed_loop(model, data, controller, steps, control_dt, command=lambda k: commands[k // hold])
    wall = time.perf_counter() - start

    print(f"{log.steps} control steps at {cfg.control_rate_hz} Hz ({log.steps * control_dt:g} s simulated) in {wall:.1f} s")
    print(f"QP failures: {log.partial_failures} partial, {log.brakes} braked")
    if log.physics_error is not None:
        print(f"physics: {log.physics_error}; the run stopped there")
    print(f"{'constraint':<16} {'largest error':>14}")
    for name, err in log.max_error.items():
        print(f"{name:<16} {err:>14.6f}")
    print(json.dumps({"steps": log.steps, "max_error": log.max_error, "partial_failures": log.partial_failures,
                      "brakes": log.brakes, "physics_error": log.physics_error, "wall_s": round(wall, 2)},
                     allow_nan=False))
    if log.physics_error is not None:
        raise SystemExit(1)

if __name__ == "__main__":
    main()
