"""Time one control step (kinematics of all task points + all levels of the QP) and one physics step.

For the 3-DOF Table I stack and the Panda reaching stack, at batch 1, and per environment at batch
``batch``; in the same run one MuJoCo physics step of the 3-DOF arm. States are drawn near the start
pose with random velocities and commands. Prints a table and, as the last line, JSON:
``{"planar_us_per_step", "panda_us_per_step", "panda_batch64_us_per_env", "physics_us_per_step"}``.

    python scripts/bench_controller.py [qp_solver=daqp]
"""

from __future__ import annotations

import json
import time

import hydra
import mujoco
import numpy as np
import torch
from omegaconf import DictConfig

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import asset_path, load_robot


def _controller(case: DictConfig, cfg: DictConfig) -> HierarchicalController:
    robot = load_robot(case.robot, limits=case.limits)
    levels = build_levels(robot, case.stack.levels, cfg.control_dt)
    return HierarchicalController(robot, levels, cfg.control_dt, regularization=cfg.regularization, solver=cfg.qp_solver)


def _states(case: DictConfig, batch: int, count: int, rng: np.random.Generator):
    q0 = np.asarray(case.q, dtype=float)
    q = q0 + rng.uniform(-0.05, 0.05, (count, batch, q0.size))
    qd = rng.uniform(-0.2, 0.2, (count, batch, q0.size))
    a = rng.uniform(-1.0, 1.0, (count, batch, case.command_dim))
    return [tuple(torch.from_numpy(x[i]) for x in (q, qd, a)) for i in range(count)]


def time_control_step(controller: HierarchicalController, states) -> float:
    """Mean wall time in µs of ``controller.solve`` over ``states`` (after a warm-up)."""
    for q, qd, a in states[:10]:
        controller.solve(q, qd, a)
    start = time.perf_counter()
    for q, qd, a in states:
        controller.solve(q, qd, a)
    return (time.perf_counter() - start) / len(states) * 1e6


def time_physics_step(robot_name: str, repeats: int) -> float:
    model = mujoco.MjModel.from_xml_path(asset_path(robot_name))
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.5
    for _ in range(100):
        mujoco.mj_step(model, data)
    start = time.perf_counter()
    for _ in range(repeats):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - start) / repeats * 1e6


@hydra.main(config_path="../conf", config_name="bench_controller", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng(cfg.seed)
    planar, panda = _controller(cfg.planar, cfg), _controller(cfg.panda, cfg)
    planar_us = time_control_step(planar, _states(cfg.planar, 1, cfg.repeats, rng))
    panda_us = time_control_step(panda, _states(cfg.panda, 1, cfg.repeats, rng))
    batch_states = _states(cfg.panda, cfg.batch, max(cfg.repeats // 10, 5), rng)
    panda_batch_us = time_control_step(panda, batch_states) / cfg.batch
    physics_us = time_physics_step(cfg.planar.robot, cfg.physics_repeats)
    failures = planar.partial_failure_count + planar.brake_count + panda.partial_failure_count + panda.brake_count

    print(f"torch threads: {torch.get_num_threads()}; QP backend: {cfg.qp_solver}; QP failures during the run: {failures}")
    print(f"{'case':<40} {'µs':>10}")
    print(f"{'planar3 Table I stack, batch 1':<40} {planar_us:>10.1f}")
    print(f"{'panda reaching stack, batch 1':<40} {panda_us:>10.1f}")
    print(f"{f'panda reaching stack, batch {cfg.batch}, per env':<40} {panda_batch_us:>10.1f}")
    print(f"{'MuJoCo physics step (planar3)':<40} {physics_us:>10.1f}")
    print(json.dumps({
        "planar_us_per_step": round(planar_us, 1),
        "panda_us_per_step": round(panda_us, 1),
        "panda_batch64_us_per_env": round(panda_batch_us, 1),
        "physics_us_per_step": round(physics_us, 2),
    }))


if __name__ == "__main__":
    main()
