"""Saving and restoring a training run, and the final policy file.

- ``checkpoint.pt`` (written after every episode, atomically): the episode count, every module's and
  optimizer's ``state_dict``, the torch RNG state, the replay writer's state, and the name of the
  directory beside it that holds the replay buffer of that episode, ``replay-<episodes>/``: the
  filled part of its storage as a memory-mapped TensorDict (``transitions/``; the storage itself is
  allocated at full capacity, 10⁶ transitions, and most of it is empty). That directory is written
  before the checkpoint that names it and the previous one removed after it, so a run stopped at any
  moment keeps a checkpoint and the replay that belongs to it. Both are flushed to disk (``fsync``)
  before the checkpoint is renamed into place, so that a machine that went down does not leave a
  checkpoint naming data that never reached the disk; the checkpoint also records the size of every
  file of the replay, and a replay whose files do not have them is refused on loading (a damaged
  memory-mapped file would otherwise load padded with zeros).
- ``policy.pt``: what evaluation needs to rebuild the greedy policy (algorithm, sizes, bounds,
  network width) and its weights.

Everything is loaded with ``torch.load(weights_only=True)``: tensors and plain containers only.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import torch
from tensordict import TensorDict

from nullspace_rl.objectives import (
    DeterministicActor,
    make_ddpg_actor_critic,
    make_naf_network,
    make_reinforce_policy,
)
from nullspace_rl.training.files import fsync, replace_with

POLICY_FORMAT = "nullspace_rl.policy/1"
CHECKPOINT_FORMAT = "nullspace_rl.checkpoint/1"


class CheckpointError(RuntimeError):
    """A checkpoint or policy file is missing, of another format, or does not fit the env."""


_TRANSITIONS = "transitions"  # the filled part of the replay's storage, in a checkpoint's replay directory


def _atomic_save(obj, path: Path) -> None:
    replace_with(path, lambda tmp: torch.save(obj, tmp))


def _file_sizes(directory: Path) -> dict[str, int]:
    """``{path relative to directory: size in bytes}`` of every file below ``directory``."""
    return {f.relative_to(directory).as_posix(): f.stat().st_size for f in sorted(directory.rglob("*")) if f.is_file()}


def save_checkpoint(run_dir: Path, agent, episodes_done: int) -> None:
    """State after ``episodes_done`` episodes; the replay buffer (if any) is written first, into a
    directory of its own, and the replay directories of earlier checkpoints are removed last."""
    replay = getattr(agent, "replay", None)
    replay_dir = None
    if replay is not None:
        replay_dir = f"replay-{int(episodes_done)}"
        tmp = run_dir / (replay_dir + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        if len(replay):
            replay.storage[: len(replay)].memmap(tmp / _TRANSITIONS)
        for path in [*tmp.rglob("*"), tmp]:
            fsync(path)
        shutil.rmtree(run_dir / replay_dir, ignore_errors=True)
        os.replace(tmp, run_dir / replay_dir)
        replay_files = _file_sizes(run_dir / replay_dir)
    state = {
        "format": CHECKPOINT_FORMAT,
        "episodes_done": int(episodes_done),
        "modules": {name: m.state_dict() for name, m in agent.modules().items()},
        "torch_rng": torch.get_rng_state(),
        "replay_len": 0 if replay is None else len(replay),
        "replay_writer": None if replay is None else replay.writer.state_dict(),
        "replay_dir": replay_dir,
        "replay_files": replay_files if replay_dir is not None else None,
    }
    _atomic_save(state, run_dir / "checkpoint.pt")
    _remove_replays(run_dir, keep=replay_dir)


def _remove_replays(run_dir: Path, keep: str | None) -> None:
    """Remove the replay directories of ``run_dir`` but ``keep`` (those of earlier checkpoints, and
    one a stopped save left half written)."""
    for old in [run_dir / "replay", *run_dir.glob("replay-*")]:  # "replay": runs saved before replay-<n>
        if old.name != keep and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)


def remove_stale_replays(run_dir: Path) -> None:
    """After :func:`load_checkpoint`: remove the replay directories its checkpoint does not name. A
    run stopped between writing a checkpoint and removing the previous replay keeps both otherwise
    (for good, when it had no episode left to train, so no checkpoint follows)."""
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    _remove_replays(run_dir, keep=state.get("replay_dir") or ("replay" if state.get("replay_len") else None))


def load_checkpoint(run_dir: Path, agent) -> int:
    """Restore ``agent`` from ``run_dir``; returns the number of episodes already done."""
    path = run_dir / "checkpoint.pt"
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path} (a run saves one after each episode)")
    try:
        state = torch.load(path, weights_only=True)
    except Exception as exc:  # noqa: BLE001  (a cut-short or overwritten file: torch's own error names no path)
        raise CheckpointError(f"{path}: unreadable ({type(exc).__name__}: {str(exc)[:200]}); the run cannot be "
                              "resumed from it") from exc
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint (format {state.get('format')!r})")
    for name, module in agent.modules().items():
        module.load_state_dict(state["modules"][name])
    torch.set_rng_state(state["torch_rng"])
    replay = getattr(agent, "replay", None)
    if replay is not None and state["replay_len"]:
        directory = run_dir / (state.get("replay_dir") or "replay")  # "replay": checkpoints saved before replay-<n>
        if not directory.is_dir():
            raise CheckpointError(f"{path} names the replay buffer {directory}, which is missing")
        if (directory / _TRANSITIONS).is_dir() or state.get("replay_files") is not None:
            _check_sizes(directory, state.get("replay_files"))  # names the files missing or cut short
            replay.extend(TensorDict.load_memmap(directory / _TRANSITIONS))
            replay.writer.load_state_dict(state["replay_writer"])  # where the next transition goes
        else:  # the whole buffer, written by ReplayBuffer.dumps (checkpoints of earlier versions)
            replay.loads(directory)
        if len(replay) != state["replay_len"]:
            raise CheckpointError(f"{directory}: holds {len(replay)} transitions, the checkpoint {state['replay_len']}")
    return int(state["episodes_done"])


def _check_sizes(directory: Path, expected: dict[str, int] | None) -> None:
    """``CheckpointError`` naming the files of ``directory`` whose sizes are not those recorded
    (``None``: a checkpoint saved before it recorded them)."""
    if expected is None:
        return
    found = _file_sizes(directory)
    bad = sorted(k for k in set(expected) | set(found) if expected.get(k) != found.get(k))
    if bad:
        raise CheckpointError(f"{directory}: damaged, these files do not have the sizes the checkpoint recorded: "
                              f"{bad[:5]} (bytes recorded {[expected.get(k) for k in bad[:5]]}, found "
                              f"{[found.get(k) for k in bad[:5]]})")


def save_policy(path: Path, algo: str, agent, obs_dim: int, action_spec, hidden: int,
                input_norm: str = "none", num_hidden_layers: int | None = None) -> None:
    """The greedy policy: enough to rebuild it with the builders of :mod:`nullspace_rl.objectives`
    (``input_norm`` and ``num_hidden_layers``: NAF's observation normalization and torso depth,
    ``algo.input_norm`` and ``algo.num_hidden_layers``; ``None``: the builder's default)."""
    _atomic_save({
        "format": POLICY_FORMAT,
        "algo": algo,
        "obs_dim": int(obs_dim),
        "action_dim": int(action_spec.shape[-1]),
        "action_low": action_spec.space.low.detach().clone(),
        "action_high": action_spec.space.high.detach().clone(),
        "hidden": int(hidden),
        "input_norm": input_norm,
        **({} if num_hidden_layers is None else {"num_hidden_layers": int(num_hidden_layers)}),
        "state_dict": _unwrapped(agent.greedy).state_dict(),
    }, path)


def _unwrapped(policy):
    """The module whose parameters a policy file holds (a DeterministicActor's under its actor's keys)."""
    return policy.actor if isinstance(policy, DeterministicActor) else policy


def load_actor(path: Path, env):
    """The greedy policy saved in ``path``, checked against ``env``'s observation and action sizes
    and its action bounds."""
    from nullspace_rl.experiment import OBSERVATION_KEY

    try:
        state = torch.load(path, weights_only=True)
    except Exception as exc:  # noqa: BLE001  (as in load_checkpoint: torch's own error names no path)
        raise CheckpointError(f"{path}: unreadable ({type(exc).__name__}: {str(exc)[:200]})") from exc
    if not isinstance(state, dict) or state.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"{path}: not a {POLICY_FORMAT} policy file")
    obs_dim = env.observation_spec[OBSERVATION_KEY].shape[-1]
    action_dim = env.action_spec.shape[-1]
    if (state["obs_dim"], state["action_dim"]) != (obs_dim, action_dim):
        raise CheckpointError(
            f"{path}: policy for observation/action sizes {state['obs_dim']}/{state['action_dim']}, "
            f"the env has {obs_dim}/{action_dim}"
        )
    low, high = env.action_spec.space.low, env.action_spec.space.high
    saved_low, saved_high = state["action_low"], state["action_high"]
    if not (torch.allclose(saved_low.to(low), low) and torch.allclose(saved_high.to(high), high)):
        raise CheckpointError(  # e.g. trained with another safety.command_bound: its commands would be clipped
            f"{path}: policy for the action bounds {saved_low.tolist()} .. {saved_high.tolist()}, the env's are "
            f"{low.tolist()} .. {high.tolist()} (safety.command_bound)"
        )
    args = (obs_dim, action_dim, saved_low, saved_high, state["hidden"])
    if state["algo"] == "naf":
        layers = {"num_hidden_layers": state["num_hidden_layers"]} if "num_hidden_layers" in state else {}
        actor = make_naf_network(*args, input_norm=state.get("input_norm", "none"), **layers).greedy_actor()
    elif state["algo"] == "ddpg":
        actor = make_ddpg_actor_critic(*args)[0]
    elif state["algo"] == "reinforce":
        actor = make_reinforce_policy(*args)
        actor.load_state_dict(state["state_dict"])
        return DeterministicActor(actor)
    else:
        raise CheckpointError(f"{path}: unknown algorithm {state['algo']!r}")
    actor.load_state_dict(state["state_dict"])
    return actor.eval()
