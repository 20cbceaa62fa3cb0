"""Why a run's greedy policy does or does not switch phase: the rows that block the safe entry.

    python scripts/inspect_switch.py run=multirun/table3/panda_book/naf/nullspace_0.02/seed0

Plays one episode of the run's saved greedy policy (``policy.pt``) on the run's own env (its
recorded settings, :func:`nullspace_rl.training.provenance.run_config`; seeded with its seed) and
prints, as its last line, JSON: the episode's steps, return, success and switches, the phase it
ended in, its last command and the largest error of each active constraint over its last policy
step, and for every switch out of that phase whether its conditions other than the safe entry hold
at the episode's last state, and the rows of the target phase's constraints that fail the
safe-entry check there
(:func:`nullspace_rl.transforms.unsafe_entry_rows` with the margin and tolerance of the switch's
``target_phase_safe``, or none of either when it has no such part): ``{"task", "row", "error",
"rate"}``, largest error first, at most ``max_rows``. A run that has not finished (no
``summary.json``) is refused, as is a setting that ``conf/inspect_switch.yaml`` does not have.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from nullspace_rl.evaluation import run_episode
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.policies import load_policy
from nullspace_rl.settings import file_settings, known
from nullspace_rl.training.provenance import run_path, run_setup
from nullspace_rl.transforms import ConstraintMonitor, build_condition, unsafe_entry_rows

ENTRY = "target_phase_safe"


def switch_report(monitor: ConstraintMonitor, switch: dict, state, tensordict, max_rows: int) -> dict:
    """The switch's other conditions at ``state`` and the rows that block its safe entry (the target
    phase's constraints as the env's monitor holds them)."""
    condition = switch["condition"]
    parts = condition["of"] if condition.get("type") == "all" else [condition]
    entry = next((p for p in parts if p.get("type") == ENTRY), {})
    others = [build_condition(monitor.robot, p, f"switch.condition[{i}]") for i, p in enumerate(parts)
              if p.get("type") != ENTRY]
    tasks = monitor.phase_tasks[monitor.phase_names.index(switch["to"])]
    return {
        "to": switch["to"],
        "other_conditions_hold": all(bool(c(state, tensordict)[0]) for c in others),
        "unsafe_rows": unsafe_entry_rows(tasks, state, entry)[:max_rows],
    }


#: The settings of conf/inspect_switch.yaml; a misspelt ``+key=...`` is refused, not ignored.
SETTINGS = file_settings(Path(__file__).resolve().parents[1] / "conf" / "inspect_switch.yaml")


@hydra.main(config_path="../conf", config_name="inspect_switch", version_base="1.3")
def main(cfg: DictConfig) -> None:
    known("", cfg, SETTINGS)
    run = run_path(cfg.run)
    if isinstance(cfg.max_rows, bool) or not isinstance(cfg.max_rows, int) or cfg.max_rows < 1:
        raise ValueError(f"max_rows must be an integer >= 1, got {cfg.max_rows!r}")
    run_cfg, policy = run_setup(run, [], ())  # a finished run's policy and settings
    safety = OmegaConf.to_container(run_cfg.env.safety, resolve=True)
    if not safety.get("switches"):
        raise ValueError(f"{run}: the env {run_cfg.env.name!r} has no phase switches")
    torch.manual_seed(int(run_cfg.seed))
    env = make_experiment_env(run_cfg.env, run_cfg.safety, **run_cfg.episode)
    env.set_seed(int(run_cfg.seed))
    rollout, stats = run_episode(env, load_policy(str(policy), env), int(run_cfg.episode.max_policy_steps))
    last = rollout[-1]["next"]
    monitor = next(t for t in env.transform if isinstance(t, ConstraintMonitor))
    state = monitor.robot.state(last["joint_position"].reshape(1, -1).double(),
                                last["joint_velocity"].reshape(1, -1).double())
    phase = monitor.phase_names[int(last["phase"].reshape(-1)[0])]
    switches = [switch_report(monitor, s, state, last, cfg.max_rows) for s in safety["switches"] if s["from"] == phase]
    print(json.dumps({"run": str(run), "steps": stats.steps, "return": stats.episode_return, "success": stats.success,
                      "phase_switches": stats.phase_switches, "final_phase": phase, "final_action": stats.final_action,
                      "final_constraint_error": stats.final_constraint_error, "switches": switches}))


if __name__ == "__main__":
    main()
