"""Time one control step (kinematics of all task points + all levels of the QP) and one physics step.

For the 3-DOF Table I stack and the Panda reaching stack, at batch 1, and per environment at batch
``batch``, with each QP backend of ``qp_solvers`` (the same states for all); in the same run one
MuJoCo physics step of the 3-DOF arm. States are drawn near the start pose with random velocities
and commands. Each figure is the mean wall time of one pass over the states (after a warm-up).
Prints a table and, as the last line, JSON:
``{"planar_us_per_step", "panda_us_per_step", "panda_batch<batch>_us_per_env"}`` for the first backend,
the same keys with ``_<backend>`` appended for the others, and ``"physics_us_per_step"`` once (the
physics step does not depend on the backend).

With ``compile_kinematics=true`` it also times the kinematics part of a Panda control step (forward
kinematics of every link, then ``[J | p | ṗ | J̇q̇]`` of every task point), and that part together
with every task's rows (the whole torch part of a step), eager and under ``torch.compile`` (one
graph each, with ``compile_options`` as inductor options), at batch 1 and ``batch``; keys
``kinematics_*`` and ``kinematics_rows_*``.

With ``compiled_controller=true`` every backend is also timed with ``HierarchicalController(...,
compile=True)`` (kinematics and rows as one compiled graph, compiled before the timing); keys with
``_<backend>_compiled`` appended.

With ``breakdown=true`` it also splits a Panda control step at batch 1, for each backend, into the
robot's kinematics (``Robot.state``), the task points' kinematics (the prefetch of
``controller.state``), the rows of every task (``level_rows``) and the rest of ``solve`` (the QP
levels and the Python around them: a whole step's time minus the three sections'), and
counts the torch calls of each section and of the whole step (a ``TorchFunctionMode``, in a pass
of its own); keys ``breakdown_<backend>_<section>_us`` and ``..._torch_calls``.

With ``qp_only=true`` it also times the hierarchical QP alone: ``HierarchicalQP.solve_batch`` of each
controller on the levels of the same states (every task's rows, built once beforehand), in µs per
problem, the best of ``qp_passes`` passes; keys ``qp_planar_us_per_problem``,
``qp_panda_us_per_problem`` and ``qp_panda_batch<batch>_us_per_problem``, suffixed as above.

    python scripts/bench_controller.py [qp_solvers=[piqp]] [compile_kinematics=true] [breakdown=true] [qp_only=true]
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import hydra
import mujoco
import numpy as np
import torch
from omegaconf import DictConfig
from torch.overrides import TorchFunctionMode

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.hqp import LevelBatch
from nullspace_rl.hqp.solver import SOLVERS
from nullspace_rl.robot import asset_path, load_robot
from nullspace_rl.robot.kinematics import KinematicState
from nullspace_rl.settings import choices, file_settings, flag, integer, known
from nullspace_rl.tasks import TaskStack


def _controller(case: DictConfig, cfg: DictConfig, solver: str, compiled: bool = False) -> HierarchicalController:
    robot = load_robot(case.robot, limits=case.limits)
    levels = build_levels(robot, case.stack.levels, cfg.control_dt)
    return HierarchicalController(robot, levels, cfg.control_dt, regularization=cfg.regularization, solver=solver,
                                  compile=compiled)


def _states(case: DictConfig, batch: int, count: int, rng: np.random.Generator):
    q0 = np.asarray(case.q, dtype=float)
    q = q0 + rng.uniform(-0.05, 0.05, (count, batch, q0.size))
    qd = rng.uniform(-0.2, 0.2, (count, batch, q0.size))
    a = rng.uniform(-1.0, 1.0, (count, batch, case.command_dim))
    return [tuple(torch.from_numpy(x[i]) for x in (q, qd, a)) for i in range(count)]


def mean_us(step, states) -> float:
    """Mean wall time in µs of ``step(*state)`` over ``states`` (after a warm-up on the first ten)."""
    for state in states[:10]:
        step(*state)
    start = time.perf_counter()
    for state in states:
        step(*state)
    return (time.perf_counter() - start) / len(states) * 1e6


def time_control_step(controller: HierarchicalController, states) -> float:
    """Mean wall time in µs of ``controller.solve`` over ``states`` (after a warm-up)."""
    return mean_us(controller.solve, states)


def time_qp(controller: HierarchicalController, states, passes: int) -> float:
    """Mean µs per problem of ``controller.qp.solve_batch`` alone on the levels of ``states`` (the
    controller's rows at each state, built beforehand): the best of ``passes`` passes after a warm-up."""
    levels = []
    with torch.inference_mode():
        for q, qd, a in states:
            controller.command_task.set_command(a)
            levels.append([LevelBatch(*rows) for rows in controller.level_rows(controller.state(q, qd))])
    batch = states[0][0].shape[0]
    qp = controller.qp
    for problem in levels[:10]:
        qp.solve_batch(problem, batch_size=batch)
    best = float("inf")
    for _ in range(passes):
        start = time.perf_counter()
        for problem in levels:
            qp.solve_batch(problem, batch_size=batch)
        best = min(best, (time.perf_counter() - start) / (len(levels) * batch) * 1e6)
    return best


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


def time_kinematics(case: DictConfig, cfg: DictConfig, batch: int, rng: np.random.Generator) -> dict:
    """Per timed part (``kinematics``; ``kinematics_rows``: the same and every task's rows ``A``,
    ``b``), µs at ``batch`` eager and ``torch.compile``d, and the seconds the first compiled call
    took (compilation); both give the same tensors (checked)."""
    controller = _controller(case, cfg, cfg.qp_solvers[0])
    robot = controller.robot
    states = _states(case, batch, max(cfg.repeats // (10 if batch > 1 else 1), 5), rng)
    union = robot.point_union([ps for task in controller.tasks for ps in task.point_sets(robot)])
    stack = TaskStack(controller.tasks)
    controller.command_task.set_command(states[0][2])  # the command is an input of the rows, set outside

    def kinematics(q, qd):
        return (KinematicState(robot, q, qd, *robot.transforms(q)).point_data(union.points),)

    def kinematics_rows(q, qd):
        state = KinematicState(robot, q, qd, *robot.transforms(q))
        state.prefetch(union)
        return stack.rows(state)[:2]

    options = dict(cfg.compile_options) or None
    out = {}
    with torch.inference_mode():
        pairs = [(q, qd) for q, qd, _ in states]
        for name, fn in (("kinematics", kinematics), ("kinematics_rows", kinematics_rows)):
            compiled = torch.compile(fn, dynamic=False, fullgraph=True, options=options)
            start = time.perf_counter()
            first = compiled(*pairs[0])
            compile_s = time.perf_counter() - start
            if not all(torch.allclose(a, b, rtol=1e-12, atol=1e-12) for a, b in zip(first, fn(*pairs[0]))):
                raise RuntimeError(f"torch.compile changed the result of {name}")
            out[name] = {"compile_s": compile_s, "eager": mean_us(fn, pairs), "compiled": mean_us(compiled, pairs)}
    return out


class _CountTorchCalls(TorchFunctionMode):
    """Counts the torch functions and tensor methods called while active."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        return func(*args, **(kwargs or {}))


def time_breakdown(controller: HierarchicalController, states, passes: int = 3) -> dict:
    """Mean µs and torch calls per batch-1 step of each section of ``controller.solve`` (see the
    module docstring): ``qp_and_rest`` is the whole step's time minus the sections'. Per state the
    sections and a whole step (at ``q`` moved by 1e-12, so nothing kept is reused) run back to back,
    so that load changes hit both alike; each figure is the best of ``passes`` passes. Torch calls
    are counted in a pass of their own (counting slows every call down)."""
    robot = controller.robot
    controller.solve(*states[0])  # plans and point sets built
    names = ("robot_kinematics", "point_kinematics", "task_rows", "step")

    def one_pass(counting: bool) -> dict:
        totals = dict.fromkeys(names, 0.0)
        for q, qd, a in states:  # every state new: Robot.state evaluates it
            sections = (("robot_kinematics", robot.state, (q, qd)),
                        ("point_kinematics", controller.state, (q, qd)),  # the robot's kept state, then the points
                        ("task_rows", controller.level_rows, None),
                        ("step", controller.solve, (q + 1e-12, qd, a)))
            controller.command_task.set_command(a)
            state = None
            for name, fn, args in sections:
                counter = _CountTorchCalls() if counting else contextlib.nullcontext()
                with torch.inference_mode(name != "step"):
                    start = time.perf_counter()
                    with counter:
                        result = fn(*(args or (state,)))
                    totals[name] += counter.calls if counting else time.perf_counter() - start
                state = result
        return {k: v / len(states) for k, v in totals.items()}

    times = [one_pass(False) for _ in range(passes)]
    us = {k: min(t[k] for t in times) * 1e6 for k in names}
    calls = one_pass(True)
    out = {k: {"us": us[k], "torch_calls": calls[k]} for k in names[:3]}
    out["qp_and_rest"] = {"us": us["step"] - sum(us[k] for k in names[:3])}
    out["step"] = {"us": us["step"], "torch_calls": calls["step"]}
    return out


def check_config(cfg: DictConfig) -> None:
    """Refuse, before any work, settings the run could only fail on later or misread, or that it does
    not have (a misspelt one would be ignored), naming the key."""
    known("", cfg, file_settings(Path(__file__).resolve().parents[1] / "conf" / "bench_controller.yaml"))
    for key in ("repeats", "batch", "physics_repeats", "qp_passes", "torch_threads"):
        integer(key, cfg[key], 1)
    integer("seed", cfg.seed, 0)
    for key in ("compile_kinematics", "compiled_controller", "breakdown", "qp_only"):
        flag(key, cfg[key])
    choices("qp_solvers", cfg.qp_solvers, SOLVERS)


@hydra.main(config_path="../conf", config_name="bench_controller", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng(cfg.seed)
    # The same states for every backend.
    planar_states = _states(cfg.planar, 1, cfg.repeats, rng)
    panda_states = _states(cfg.panda, 1, cfg.repeats, rng)
    batch_states = _states(cfg.panda, cfg.batch, max(cfg.repeats // 10, 5), rng)
    batch_key = f"panda_batch{cfg.batch}_us_per_env"
    results = {}
    variants = [(s, False) for s in cfg.qp_solvers] + [(s, True) for s in cfg.qp_solvers if cfg.compiled_controller]
    for solver, compiled in variants:
        planar, panda = _controller(cfg.planar, cfg, solver, compiled), _controller(cfg.panda, cfg, solver, compiled)
        if compiled:  # compiled at the first step of each batch size, before the timing
            for controller, states in ((planar, planar_states), (panda, panda_states), (panda, batch_states)):
                controller.solve(*states[0])
        results[f"{solver}_compiled" if compiled else solver] = {
            "planar_us_per_step": time_control_step(planar, planar_states),
            "panda_us_per_step": time_control_step(panda, panda_states),
            batch_key: time_control_step(panda, batch_states) / cfg.batch,
            "failures": sum(c.partial_failure_count + c.brake_count for c in (planar, panda)),
        }
        if cfg.qp_only and not compiled:
            results[solver].update({
                "qp_planar_us_per_problem": time_qp(planar, planar_states, cfg.qp_passes),
                "qp_panda_us_per_problem": time_qp(panda, panda_states, cfg.qp_passes),
                f"qp_panda_batch{cfg.batch}_us_per_problem": time_qp(panda, batch_states, cfg.qp_passes),
            })
    physics_us = time_physics_step(cfg.planar.robot, cfg.physics_repeats)
    kin = {b: time_kinematics(cfg.panda, cfg, b, rng) for b in (1, cfg.batch)} if cfg.compile_kinematics else {}
    breakdown = {s: time_breakdown(_controller(cfg.panda, cfg, s), panda_states) for s in cfg.qp_solvers} \
        if cfg.breakdown else {}

    print(f"torch threads: {torch.get_num_threads()}; QP failures during the run: "
          + ", ".join(f"{s} {r['failures']}" for s, r in results.items()))
    print(f"{'case':<40}" + "".join(f"{f'µs ({s})':>20}" for s in results))
    for key, label in (
        ("planar_us_per_step", "planar3 Table I stack, batch 1"),
        ("panda_us_per_step", "panda reaching stack, batch 1"),
        (batch_key, f"panda reaching stack, batch {cfg.batch}, per env"),
    ):
        print(f"{label:<40}" + "".join(f"{r[key]:>20.1f}" for r in results.values()))
    qp_keys = [key for key in next(iter(results.values())) if key.startswith("qp_")]
    for key in qp_keys:
        label = key.removeprefix("qp_").removesuffix("_us_per_problem").replace("_", " ")
        print(f"{f'QP alone, {label}, per problem':<40}" + "".join(f"{r.get(key, float('nan')):>20.1f}" for r in results.values()))
    print(f"{'MuJoCo physics step (planar3)':<40}{physics_us:>14.1f}")
    for b, parts in kin.items():
        for name, k in parts.items():
            label = "kinematics" if name == "kinematics" else "kinematics + rows"
            print(f"{f'panda {label}, batch {b}, eager / compiled':<40}{k['eager']:>14.1f}{k['compiled']:>14.1f}"
                  f"   (compiled in {k['compile_s']:.1f} s)")
    for solver, parts in breakdown.items():
        print(f"panda step at batch 1 by section ({solver}): "
              + ", ".join(f"{k} {v['us']:.0f} µs" + (f" / {v['torch_calls']:.0f} torch calls" if "torch_calls" in v else "")
                          for k, v in parts.items()))
    # The first backend under the plain keys, the others with their name appended.
    out = {}
    for i, (solver, r) in enumerate(results.items()):
        suffix = "" if i == 0 else f"_{solver}"
        for key in ("planar_us_per_step", "panda_us_per_step", batch_key, *qp_keys):
            if key in r:
                out[key + suffix] = round(r[key], 1)
        if i == 0:
            out["physics_us_per_step"] = round(physics_us, 2)
    for b, parts in kin.items():
        for name, k in parts.items():
            out[f"{name}_batch{b}_eager_us"] = round(k["eager"], 1)
            out[f"{name}_batch{b}_compiled_us"] = round(k["compiled"], 1)
            out[f"{name}_batch{b}_compile_s"] = round(k["compile_s"], 1)
    for solver, parts in breakdown.items():
        for k, v in parts.items():
            for figure, value in v.items():
                out[f"breakdown_{solver}_{k}_{figure}"] = round(value, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
