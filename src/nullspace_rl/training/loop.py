"""Algorithm 1 of the paper: train a policy in the null space of higher-ranked constraints.

Per episode: set the exploration noise; reset the env (constraint phase C0); act until the goal is
reached, a constraint is violated or ``max_policy_steps`` pass (phases switch inside the env);
store the transitions (DDPG and NAF: all but a violating one); update the policy once the episode
is over. Null space and baseline run through this same loop and differ only in ``cfg.safety``.

Every episode ends with a checkpoint (every ``P``-th, below), so ``resume=true`` continues after the
last finished episode.

**Episodes played together** (``train.parallel_episodes = P > 1``): ``P`` envs stepped as one batch
(``make_experiment_env(num_envs=P)``: one safety layer solves their QPs together) play ``P``
episodes at once with the same policy, each until its own end; then each episode, in order, is
stored and updated on as if it had been played alone (the same gradient steps per episode), and the
checkpoint follows the last of them. What differs from ``P = 1``: the exploration scale of all ``P``
episodes is that of the first of them, and episodes 2..P were played before the updates of the
episodes before them. Each episode's ``wall_s`` is its share (1/P) of the batch's play plus its own
update.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import torch
from omegaconf import DictConfig
from torchrl.envs import InitTracker
from tqdm import tqdm

from nullspace_rl.evaluation import constraint_names, episode_stats, split_episodes
from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
from nullspace_rl.objectives import NonFiniteLossError
from nullspace_rl.settings import known
from nullspace_rl.training.agents import SCHEDULED_SETTINGS, make_agent
from nullspace_rl.training.checkpoint import load_checkpoint, remove_stale_replays, save_checkpoint, save_policy
from nullspace_rl.training.episode_log import EpisodeLog, check_logger, read_episodes
from nullspace_rl.training.files import replace_text
from nullspace_rl.training.provenance import (first_difference, read_run_info, record_start, recorded_settings, run_lock,
                                              run_settings, with_added_settings)

log = logging.getLogger(__name__)


#: A finished run's files (written at its end): a directory holding one of them is not started afresh.
FINISHED_RUN_FILES = ("summary.json", "policy.pt")


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite action or loss, or a run directory in the way)."""


class _CheckedPolicy(torch.nn.Module):
    """Calls ``policy`` and refuses a non-finite action, naming the episode(s) and step."""

    def __init__(self, policy):
        super().__init__()
        self.policy, self.episode, self.count, self.step = policy, 0, 1, 0

    def forward(self, tensordict):
        out = self.policy(tensordict)
        if not torch.isfinite(out["action"]).all():
            played = (f"episode {self.episode}" if self.count == 1
                      else f"episodes {self.episode}-{self.episode + self.count - 1}")
            raise TrainingError(f"{played}, step {self.step}: the policy's action is not finite")
        self.step += 1
        return out


def parallel_episodes(cfg: DictConfig):
    """``train.parallel_episodes``, 1 for a schedule without it (checked by :func:`check_run_settings`)."""
    return cfg.train.get("parallel_episodes", 1)


def _resumable(settings: dict) -> dict:
    """The settings a resumed run must share with its first start: all but ``train.episodes``
    (a run may be resumed to train for longer); settings added since a run was recorded have
    their earlier values (:func:`~nullspace_rl.training.provenance.with_added_settings`)."""
    settings = with_added_settings(settings)
    return {**settings, "train": {k: v for k, v in settings["train"].items() if k != "episodes"}}


#: The settings of a task's training schedule (``conf/train/<env>.yaml``) and of an episode
#: (``conf/episode/``): a mistyped one would leave the default in force, silently.
TRAIN_SETTINGS = ("episodes", "noise_scale", "noise_scale_end", "exploration_end", "parallel_episodes",
                  *SCHEDULED_SETTINGS)
EPISODE_SETTINGS = ("policy_rate_hz", "max_policy_steps", "hold_reward")
#: The top-level settings of ``conf/config.yaml`` with its groups.
RUN_TOP_SETTINGS = ("env", "algo", "safety", "episode", "train", "seed", "resume", "logger", "progress_bar",
                    "torch_threads")


def _logged_episodes(run_dir: Path) -> int:
    """The complete lines of the run's ``episodes.jsonl`` (0 without one)."""
    path = run_dir / "episodes.jsonl"
    return path.read_bytes().count(b"\n") if path.is_file() else 0


def check_run_settings(cfg: DictConfig) -> None:
    """``TrainingError`` naming top-level settings, or settings of ``train`` or ``episode``, that are not
    theirs (:data:`RUN_TOP_SETTINGS`, :data:`TRAIN_SETTINGS`, :data:`EPISODE_SETTINGS`), or the first
    setting of the wrong kind (``train.episodes`` and ``torch_threads`` integers >= 1, ``seed`` an
    integer in [0, 2**32), ``train.parallel_episodes`` an integer >= 1 that divides
    ``train.episodes``, ``resume`` and ``progress_bar`` True or False, and not
    ``algo.store_violating=false`` with ``safety.terminate=false``), or ``ValueError`` for a ``logger``
    that is not one of ``LOGGERS`` or cannot be imported; checked before the run directory is touched."""
    try:  # e.g. +resum=true
        for group, settings, names in (("", cfg, RUN_TOP_SETTINGS), ("train", cfg.train, TRAIN_SETTINGS),
                                       ("episode", cfg.episode, EPISODE_SETTINGS)):
            known(group, settings, names)
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    for name, value, minimum in (("train.episodes", cfg.train.episodes, 1), ("torch_threads", cfg.torch_threads, 1),
                                 ("seed", cfg.seed, None), ("train.parallel_episodes", parallel_episodes(cfg), 1)):
        if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
            raise TrainingError(f"{name} must be an integer{f' >= {minimum}' if minimum is not None else ''}, got {value!r}")
    if not 0 <= cfg.seed < 2**32:  # numpy's seeds, which the env's is
        raise TrainingError(f"seed must lie in [0, 2**32), got {cfg.seed}")
    parallel = parallel_episodes(cfg)
    if cfg.train.episodes % parallel:
        raise TrainingError(f"train.episodes ({cfg.train.episodes}) must be a multiple of train.parallel_episodes "
                            f"({parallel}): the episodes are played {parallel} at a time")
    for name in ("resume", "progress_bar"):
        if not isinstance(cfg[name], bool):
            raise TrainingError(f"{name} must be true or false, got {cfg[name]!r}")
    if cfg.algo.get("store_violating") is False and cfg.safety.get("terminate") is False:
        raise TrainingError(
            "algo.store_violating=false with safety.terminate=false: the monitor's penalty falls only on the "
            "violating transitions, which are then not stored, so the learner would never see a penalty; "
            "set algo.store_violating=true, or safety.terminate=true")
    check_logger(cfg.logger)


def train(cfg: DictConfig, run_dir: Path) -> dict:
    """Run (or resume) one training run in ``run_dir``; returns the summary printed as JSON.

    The run holds ``run_dir`` exclusively while it trains (``run_dir/.lock``): a second process
    starting in the same directory, e.g. two jobs of a sweep whose directory names omit the swept
    setting, is refused instead of writing into the same files. A directory holding a finished run
    (:data:`FINISHED_RUN_FILES`) is continued only from its checkpoint (``resume=true``), never
    started afresh."""
    check_run_settings(cfg)
    with run_lock(run_dir):
        return _train(cfg, run_dir)


def _train(cfg: DictConfig, run_dir: Path) -> dict:
    torch.set_num_threads(int(cfg.torch_threads))
    torch.manual_seed(int(cfg.seed))
    parallel = parallel_episodes(cfg)
    env = make_experiment_env(cfg.env, cfg.safety, **cfg.episode, num_envs=parallel)
    env.append_transform(InitTracker())
    env.set_seed(int(cfg.seed))
    obs_dim = env.observation_spec[OBSERVATION_KEY].shape[-1]
    action_spec = env.action_spec_unbatched
    agent = make_agent(cfg.algo, obs_dim, action_spec, cfg.train)

    settings = run_settings(cfg)
    start_episode = 0
    finished = [name for name in FINISHED_RUN_FILES if (run_dir / name).exists()]
    if finished and not (run_dir / "checkpoint.pt").exists():
        raise TrainingError(f"{run_dir} holds a finished run ({', '.join(finished)}) but no checkpoint.pt to continue "
                            "it from; a new run there would replace its results: choose another hydra.run.dir")
    logged = _logged_episodes(run_dir)
    if logged > parallel and not (run_dir / "checkpoint.pt").exists():  # a checkpoint follows each batch of episodes
        raise TrainingError(f"{run_dir} holds {logged} logged episodes but no checkpoint.pt (removed: one follows every "
                            f"{parallel} episode(s)); a new run there would replace them: move them aside or choose "
                            "another hydra.run.dir")
    if (run_dir / "checkpoint.pt").exists():
        if not cfg.resume:
            raise TrainingError(f"{run_dir} already holds a run; pass resume=true to continue it, "
                                "or choose another hydra.run.dir")
        recorded = recorded_settings(read_run_info(run_dir))
        diff = None if recorded is None else first_difference(_resumable(recorded), _resumable(settings))
        if diff is not None:
            raise TrainingError(f"{run_dir} was started with other settings, {diff} (then vs now); "
                                "resume it with the settings it was started with")
        start_episode = load_checkpoint(run_dir, agent)
        remove_stale_replays(run_dir)
        log.info("resuming after %d episodes", start_episode)
    elif cfg.resume:  # e.g. a run directory named by the time of the start: the same command makes a new one
        log.warning("resume=true, but %s holds no checkpoint: the run starts from its first episode", run_dir)
    episodes = int(cfg.train.episodes)
    if episodes < start_episode:
        raise TrainingError(f"train.episodes={episodes}: {run_dir} has already trained {start_episode} episodes; "
                            f"a run is resumed to train as long or longer")
    # refuses (ValueError) a log that lost an episode the checkpoint covers, before anything changes here
    records = EpisodeLog(run_dir, cfg.logger, resume_from=start_episode)
    # summary.json marks a finished run (scripts/report.py reads only those): a run resumed to train
    # for longer is unfinished again until it writes its new one.
    (run_dir / "summary.json").unlink(missing_ok=True)
    record_start(run_dir, start_episode, settings)
    names = constraint_names(env)
    explore = _CheckedPolicy(agent.explore)
    bar = tqdm(initial=start_episode, total=episodes, desc="episodes", disable=not cfg.progress_bar)
    for first in range(start_episode, episodes, parallel):
        agent.begin_episode(first)
        explore.episode, explore.count, explore.step = first, parallel, 0
        started = time.perf_counter()
        rollout = env.rollout(int(cfg.episode.max_policy_steps), policy=explore,
                              break_when_any_done=parallel == 1, break_when_all_done=parallel > 1)
        play_share = (time.perf_counter() - started) / parallel
        for episode, played in enumerate(split_episodes(rollout), start=first):
            started = time.perf_counter()
            try:
                losses, failure = agent.update(played), None
            except NonFiniteLossError as exc:
                losses, failure = {}, exc
            stats = episode_stats(played, names, play_share + time.perf_counter() - started)
            records.write(episode, stats.as_dict(), losses)
            if failure is not None:  # logged for the diagnosis; no checkpoint covers it, a resume plays it again
                raise TrainingError(f"episode {episode}, update after step {played.shape[0]}: {failure}") from failure
            bar.update(1)
            bar.set_postfix(ret=f"{stats.episode_return:.0f}", success=stats.success, violated=stats.violated)
        save_checkpoint(run_dir, agent, first + parallel)

    save_policy(run_dir / "policy.pt", cfg.algo.name, agent, obs_dim, action_spec, cfg.algo.hidden,
                input_norm=cfg.algo.get("input_norm", "none"), num_hidden_layers=cfg.algo.get("num_hidden_layers"))
    history = read_episodes(records.path)
    last = history[-20:]
    summary = {
        "env": cfg.env.name,
        "algo": cfg.algo.name,
        "safety": cfg.safety.mode,
        "seed": int(cfg.seed),
        "episodes": len(history),
        "success_rate_last20": sum(r["success"] for r in last) / max(len(last), 1),
        "violation_rate": sum(r["violated"] for r in history) / max(len(history), 1),
        "physics_errors": sum(bool(r.get("physics_error")) for r in history),
        "qp_failed_steps": sum(r.get("qp_failed_steps", 0) for r in history),
        "wall_s": round(sum(r["wall_s"] for r in history), 1),
    }
    replace_text(run_dir / "summary.json", json.dumps(summary) + "\n")
    return summary
