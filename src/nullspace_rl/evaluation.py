"""Run episodes and summarise them: return, success, violations, largest constraint errors.

Works on the env of :func:`nullspace_rl.experiment.make_experiment_env` (it reads the entries the
constraint monitor, the constraint phases and the task env write). A violation is a step whose
``violation`` flag is set (some constraint's error above the monitor's threshold); ``max_error`` is
the largest constraint error seen in the episode, measured at every controller step.

The records are finite numbers, so that ``json.dumps(..., allow_nan=False)`` writes them as
standard JSON: a constraint that was never active in an episode has no entry in
``constraint_max_error``, and ``max_error`` is None if no constraint was.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import torch
from tensordict import TensorDictBase


@dataclass
class EpisodeStats:
    """What one episode did. ``constraint_max_error`` maps each constraint active at some step to its
    largest error over the episode (at every controller step while its phase was active);
    ``max_error`` is the largest of them (None if no constraint was ever active);
    ``final_constraint_error`` each constraint active in the last policy step to its largest
    error over that step's controller steps (about 0 for one that holds the arm there);
    ``qp_failed_steps`` counts the policy steps in which some controller step's QP failed at a
    level, ``braked_steps`` those in which one failed at level 0 and the arm braked;
    ``final_action`` is the policy's last command."""

    episode_return: float
    steps: int
    success: bool
    violated: bool
    max_error: float | None
    physics_error: bool
    phase_switches: int
    wall_s: float
    qp_failed_steps: int = 0
    braked_steps: int = 0
    constraint_max_error: dict[str, float] = field(default_factory=dict)
    final_constraint_error: dict[str, float] = field(default_factory=dict)
    final_action: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


def episode_stats(rollout: TensorDictBase, constraint_names, wall_s: float) -> EpisodeStats:
    """Summarise one episode's rollout (a ``[T]`` tensordict as returned by ``env.rollout``)."""
    nxt = rollout["next"]
    errors = nxt["constraint_errors"].reshape(rollout.shape[0], -1)
    active = nxt["constraint_active"].reshape(rollout.shape[0], -1)
    masked = torch.where(active, errors, torch.full_like(errors, -torch.inf))
    per_constraint = masked.max(dim=0).values
    seen = active.any(dim=0)
    max_error = float(nxt["max_constraint_error"].max())
    switches = nxt["phase_switched"].sum().item() if "phase_switched" in nxt.keys() else 0
    return EpisodeStats(
        episode_return=float(nxt["reward"].sum()),
        steps=int(rollout.shape[0]),
        success=bool(nxt["success"][-1].any()),
        violated=bool(nxt["violation"].any()),
        max_error=max_error if math.isfinite(max_error) else None,
        physics_error=bool(nxt["physics_error"].any()),
        phase_switches=int(switches),
        wall_s=float(wall_s),
        qp_failed_steps=_count(nxt, ("nullspace", "qp_failed")),
        braked_steps=_count(nxt, ("nullspace", "braked")),
        constraint_max_error={n: float(v) for n, v, on in zip(constraint_names, per_constraint.tolist(), seen.tolist())
                              if on},
        final_constraint_error={n: float(v) for n, v, on in zip(constraint_names, errors[-1].tolist(),
                                                                 active[-1].tolist()) if on},
        final_action=[float(v) for v in rollout["action"][-1].reshape(-1).tolist()],
    )


def split_episodes(rollout: TensorDictBase) -> list[TensorDictBase]:
    """The episodes of a rollout: ``[rollout]`` for a ``[T]`` rollout; for a ``[B, T]`` one (a batch of
    envs, ``env.rollout(..., break_when_all_done=True)``), element ``b``'s steps up to and including its
    first done step (all ``T`` if it has none), in batch order. Every done entry of the env counts
    (``done``, nested ones included); the steps after an element's end, which TorchRL fills with
    copies of its last step, are left out."""
    if rollout.ndim == 1:
        return [rollout]
    if rollout.ndim != 2:
        raise ValueError(f"a rollout of episodes has the shape [T] or [B, T], got {list(rollout.shape)}")
    batch, steps = rollout.shape
    nxt = rollout.get("next")
    done = torch.zeros(batch, steps, dtype=torch.bool)
    for key in nxt.keys(True, True):
        if (key[-1] if isinstance(key, tuple) else key) == "done":
            done |= nxt.get(key).reshape(batch, steps, -1).any(-1)
    ends = torch.where(done.any(1), done.to(torch.int8).argmax(1) + 1, torch.full((batch,), steps)).tolist()
    return [rollout[b, :end] for b, end in enumerate(ends)]


def run_episode(env, policy, max_steps: int) -> tuple[TensorDictBase, EpisodeStats]:
    """One episode of ``policy`` (a TensorDict module, or None for uniformly random commands)."""
    start = time.perf_counter()
    rollout = env.rollout(max_steps, policy=policy, break_when_any_done=True, auto_reset=True)
    return rollout, episode_stats(rollout, constraint_names(env), time.perf_counter() - start)


def _count(nxt: TensorDictBase, key) -> int:
    """Steps at which the boolean entry ``key`` is set (0 without the entry)."""
    flag = nxt.get(key, None)
    return 0 if flag is None else int(flag.reshape(flag.shape[0], -1).any(-1).sum())


def constraint_names(env) -> list[str]:
    """The monitor's constraint order (the columns of ``constraint_errors``)."""
    from nullspace_rl.transforms import ConstraintMonitor

    for t in env.transform:
        if isinstance(t, ConstraintMonitor):
            return list(t.constraint_names)
    raise ValueError("the env has no ConstraintMonitor transform")


def summarize(stats: list[EpisodeStats]) -> dict:
    """Rates over episodes: ``violation_rate`` is the fraction of episodes with any violation."""
    n = len(stats)
    if n == 0:
        raise ValueError("no episodes to summarise")
    return {
        "episodes": n,
        "violation_rate": sum(s.violated for s in stats) / n,
        "max_error": max((s.max_error for s in stats if s.max_error is not None), default=None),
        "success_rate": sum(s.success for s in stats) / n,
        "physics_errors": sum(s.physics_error for s in stats),
        "qp_failed_steps": sum(s.qp_failed_steps for s in stats),
        "braked_steps": sum(s.braked_steps for s in stats),
        "mean_return": sum(s.episode_return for s in stats) / n,
    }
