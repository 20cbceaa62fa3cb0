"""Where the time of a training run goes: physics, controller, the env step, training, batches.

In one run on the same machine (configuration ``conf/bench.yaml``):

1. **physics**: one MuJoCo step of each env's scene (µs), and the physics of one control period
   (``control_timestep / timestep`` steps);
2. **controller**: one ``HierarchicalController.solve`` (kinematics of every task point, every QP
   level) for each phase's stack of each env, at batch 1, with each QP backend of ``qp_solvers``;
   and the ``batch_env`` stack at batch ``max(batch_sizes)``, per env;
3. **env step**: one policy step of the experiment env (``make_experiment_env``: projection,
   monitor, phases, command hold, dm_control underneath) under random commands, null space (with
   each QP backend) and baseline; also given per controller step;
4. **training**: ``scripts/train.py`` for ``train_episodes`` episodes of each of ``train_algos``:
   policy steps per second including the updates after each episode (and for each ``P`` of
   ``train_parallel_episodes``, ``P`` episodes played together, ``train.parallel_episodes=P``);
   and one gradient step of each of ``train_algos`` alone (replay sample, loss, backward, optimizer and target update, with the
   ``train_env`` schedule's batch size) on a replay of ``gradient_replay`` random transitions, and
   the part of it spent in the networks' matrix products, activations and normalizations
   (``torch.profiler``);
5. **batches**: a TorchRL ``ParallelEnv`` of 1 and 2 workers and ``make_experiment_env(num_envs=B)``
   for each of ``batch_sizes`` and each QP backend (one safety layer solving all B QPs of a
   controller step together).

Prints a table and, as the last line, JSON with every figure and the ratios
``controller_over_physics`` (the ``batch_env`` controller step at batch 1 over the physics of one
control period) and ``batch64_speedup_per_env`` (ms per controller step of one env over ms per env
per controller step of the batch of 64). The controller keys name their backend; the env-step,
batch and ratio keys without one are for the first of ``qp_solvers`` (the default, PIQP), and
``_<backend>`` marks the others.

    python scripts/bench.py [qp_solvers=[piqp]] [train_episodes=3]
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs import ParallelEnv

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.envs import load_env_config, make_env
from nullspace_rl.envs.safety import phases as safety_phases
from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env, policy_steps_per_decision
from nullspace_rl.hqp.solver import SOLVERS
from nullspace_rl.settings import choices, file_settings, integer, known
from nullspace_rl.training.agents import make_agent
from nullspace_rl.training.loop import EPISODE_SETTINGS

TRAIN_SCRIPT = Path(__file__).resolve().parent / "train.py"
CONF = Path(__file__).resolve().parent.parent / "conf"


def time_physics_step(task_env, steps: int, repeats: int) -> float:
    """µs of one ``mj_step`` of the env's physics: the mean over ``steps``, best of ``repeats``."""
    physics = task_env.physics
    physics.reset()
    physics.data.ctrl[:] = 0.0
    for _ in range(100):
        physics.step()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            physics.step()
        best = min(best, (time.perf_counter() - start) / steps * 1e6)
    return best


def controller_states(task_env, batch: int, count: int, spread, rng: np.random.Generator):
    """``q``, ``q̇`` arrays ``(count, batch, n)``: uniform around the env's start pose (at rest)."""
    q0 = np.asarray(task_env.config["start_q"], dtype=float)
    q = q0 + rng.uniform(-spread.q, spread.q, (count, batch, q0.size))
    qd = rng.uniform(-spread.qd, spread.qd, (count, batch, q0.size))
    return q, qd


def time_controller(controller: HierarchicalController, q, qd, commands, repeats: int) -> float:
    """µs of one ``controller.solve``: the mean over the states, best of ``repeats`` passes (after a
    warm-up of 10)."""
    states = [tuple(torch.from_numpy(x[i]) for x in (q, qd, commands)) for i in range(len(q))]
    for s in states[:10]:
        controller.solve(*s)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for s in states:
            controller.solve(*s)
        best = min(best, (time.perf_counter() - start) / len(states) * 1e6)
    return best


def time_policy_steps(env, steps: int, repeats: int, warmup: int = 3) -> float:
    """ms of one policy step of ``env`` under random actions (auto-reset on done): the mean over
    ``steps`` steps from a reset, best of ``repeats`` passes."""
    env.set_seed(0)
    td = env.reset()
    env.rollout(warmup, auto_reset=False, tensordict=td, break_when_any_done=False)
    best = float("inf")
    for _ in range(repeats):
        td = env.reset()
        start = time.perf_counter()
        env.rollout(steps, auto_reset=False, tensordict=td, break_when_any_done=False)
        best = min(best, (time.perf_counter() - start) / steps * 1e3)
    return best


def _experiment_env(env_cfg, safety_cfg, episode, num_envs: int = 1, threads: int | None = None):
    if threads is not None:  # a ParallelEnv worker
        torch.set_num_threads(threads)
    batch = {"num_envs": num_envs} if num_envs > 1 else {}  # a single env: as on versions before num_envs
    return make_experiment_env(env_cfg, safety_cfg, **episode, **batch)


def training_throughput(cfg: DictConfig, algo: str, workdir: Path, parallel: int = 1) -> dict:
    """Run ``scripts/train.py`` and read back its episodes: policy steps per second (rollouts and
    updates, from the episodes' own wall times) and the process's whole wall time. ``parallel > 1``:
    ``parallel`` episodes played together (``train.parallel_episodes``), once."""
    run_dir = workdir / f"{algo}_parallel{parallel}"
    episodes = cfg.train_episodes if parallel == 1 else parallel
    command = [sys.executable, str(TRAIN_SCRIPT), f"env={cfg.train_env}", f"algo={algo}", "safety=nullspace",
               f"seed={cfg.seed}", f"train.episodes={episodes}", f"train.parallel_episodes={parallel}",
               "progress_bar=false", f"torch_threads={cfg.torch_threads}", f"hydra.run.dir={run_dir}",
               *cfg.train_overrides]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    process_s = time.perf_counter() - start
    episodes = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    steps = sum(e["steps"] for e in episodes)
    wall = sum(e["wall_s"] for e in episodes)
    return {"policy_steps": steps, "episode_wall_s": wall, "process_wall_s": process_s,
            "policy_steps_per_s": steps / wall}


#: The dense work of the networks, forward and backward: matrix products, activations, normalization.
NETWORK_KERNELS = frozenset({
    "aten::mm", "aten::addmm", "aten::bmm", "aten::tanh", "aten::tanh_backward", "aten::clamp_min", "aten::relu",
    "aten::threshold_backward", "aten::native_layer_norm", "aten::native_layer_norm_backward",
    "aten::native_batch_norm", "aten::native_batch_norm_backward",
})


def network_kernel_ms(agent, nothing_new, steps: int) -> float:
    """ms per gradient step spent in :data:`NETWORK_KERNELS` (their own CPU time under
    ``torch.profiler``) over one ``agent.update(nothing_new)`` of ``steps`` steps; what is left of a
    step is the many small operations of the replay, the loss modules, the optimizers and the target
    update."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        agent.update(nothing_new)
    own_us = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in NETWORK_KERNELS)
    return own_us / 1e3 / steps


def time_gradient_steps(cfg: DictConfig, algo: str, obs_dim: int, action_spec) -> tuple[float, int, float]:
    """ms of one gradient step of ``algo`` (``conf/algo/<algo>.yaml``, the ``train_env`` schedule's
    batch size): the mean over ``gradient_steps`` steps on a replay of ``gradient_replay`` random
    transitions, best of ``repeats`` passes (after one pass of warm-up); the batch size; and the ms
    of a step in the networks' kernels (:func:`network_kernel_ms`)."""
    algo_cfg = OmegaConf.to_container(OmegaConf.load(CONF / "algo" / f"{algo}.yaml"), resolve=True)
    schedule = OmegaConf.to_container(OmegaConf.load(CONF / "train" / f"{cfg.train_env}.yaml"), resolve=True)
    agent = make_agent(algo_cfg, obs_dim, action_spec, {**schedule, "updates_per_episode": int(cfg.gradient_steps)})
    if not hasattr(agent, "replay"):
        raise ValueError(f"train_algos: {algo!r} learns without a replay; gradient steps are timed for ddpg and naf")
    n, g = int(cfg.gradient_replay), torch.Generator().manual_seed(int(cfg.seed))
    low, high = action_spec.space.low.float(), action_spec.space.high.float()
    flags = {k: torch.zeros(n, 1, dtype=torch.bool) for k in ("done", "terminated", "violation")}
    transitions = TensorDict({
        "observation": torch.randn(n, obs_dim, generator=g),
        "action": low + (high - low) * torch.rand(n, *low.shape, generator=g),
        "next": {"observation": torch.randn(n, obs_dim, generator=g), "reward": torch.randn(n, 1, generator=g), **flags},
    }, batch_size=[n])
    agent.update(transitions)  # stores them; the warm-up pass
    best = float("inf")
    for _ in range(cfg.repeats):
        start = time.perf_counter()
        agent.update(transitions[:0])
        best = min(best, (time.perf_counter() - start) / int(cfg.gradient_steps) * 1e3)
    return best, agent.batch_size, network_kernel_ms(agent, transitions[:0], int(cfg.gradient_steps))


def check_config(cfg: DictConfig) -> None:
    """Refuse settings the run could only fail on later, or that it does not have (a misspelt one
    would be ignored), naming the key."""
    known("", cfg, file_settings(CONF / "bench.yaml"))
    known("episode", cfg.episode, EPISODE_SETTINGS)
    choices("qp_solvers", cfg.qp_solvers, SOLVERS)
    for key in ("repeats", "physics_steps", "controller_states", "env_policy_steps", "batch_policy_steps",
                "gradient_steps", "gradient_replay", "train_episodes", "torch_threads"):
        integer(key, cfg[key], 1)
    integer("seed", cfg.seed, 0)
    # A P of 1 would be the one-at-a-time run of train_episodes again (and in its directory).
    for key, values, low in (("batch_sizes", cfg.batch_sizes, 2), ("parallel_workers", cfg.parallel_workers, 1),
                             ("train_parallel_episodes", cfg.train_parallel_episodes, 2)):
        for value in values:
            integer(f"{key} entry", value, low)
    if cfg.batch_env not in cfg.envs:  # its controller also gives controller_over_physics
        raise ValueError(f"batch_env {cfg.batch_env!r} must be one of envs {list(cfg.envs)}")
    schedule_path = CONF / "train" / f"{cfg.train_env}.yaml"
    if not schedule_path.is_file():
        raise ValueError(f"train_env {cfg.train_env!r}: no schedule {schedule_path}")
    schedule = OmegaConf.load(schedule_path)
    for algo in cfg.train_algos:
        if algo not in ("ddpg", "naf"):  # the gradient steps are timed on a replay
            raise ValueError(f"train_algos: {algo!r}; the gradient steps are timed for ddpg and naf (replay learners)")
        batch = schedule.get("batch_size", OmegaConf.load(CONF / "algo" / f"{algo}.yaml").batch_size)
        if int(cfg.gradient_replay) < int(batch):  # the agent would make no step at all
            raise ValueError(f"gradient_replay ({cfg.gradient_replay}) must hold at least one batch of {algo} "
                             f"({batch}, on {cfg.train_env})")


@hydra.main(config_path="../conf", config_name="bench", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng(cfg.seed)
    safety = OmegaConf.to_container(cfg.safety, resolve=True)
    baseline = {**safety, "mode": "baseline"}
    out: dict = {"torch_threads": torch.get_num_threads(), "load_average": os.getloadavg()[0]}
    rows: list[tuple[str, str, float]] = []  # (section, label, value) for the table

    env_cfgs = {name: load_env_config(name) for name in cfg.envs}
    tasks = {name: make_env(cfg=c) for name, c in env_cfgs.items()}
    sub_steps = {}
    for name, task in tasks.items():
        dt = float(task.config["control_timestep"])
        physics_per_control = round(dt / task.physics.model.opt.timestep)
        us = time_physics_step(task, cfg.physics_steps, cfg.repeats)
        out[f"physics_us_{name}"] = round(us, 2)
        out[f"physics_us_per_control_step_{name}"] = round(us * physics_per_control, 2)
        rows.append(("physics", f"{name}: one mj_step (µs)", us))
        rows.append(("physics", f"{name}: one control period, {physics_per_control} mj_steps (µs)",
                     us * physics_per_control))
        sub_steps[name] = policy_steps_per_decision(dt, cfg.episode.policy_rate_hz)

    def controller(task, levels, solver):
        dt = float(task.config["control_timestep"])
        built = build_levels(task.robot, levels, dt)
        return HierarchicalController(task.robot, built, dt, regularization=safety["regularization"], solver=solver,
                                      qp_settings=safety["qp"])

    for name, task in tasks.items():
        for phase, levels in safety_phases(task.safety_config).items():
            controllers = {solver: controller(task, levels, solver) for solver in cfg.qp_solvers}
            q, qd = controller_states(task, 1, cfg.controller_states, cfg.state_spread, rng)
            commands = rng.uniform(-1.0, 1.0, (len(q), 1, controllers[cfg.qp_solvers[0]].command_task.dim))
            for solver, ctrl in controllers.items():
                us = time_controller(ctrl, q, qd, commands, cfg.repeats)
                out[f"controller_us_{name}_{phase}_{solver}"] = round(us, 1)
                rows.append(("controller", f"{name} {phase}, batch 1, {solver} (µs)", us))
    for big in sorted(cfg.batch_sizes)[-1:]:  # the largest batch, if any
        task = tasks[cfg.batch_env]
        levels = next(iter(safety_phases(task.safety_config).values()))
        controllers = {solver: controller(task, levels, solver) for solver in cfg.qp_solvers}
        q, qd = controller_states(task, big, max(cfg.controller_states // 10, 5), cfg.state_spread, rng)
        commands = rng.uniform(-1.0, 1.0, (len(q), big, controllers[cfg.qp_solvers[0]].command_task.dim))
        for solver, ctrl in controllers.items():
            us = time_controller(ctrl, q, qd, commands, cfg.repeats) / big
            out[f"controller_us_per_env_{cfg.batch_env}_batch{big}_{solver}"] = round(us, 1)
            rows.append(("controller", f"{cfg.batch_env}, batch {big}, {solver}, per env (µs)", us))

    # The default (first) solver under the plain keys, the others with "_<solver>" appended.
    suffixes = {solver: "" if i == 0 else f"_{solver}" for i, solver in enumerate(cfg.qp_solvers)}
    modes = [(f"nullspace{suffixes[solver]}", {**safety, "qp_solver": solver}) for solver in cfg.qp_solvers]
    modes.append(("baseline", {**baseline, "qp_solver": cfg.qp_solvers[0]}))
    for name in cfg.envs:
        for mode, safety_cfg in modes:
            env = _experiment_env(env_cfgs[name], safety_cfg, cfg.episode)
            ms = time_policy_steps(env, cfg.env_policy_steps, cfg.repeats)
            env.close()
            out[f"env_ms_per_policy_step_{name}_{mode}"] = round(ms, 2)
            out[f"env_ms_per_control_step_{name}_{mode}"] = round(ms / sub_steps[name], 3)
            rows.append(("env step", f"{name} {mode}: one policy step (ms)", ms))
            rows.append(("env step", f"{name} {mode}: per control step (ms)", ms / sub_steps[name]))

    train_env = _experiment_env(load_env_config(cfg.train_env), safety, cfg.episode)
    obs_dim, action_spec = train_env.observation_spec[OBSERVATION_KEY].shape[-1], train_env.action_spec
    train_env.close()
    for algo in cfg.train_algos:
        ms, batch, kernel_ms = time_gradient_steps(cfg, algo, obs_dim, action_spec)
        out[f"gradient_step_ms_{algo}"] = round(ms, 3)
        out[f"gradient_step_network_kernel_ms_{algo}"] = round(kernel_ms, 3)
        rows.append(("training", f"{cfg.train_env} {algo}: one gradient step, batch {batch} (ms)", ms))
        rows.append(("training", f"{cfg.train_env} {algo}: of which in the networks' kernels (ms)", kernel_ms))
    with tempfile.TemporaryDirectory() as tmp:
        for algo in cfg.train_algos:
            r = training_throughput(cfg, algo, Path(tmp))
            out[f"train_policy_steps_per_s_{algo}"] = round(r["policy_steps_per_s"], 2)
            out[f"train_process_wall_s_{algo}"] = round(r["process_wall_s"], 1)
            rows.append(("training", f"{cfg.train_env} {algo}: policy steps/s incl. updates", r["policy_steps_per_s"]))
            rows.append(("training", f"{cfg.train_env} {algo}: {r['policy_steps']} policy steps, process wall (s)",
                         r["process_wall_s"]))
        for parallel in cfg.train_parallel_episodes:
            for algo in cfg.train_algos:
                r = training_throughput(cfg, algo, Path(tmp), parallel)
                out[f"train_policy_steps_per_s_{algo}_parallel{parallel}"] = round(r["policy_steps_per_s"], 2)
                rows.append(("training", f"{cfg.train_env} {algo}, {parallel} episodes at once: policy steps/s incl. "
                             "updates", r["policy_steps_per_s"]))

    name = cfg.batch_env
    n = sub_steps[name]
    for workers in cfg.parallel_workers:
        env = ParallelEnv(workers, functools.partial(_experiment_env, env_cfgs[name], modes[0][1], cfg.episode,
                                                     threads=cfg.torch_threads))
        ms = time_policy_steps(env, cfg.batch_policy_steps, cfg.repeats) / workers / n
        env.close()
        out[f"parallel{workers}_ms_per_env_control_step"] = round(ms, 3)
        rows.append(("batches", f"{name} ParallelEnv, {workers} worker(s), {cfg.qp_solvers[0]}: per env per control step (ms)", ms))
    for (mode, safety_cfg), solver in zip(modes, cfg.qp_solvers):
        for b in cfg.batch_sizes:
            env = _experiment_env(env_cfgs[name], safety_cfg, cfg.episode, num_envs=b)
            ms = time_policy_steps(env, cfg.batch_policy_steps, cfg.repeats) / b / n
            env.close()
            out[f"batch{b}_ms_per_env_control_step{suffixes[solver]}"] = round(ms, 3)
            rows.append(("batches", f"{name} batch of {b}, {solver}: per env per control step (ms)", ms))
        if 64 in cfg.batch_sizes:  # the ratio the targets are stated in
            single = out[f"env_ms_per_control_step_{name}_{mode}"]
            out[f"batch64_speedup_per_env{suffixes[solver]}"] = round(
                single / out[f"batch64_ms_per_env_control_step{suffixes[solver]}"], 2)

    first = cfg.qp_solvers[0]
    base_phase = next(iter(safety_phases(tasks[name].safety_config)))
    out["controller_over_physics"] = round(
        out[f"controller_us_{name}_{base_phase}_{first}"] / out[f"physics_us_per_control_step_{name}"], 1)

    print(f"torch threads {out['torch_threads']}, load average at start {out['load_average']:.2f}")
    section = None
    for sec, label, value in rows:
        if sec != section:
            print(f"-- {sec}")
            section = sec
        print(f"  {label:<72}{value:>12.3f}")
    print(f"  {'controller_over_physics':<72}{out['controller_over_physics']:>12.1f}")
    for solver, suffix in suffixes.items():
        if f"batch64_speedup_per_env{suffix}" in out:
            print(f"  {f'batch64_speedup_per_env ({solver})':<72}{out[f'batch64_speedup_per_env{suffix}']:>12.2f}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
