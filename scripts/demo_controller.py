"""The 3-DOF planar arm under the Table I stack, driven by random task-space commands.

The hierarchical QP runs at ``control_rate_hz`` on the simulator's joint state; a new random
end-effector acceleration command (uniform in ``[-command_bound, command_bound]²``) is drawn at
``command_rate_hz`` and held in between. Prints the largest error of every constraint over the run
(``> 0`` means the constraint was violated by that much) and, as the last line, the same as JSON.

    python scripts/demo_controller.py duration_s=10 seed=3
"""

from __future__ import annotations

import json
import time

import hydra
import mujoco
import numpy as np
from omegaconf import DictConfig

from nullspace_rl.control import HierarchicalController, build_levels, run_closed_loop
from nullspace_rl.robot import Robot, asset_path


@hydra.main(config_path="../conf", config_name="demo_controller", version_base="1.3")
def main(cfg: DictConfig) -> None:
    model = mujoco.MjModel.from_xml_path(asset_path(cfg.robot))
    data = mujoco.MjData(model)
    robot = Robot.from_model(model)
    control_dt = 1.0 / cfg.control_rate_hz
    controller = HierarchicalController(
        robot, build_levels(robot, cfg.stack.levels, control_dt), control_dt, regularization=cfg.regularization,
        solver=cfg.qp_solver,
    )
    data.qpos[robot.qpos_indices] = np.asarray(cfg.start_q, dtype=float)
    mujoco.mj_forward(model, data)

    rng = np.random.default_rng(cfg.seed)
    hold = cfg.control_rate_hz / cfg.command_rate_hz if cfg.command_rate_hz > 0 else 0.0
    if hold < 1 or hold != round(hold):  # each command held for a whole number of control steps
        raise ValueError(f"command_rate_hz ({cfg.command_rate_hz}) must divide control_rate_hz ({cfg.control_rate_hz})")
    hold = round(hold)
    dim = controller.command_task.dim
    commands = rng.uniform(-cfg.command_bound, cfg.command_bound, size=(int(cfg.duration_s * cfg.command_rate_hz) + 1, dim))
    steps = int(round(cfg.duration_s * cfg.control_rate_hz))

    start = time.perf_counter()
    log = run_closed_loop(model, data, controller, steps, control_dt, command=lambda k: commands[k // hold])
    wall = time.perf_counter() - start

    print(f"{steps} control steps at {cfg.control_rate_hz} Hz ({cfg.duration_s} s simulated) in {wall:.1f} s")
    print(f"QP failures: {log.partial_failures} partial, {log.brakes} braked")
    print(f"{'constraint':<16} {'largest error':>14}")
    for name, err in log.max_error.items():
        print(f"{name:<16} {err:>14.6f}")
    print(json.dumps({"steps": steps, "max_error": log.max_error, "partial_failures": log.partial_failures,
                      "brakes": log.brakes, "wall_s": round(wall, 2)}))


if __name__ == "__main__":
    main()
