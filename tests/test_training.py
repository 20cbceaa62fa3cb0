"""Algorithm 1 end to end: smoke runs of scripts/train.py per algorithm, resume, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nullspace_rl.training import TrainingError, train
from nullspace_rl.training.episode_log import read_episodes
from nullspace_rl.training.provenance import read_run_info, run_command, run_config

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["train.episodes=3", "episode.max_policy_steps=8", "++algo.batch_size=8", "++algo.updates_per_episode=3",
         "progress_bar=false"]


def config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*SMALL, *overrides])


def run_script(*args, timeout=600):
    env = {**os.environ, "MUJOCO_GL": "osmesa", "HYDRA_FULL_ERROR": "1"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.parametrize("algo", ["naf", "ddpg", "reinforce"])
def test_train_script_smoke(algo, tmp_path):
    proc = run_script(f"algo={algo}", *SMALL, f"hydra.run.dir={tmp_path}")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["algo"] == algo and summary["episodes"] == 3 and summary["env"] == "planar_reach"
    assert set(summary) == {"env", "algo", "safety", "seed", "episodes", "success_rate_last20", "violation_rate",
                            "physics_errors", "qp_failed_steps", "wall_s"}
    assert summary["physics_errors"] == 0 and summary["qp_failed_steps"] == 0
    records = read_episodes(tmp_path / "episodes.jsonl")
    assert [r["episode"] for r in records] == [0, 1, 2]
    assert all(not r["violated"] for r in records)  # null space: no violation even while exploring
    assert (tmp_path / "policy.pt").is_file()
    assert (tmp_path / "logs" / "train" / "scalars" / "episode_return.csv").read_text().count("\n") == 3
    # The saved policy loads with weights_only and runs in evaluation.
    ev = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"policy={tmp_path / 'policy.pt'}",
                         "episodes=1", "episode.max_policy_steps=5", f"hydra.run.dir={tmp_path / 'eval'}"],
                        cwd=ROOT, capture_output=True, text=True, timeout=600, env={**os.environ, "MUJOCO_GL": "osmesa"})
    assert ev.returncode == 0, ev.stderr[-3000:]
    assert json.loads(ev.stdout.strip().splitlines()[-1])["episodes"] == 1


def test_resume_continues_without_losing_or_duplicating_episodes(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    train(config("seed=3", "train.episodes=4"), full)
    part = tmp_path / "part"
    part.mkdir()
    train(config("seed=3", "train.episodes=2"), part)
    # An interrupted episode 2 that logged but never checkpointed must not survive the resume.
    with open(part / "episodes.jsonl", "a") as f:
        f.write(json.dumps({"episode": 2, "stale": True}) + "\n")
        f.write('{"episode": 3, "episode_ret')  # and one cut short as the process stopped
    scalars = sorted((part / "logs").glob("**/scalars/**/*.csv"))
    assert any(csv.parent.name == "max_error" for csv in scalars)  # one CSV per constraint, a level deeper
    for csv in scalars:
        with open(csv, "a") as f:
            f.write("2,-12345.0\n")
    with pytest.raises(TrainingError, match="resume=true"):
        train(config("seed=3", "train.episodes=4"), part)
    train(config("seed=3", "train.episodes=4", "resume=true"), part)
    a, b = read_episodes(full / "episodes.jsonl"), read_episodes(part / "episodes.jsonl")
    assert [r["episode"] for r in b] == [0, 1, 2, 3]
    for csv in scalars:  # every scalar once per episode, the stale rows gone
        assert [int(float(row.split(",")[0])) for row in csv.read_text().split()] == [0, 1, 2, 3], csv
    for ra, rb in zip(a, b):
        assert ra["episode_return"] == pytest.approx(rb["episode_return"], rel=1e-9, abs=1e-9)
        assert ra["losses"] == pytest.approx(rb["losses"], rel=1e-6, abs=1e-9)
    # Each start of the run is recorded with the code it ran (the refused start made no record).
    starts = read_run_info(part)
    assert [r["start_episode"] for r in starts] == [0, 2]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert all(r["commit"] == (head or None) for r in starts)
    assert starts[0]["versions"]["torch"] == torch.__version__


def test_a_damaged_episode_log_is_refused_by_line_and_the_finished_run_keeps_its_summary(tmp_path):
    train(config("train.episodes=2"), tmp_path)
    log, summary = tmp_path / "episodes.jsonl", (tmp_path / "summary.json").read_text()
    first, second = log.read_text().splitlines(keepends=True)
    log.write_text(first[:20] + "\n" + second)  # not the last line: not a write cut short
    with pytest.raises(ValueError, match=r"episodes.jsonl, line 1: not a JSON record"):
        train(config("train.episodes=3", "resume=true"), tmp_path)
    assert (tmp_path / "summary.json").read_text() == summary
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]


def test_resume_without_a_checkpoint_says_the_run_starts_afresh(tmp_path, caplog):
    with caplog.at_level("WARNING", logger="nullspace_rl.training.loop"):
        train(config("train.episodes=1", "resume=true"), tmp_path)
    assert "holds no checkpoint: the run starts from its first episode" in caplog.text
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]


def test_a_resume_removes_a_replay_directory_its_checkpoint_does_not_name(tmp_path):
    """Stopped after its last checkpoint and before the previous replay's removal, a finished run keeps
    two replay directories; the resume, which trains nothing, removes the stale one."""
    import shutil

    train(config("train.episodes=2"), tmp_path)
    shutil.copytree(tmp_path / "replay-2", tmp_path / "replay-1")
    train(config("train.episodes=2", "resume=true"), tmp_path)
    assert sorted(p.name for p in tmp_path.glob("replay-*")) == ["replay-2"]


@pytest.mark.parametrize("resume", ["true", "false"])
def test_an_interrupted_run_whose_checkpoint_was_removed_is_not_started_afresh(tmp_path, resume):
    """Three logged episodes and no checkpoint.pt (one follows every episode, so it was removed):
    before, resume=true warned and started over, deleting the logged episodes."""
    train(config("train.episodes=3"), tmp_path)
    for name in ("summary.json", "policy.pt", "checkpoint.pt"):  # as a run stopped after its third episode, then
        (tmp_path / name).unlink()
    log = (tmp_path / "episodes.jsonl").read_text()
    with pytest.raises(TrainingError, match=r"holds 3 logged episodes but no checkpoint.pt \(removed: one follows "
                                            r"every 1 episode\(s\)\); a new run there would replace them"):
        train(config("train.episodes=3", f"resume={resume}"), tmp_path)
    assert (tmp_path / "episodes.jsonl").read_text() == log
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]


def test_a_finished_run_without_its_checkpoint_is_not_started_afresh(tmp_path):
    """Its checkpoint deleted (e.g. for the space its replay takes), a finished run's directory is
    refused, with resume=true or not, and its results are left as they were."""
    train(config("train.episodes=2"), tmp_path)
    (tmp_path / "checkpoint.pt").unlink()
    files = {name: (tmp_path / name).read_bytes() for name in ("episodes.jsonl", "summary.json", "run_info.json")}
    for resume in ("false", "true"):
        with pytest.raises(TrainingError, match=r"holds a finished run \(summary.json, policy.pt\) but no checkpoint.pt"):
            train(config("train.episodes=1", f"resume={resume}"), tmp_path)
    assert {name: (tmp_path / name).read_bytes() for name in files} == files


def test_a_write_that_fails_names_the_file_and_leaves_the_old_one(tmp_path):
    from nullspace_rl.training.files import replace_text

    path = tmp_path / "summary.json"
    replace_text(path, "old\n")

    def full_disk(tmp):
        tmp.write_text("part")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 16128 vs 16016")

    from nullspace_rl.training.files import replace_with
    with pytest.raises(OSError, match=r"could not write .*summary.json \(RuntimeError: .*MiB free on its file system"):
        replace_with(path, full_disk)
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_an_append_that_fails_names_the_file(tmp_path, monkeypatch):
    import os

    from nullspace_rl.training.files import append_line

    path = tmp_path / "episodes.jsonl"
    append_line(path, '{"episode": 0}')
    assert path.read_text() == '{"episode": 0}\n'

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match=r"could not append to .*episodes.jsonl \(OSError: .*No space left.*MiB free"):
        append_line(path, '{"episode": 1}')


def test_same_seed_same_metrics(tmp_path):
    runs = []
    for name in ("a", "b"):
        d = tmp_path / name
        d.mkdir()
        train(config("seed=5", "train.episodes=2", "algo=ddpg"), d)
        runs.append([(r["episode_return"], r["losses"]) for r in read_episodes(d / "episodes.jsonl")])
    assert runs[0] == runs[1]


def test_non_finite_loss_stops_the_run_naming_the_episode(tmp_path, monkeypatch):
    from nullspace_rl.objectives import NAFLoss

    real = NAFLoss.forward

    def poisoned(self, td):
        out = real(self, td)
        out["loss_value"] = out["loss_value"] * float("nan")
        return out

    monkeypatch.setattr(NAFLoss, "forward", poisoned)
    with pytest.raises(TrainingError, match=r"episode 0, update"):
        train(config(), tmp_path)
    (logged,) = read_episodes(tmp_path / "episodes.jsonl")  # the episode that broke the update
    assert logged["episode"] == 0 and logged["losses"] == {} and logged["steps"] == 8
    assert not (tmp_path / "checkpoint.pt").exists() and not (tmp_path / "summary.json").exists()


def test_a_step_that_leaves_parameters_non_finite_stops_the_run_before_its_checkpoint(tmp_path, monkeypatch):
    """The loss was finite, the optimizer step was not: the checkpoint of the episode before stays."""
    real = torch.optim.Adam.step

    def poisoned(self, *args, **kwargs):  # episode 1's last step (of 3)
        out = real(self, *args, **kwargs)
        steps[0] += episodes_done[0] >= 1
        if steps[0] == 3:
            with torch.no_grad():
                self.param_groups[0]["params"][0].fill_(float("inf"))
        return out

    from nullspace_rl.training import checkpoint

    episodes_done, steps = [0], [0]
    real_save = checkpoint.save_checkpoint

    def counting_save(run_dir, agent, done):
        real_save(run_dir, agent, done)
        episodes_done[0] = done

    monkeypatch.setattr(torch.optim.Adam, "step", poisoned)
    monkeypatch.setattr("nullspace_rl.training.loop.save_checkpoint", counting_save)
    with pytest.raises(TrainingError, match=r"episode 1, update .*non-finite parameters after the update"):
        train(config("algo=naf"), tmp_path)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["episodes_done"] == 1
    assert [r["episode"] for r in read_episodes(tmp_path / "episodes.jsonl")] == [0, 1]


@pytest.mark.parametrize("parallel, named", [(1, "episode 0, step 0"), (2, "episodes 0-1, step 0")])
def test_non_finite_action_stops_the_run_naming_episode_and_step(tmp_path, monkeypatch, parallel, named):
    from nullspace_rl.training import loop

    class NaNPolicy(torch.nn.Module):
        def forward(self, td):
            td["action"] = torch.full(td["action"].shape if "action" in td.keys() else (2,), float("nan"))
            return td

    real = loop.make_agent

    def agent_with_nan_policy(*args, **kwargs):
        agent = real(*args, **kwargs)
        agent.explore = NaNPolicy()
        return agent

    monkeypatch.setattr(loop, "make_agent", agent_with_nan_policy)
    with pytest.raises(TrainingError, match=named):
        train(config("train.episodes=2", f"train.parallel_episodes={parallel}"), tmp_path)


def test_unknown_algorithm_is_refused(tmp_path):
    from nullspace_rl.training import AgentConfigError

    cfg = config()
    cfg.algo.name = "ppo"
    with pytest.raises(AgentConfigError, match="ppo"):
        train(cfg, tmp_path)


@pytest.mark.parametrize("override, error, match", [
    ("+train.parallel_episode=2", TrainingError, r"train: unknown settings \['parallel_episode'\]"),
    ("+episode.max_steps=5", TrainingError, r"episode: unknown settings \['max_steps'\]"),
    ("+resum=true", TrainingError, r"unknown settings \['resum'\]"),
    ("+algo.noise.thetaa=0.3", "AgentConfigError", r"algo.noise has no setting \['thetaa'\]"),
    ("+algo.learning_rate=0.1", "AgentConfigError", r"algo: naf has no setting \['learning_rate'\]"),
    ("+algo.actor_lr=0.1", "AgentConfigError", r"algo: naf has no setting \['actor_lr'\]"),  # DDPG's
])
def test_a_setting_no_part_of_the_run_reads_is_refused_by_name(tmp_path, override, error, match):
    """A mistyped setting would leave the default in force, silently; nothing is written."""
    from nullspace_rl.training import AgentConfigError

    error = AgentConfigError if error == "AgentConfigError" else error
    with pytest.raises(error, match=match):
        train(config("algo=naf", override), tmp_path)
    assert not (tmp_path / "episodes.jsonl").exists() and not (tmp_path / "run_info.json").exists()


def test_reinforce_takes_and_ignores_the_replay_settings_of_a_sweep(tmp_path):
    train(config("algo=reinforce", "train.episodes=1", "++algo.store_violating=true"), tmp_path)  # SMALL sets the others
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 1


def test_multirun_with_submitit_local_keeps_each_run_in_its_own_directory(tmp_path):
    run_script("-m", "algo=naf,reinforce", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
               "train.episodes=1", "episode.max_policy_steps=4", "progress_bar=false", f"hydra.sweep.dir={tmp_path}",
               timeout=900)
    summaries = sorted(tmp_path.glob("**/summary.json"))
    assert len(summaries) == 2
    algos = sorted(json.loads(p.read_text())["algo"] for p in summaries)
    assert algos == ["naf", "reinforce"]
    assert len({p.parent for p in summaries}) == 2


@pytest.mark.parametrize("episodes", ["0", "2.7"])
def test_no_or_fractional_episodes_are_refused(tmp_path, episodes):
    with pytest.raises(TrainingError, match="train.episodes"):
        train(config(f"train.episodes={episodes}"), tmp_path)


@pytest.mark.parametrize("algo", ["naf", "ddpg"])
def test_exploration_noise_is_the_reference_discrete_ou_process(algo):
    """The configured noise is x ← x − θx + σ·N(0, 1) per policy step (scale 1 here): stationary
    std σ/√(θ(2 − θ)) ≈ 0.38 and lag-one correlation 1 − θ = 0.85, restarting at 0 each episode."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict
    from torchrl.data import Bounded

    from nullspace_rl.training.agents import make_agent

    cfg = config(f"algo={algo}")
    spec = Bounded(-100.0, 100.0, shape=(2,))  # bounds far away: no clipping in the statistics
    schedule = {**OmegaConf.to_container(cfg.train), "noise_scale": 1.0, "noise_scale_end": 1.0}
    agent = make_agent(OmegaConf.to_container(cfg.algo), 3, spec, schedule)
    agent.begin_episode(0)
    torch.manual_seed(0)
    steps, chains = 400, 50
    td = TensorDict({"observation": torch.zeros(chains, 3), "is_init": torch.ones(chains, 1, dtype=torch.bool)}, [chains])
    greedy = agent.greedy(td.clone())["action"]
    noise = []
    for t in range(steps):
        td = agent.explore(td)
        noise.append(td["action"] - greedy)
        td["is_init"] = torch.zeros(chains, 1, dtype=torch.bool)
    x = torch.stack(noise)  # [steps, chains, 2]
    theta, sigma = cfg.algo.noise.theta, cfg.algo.noise.sigma
    assert torch.allclose(x[0].std(), torch.tensor(sigma), rtol=0.15)  # first step from 0: σ·N
    tail = x[100:]
    assert tail.std().item() == pytest.approx(sigma / (theta * (2 - theta)) ** 0.5, rel=0.1)
    lag1 = (tail[1:] * tail[:-1]).mean() / (tail * tail).mean()
    assert lag1.item() == pytest.approx(1 - theta, abs=0.03)


@pytest.mark.parametrize("algo, override, named", [
    ("naf", "algo.buffer_size=5", "algo.buffer_size"),  # never holds a batch (8 here)
    ("naf", "algo.updates_per_episode=0", "algo.updates_per_episode"),
    ("naf", "algo.batch_size=1", "batch size must be at least 2"),  # batch normalization of the input
    ("ddpg", "algo.batch_size=0", "algo.batch_size"),
    ("ddpg", "algo.gamma=1.5", "algo.gamma"),
    ("ddpg", "algo.gamma=0", "algo.gamma"),
    ("ddpg", "algo.grad_clip=-1", "algo.grad_clip"),
    ("naf", "algo.noise.theta=-0.5", "algo.noise.theta"),
    ("naf", "algo.noise.theta=2.5", "theta \\* dt must be below 2"),
    ("naf", "algo.noise.theta=0", "algo.noise.theta"),  # a random walk: its spread grows without bound
    ("ddpg", "+algo.noise.mu=0.5", r"algo.noise has no setting \['mu'\]"),  # the process's mean is 0
    ("ddpg", "train.noise_scale_end=5.0", r"train.noise_scale_end \(5.0\) must not exceed train.noise_scale"),
    ("ddpg", "algo.noise.sigma=-0.2", "algo.noise.sigma"),
    ("naf", "train.exploration_end=-10", "train.exploration_end"),
    ("reinforce", "algo.grad_clip=-40", "algo.grad_clip"),
    ("naf", "algo.lr=0", "algo.lr"),  # would train nothing
    ("naf", "algo.lr=inf", "algo.lr"),
    ("ddpg", "algo.actor_lr=0", "algo.actor_lr"),
    ("ddpg", "algo.critic_lr=-1e-3", "algo.critic_lr"),
    ("reinforce", "algo.lr=0", "algo.lr"),
    ("naf", "algo.gamma=1.5", "algo.gamma"),
    ("naf", "algo.tau=0", "algo.tau"),
    ("reinforce", "algo.gamma=0", "algo.gamma"),
    ("reinforce", "algo.entropy_coeff=-1", "algo.entropy_coeff"),
    ("naf", "env=panda_book", None),  # the task's schedule: train.batch_size 1024, not algo's 512
    ("ddpg", "algo.store_violating=1", "algo.store_violating"),
])
def test_agent_settings_are_checked_by_name(algo, override, named):
    from omegaconf import OmegaConf
    from torchrl.data import Bounded

    from nullspace_rl.training import AgentConfigError, make_agent

    cfg = config(f"algo={algo}", override)
    spec = Bounded(-1.0, 1.0, shape=(2,))
    build = lambda: make_agent(OmegaConf.to_container(cfg.algo), 3, spec, OmegaConf.to_container(cfg.train))  # noqa: E731
    if named is None:
        assert build().batch_size == 1024
        return
    with pytest.raises(AgentConfigError, match=named):
        build()


def test_an_algo_setting_that_the_task_schedule_shadows_is_refused():
    from omegaconf import OmegaConf

    from nullspace_rl.training import AgentConfigError, check_shadowed

    naf = OmegaConf.load(ROOT / "conf" / "algo" / "naf.yaml")

    def check(*overrides):
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name="config", overrides=["algo=naf", *overrides])  # without SMALL's algo.*
        check_shadowed(cfg.algo, naf, cfg.train)

    check("env=panda_reach", "algo.batch_size=64", "train.updates_per_episode=20")  # not shadowed
    with pytest.raises(AgentConfigError, match=r"algo.updates_per_episode=50: .*train.updates_per_episode=300"):
        check("env=panda_reach", "algo.updates_per_episode=50")
    with pytest.raises(AgentConfigError, match=r"algo.batch_size=64: .*train.batch_size=1024"):
        check("env=panda_book", "algo.batch_size=64")
    with pytest.raises(AgentConfigError, match=r"algo.updates_per_episode=2: "):  # set by an experiment file
        check("+experiment=quick", "env=panda_reach")
    check("+experiment=quick")  # planar_reach's schedule sets neither
    # Given on the command line at the algorithm's default value: still shadowed, still refused.
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["algo=naf", "env=panda_book", "algo.updates_per_episode=300"])
    with pytest.raises(AgentConfigError, match=r"algo.updates_per_episode=300: .*train.updates_per_episode=10"):
        check_shadowed(cfg.algo, naf, cfg.train, overridden=["updates_per_episode"])


def test_exploration_noise_without_dt_is_refused(tmp_path):
    from nullspace_rl.training import AgentConfigError

    cfg = config("algo=naf", "~algo.noise.dt")
    with pytest.raises(AgentConfigError, match="dt"):
        train(cfg, tmp_path)


def test_a_corrupt_run_info_is_refused_by_name(tmp_path):
    from nullspace_rl.training.provenance import record_start

    (tmp_path / "run_info.json").write_text("{not json")
    with pytest.raises(ValueError, match="run_info.json"):
        record_start(tmp_path, 0)
    assert (tmp_path / "run_info.json").read_text() == "{not json"  # left as it was


def test_naf_with_input_norm_trains_on_batches_and_acts_on_running_statistics(tmp_path):
    from nullspace_rl.training.checkpoint import load_actor

    cfg = config("algo=naf", "algo.input_norm=batch")
    train(cfg, tmp_path)  # acting at batch 1 would fail in training mode
    assert torch.load(tmp_path / "policy.pt", weights_only=True)["input_norm"] == "batch"
    from nullspace_rl.experiment import make_experiment_env

    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    actor = load_actor(tmp_path / "policy.pt", env)
    norm = actor.module.heads.input_norm
    assert not actor.training and norm.running_mean.abs().sum() > 0  # statistics learned from the updates
    td = env.reset()
    assert actor(td)["action"].shape == env.action_spec.shape


def test_unknown_input_norm_is_refused(tmp_path):
    from nullspace_rl.training import AgentConfigError

    with pytest.raises(AgentConfigError, match="input_norm.*'layer'"):
        train(config("algo=naf", "algo.input_norm=layer"), tmp_path)


def test_a_run_resumed_for_longer_is_unfinished_until_its_new_end(tmp_path, monkeypatch):
    """summary.json marks a finished run: resuming removes it, an interrupted extension leaves none."""
    from nullspace_rl.training import loop

    train(config("train.episodes=1"), tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 1
    real = loop.make_agent

    def interrupted(*args, **kwargs):
        agent = real(*args, **kwargs)
        agent.update = lambda data: (_ for _ in ()).throw(KeyboardInterrupt())
        return agent

    monkeypatch.setattr(loop, "make_agent", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(config("train.episodes=3", "resume=true"), tmp_path)
    assert not (tmp_path / "summary.json").exists()
    monkeypatch.setattr(loop, "make_agent", real)
    train(config("train.episodes=3", "resume=true"), tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 3


def test_a_log_that_holds_an_episode_twice_is_not_resumed(tmp_path):
    from nullspace_rl.training.episode_log import EpisodeLog

    train(config("train.episodes=2"), tmp_path)
    log_path = tmp_path / "episodes.jsonl"
    lines = log_path.read_text().splitlines(keepends=True)
    log_path.write_text(lines[0] + lines[0] + lines[1])
    with pytest.raises(ValueError, match=r"not episodes 0-1 \(logged twice: \[0\]\)"):
        EpisodeLog(tmp_path, "csv", resume_from=2)


@pytest.mark.parametrize("damage", ["lost", "garbled"])
def test_a_log_without_an_episode_its_checkpoint_covers_is_not_resumed(tmp_path, damage):
    """E.g. a machine that went down after the checkpoint but before the log reached the disk: the
    resume is refused, the log and the finished run's summary stay as they were."""
    train(config("train.episodes=3"), tmp_path)
    log_path = tmp_path / "episodes.jsonl"
    lines = log_path.read_text().splitlines(keepends=True)
    damaged = "".join(lines[:2]) + (lines[2][:40] if damage == "lost" else lines[2].replace('"episode": 2', '"episode": 7'))
    log_path.write_text(damaged)
    summary = (tmp_path / "summary.json").read_text()
    with pytest.raises(ValueError, match=r"episodes.jsonl: the checkpoint is after 3 episodes.*not episodes 0-2"):
        train(config("train.episodes=4", "resume=true"), tmp_path)
    assert log_path.read_text() == damaged and (tmp_path / "summary.json").read_text() == summary


def test_resume_checks_the_settings_of_the_latest_start(tmp_path, monkeypatch):
    """An attempt that failed before its first checkpoint, then a fresh start with other settings:
    resuming with the fresh start's settings is accepted, with the failed attempt's refused."""
    from nullspace_rl.training import loop

    real = loop.make_agent

    def failing(*args, **kwargs):
        agent = real(*args, **kwargs)
        agent.update = lambda data: (_ for _ in ()).throw(RuntimeError("no update"))
        return agent

    monkeypatch.setattr(loop, "make_agent", failing)
    with pytest.raises(RuntimeError, match="no update"):
        train(config("algo.lr=0.5", "train.episodes=1"), tmp_path)
    monkeypatch.setattr(loop, "make_agent", real)
    train(config("train.episodes=1"), tmp_path)
    with pytest.raises(TrainingError, match=r"algo.lr \(0.001 vs 0.5\)"):
        train(config("algo.lr=0.5", "train.episodes=2", "resume=true"), tmp_path)
    train(config("train.episodes=2", "resume=true"), tmp_path)
    assert [r["settings"]["algo"]["lr"] for r in read_run_info(tmp_path)] == [0.5, 0.001, 0.001]


def test_resume_with_other_settings_is_refused_by_name(tmp_path):
    train(config("seed=3", "train.episodes=1"), tmp_path)
    with pytest.raises(TrainingError, match=r"algo.input_norm \('batch' vs 'none'\)"):
        train(config("seed=3", "train.episodes=2", "resume=true", "algo.input_norm=none"), tmp_path)
    with pytest.raises(TrainingError, match=r"seed \(3 vs 4\)"):
        train(config("seed=4", "train.episodes=2", "resume=true"), tmp_path)
    with pytest.raises(TrainingError, match=r"algo.name \('naf' vs 'ddpg'\)"):  # not a setting one of them lacks
        train(config("seed=3", "train.episodes=2", "resume=true", "algo=ddpg"), tmp_path)
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]  # refused starts leave no record
    assert read_run_info(tmp_path)[0]["settings"]["algo"]["input_norm"] == "batch"


def test_a_run_stopped_while_saving_a_checkpoint_resumes_from_the_previous_one(tmp_path, monkeypatch):
    """The replay of the new checkpoint is written, then the process stops before checkpoint.pt is:
    the previous checkpoint and its own replay are still there, and the run resumes from them."""
    from omegaconf import OmegaConf

    from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
    from nullspace_rl.training import checkpoint, make_agent
    from nullspace_rl.training.checkpoint import load_checkpoint, save_checkpoint

    cfg = config("algo=naf", "train.episodes=2")
    train(cfg, tmp_path)
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    obs_dim = env.observation_spec[OBSERVATION_KEY].shape[-1]
    new_agent = lambda: make_agent(OmegaConf.to_container(cfg.algo), obs_dim, env.action_spec,  # noqa: E731
                                   OmegaConf.to_container(cfg.train))
    agent = new_agent()
    assert load_checkpoint(tmp_path, agent) == 2
    kept = len(agent.replay)
    agent.replay.extend(agent.replay.storage[:3].clone())  # a third episode's transitions

    def stopped(obj, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint, "_atomic_save", stopped)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(tmp_path, agent, 3)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.glob("replay-*")) == ["replay-2", "replay-3"]
    fresh = new_agent()
    assert load_checkpoint(tmp_path, fresh) == 2 and len(fresh.replay) == kept
    train(config("algo=naf", "train.episodes=3", "resume=true"), tmp_path)
    assert [p.name for p in tmp_path.glob("replay-*")] == ["replay-3"]
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 3


def test_a_damaged_replay_or_checkpoint_is_refused_naming_the_file(tmp_path):
    """A memory-mapped replay file cut short (it would load padded with zeros) and a checkpoint cut
    short are refused by CheckpointError naming the file, not resumed from."""
    from nullspace_rl.training.checkpoint import CheckpointError

    train(config("algo=naf", "train.episodes=2"), tmp_path)
    action = tmp_path / "replay-2" / "transitions" / "action.memmap"
    data = action.read_bytes()
    action.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"replay-2: damaged, .*'transitions/action.memmap'"):
        train(config("algo=naf", "train.episodes=3", "resume=true"), tmp_path)
    action.write_bytes(data)
    ckpt = tmp_path / "checkpoint.pt"
    whole = ckpt.read_bytes()
    ckpt.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: unreadable"):
        train(config("algo=naf", "train.episodes=3", "resume=true"), tmp_path)
    ckpt.write_bytes(whole)
    from nullspace_rl.training.checkpoint import load_actor

    policy = tmp_path / "policy.pt"
    policy.write_bytes(policy.read_bytes()[:5000])
    with pytest.raises(CheckpointError, match=r"policy.pt: unreadable"):
        load_actor(policy, None)
    train(config("algo=naf", "train.episodes=3", "resume=true"), tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 3


@pytest.mark.parametrize("store_violating", [False, True])
def test_the_replay_keeps_violating_transitions_only_when_asked(store_violating):
    """As the reference: the transition that violated a constraint (and ended the episode) is not
    stored; ``algo.store_violating=true`` stores it too."""
    from omegaconf import OmegaConf
    from torchrl.envs import InitTracker

    from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
    from nullspace_rl.training.agents import make_agent

    cfg = config("algo=naf", "safety=baseline", f"algo.store_violating={str(store_violating).lower()}")
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz, max_policy_steps=300)
    env.append_transform(InitTracker())  # as the training loop
    agent = make_agent(OmegaConf.to_container(cfg.algo), env.observation_spec[OBSERVATION_KEY].shape[-1],
                       env.action_spec, OmegaConf.to_container(cfg.train))
    agent.begin_episode(0)
    torch.manual_seed(0)
    env.set_seed(0)
    episode = env.rollout(300, policy=agent.explore, break_when_any_done=True)
    violated = episode["next", "violation"].reshape(-1)
    assert violated[-1] and not violated[:-1].any()  # the baseline's exploration violates, which ends the episode
    agent.store(episode)
    agent.store(episode[:0])  # an empty one: nothing more
    stored = agent.replay[:]
    assert len(stored) == len(episode) - (not store_violating)
    torch.testing.assert_close(stored["observation"], episode["observation"][: len(stored)])
    assert bool(stored["next", "terminated"].any()) == store_violating  # a violation is stored as a termination
    if not store_violating:  # without the monitor's flag it cannot tell: refused, naming the setting
        with pytest.raises(KeyError, match="store_violating"):
            agent.store(episode.exclude(("next", "violation")))


def test_a_transition_ended_by_a_physics_error_is_not_stored():
    """Unstable physics in the third policy step ends the episode there (the env restores the last
    valid state); the replay gets the two steps before it, none of them a termination."""
    from omegaconf import OmegaConf
    from torchrl.envs import InitTracker

    from nullspace_rl.experiment import OBSERVATION_KEY, make_experiment_env
    from nullspace_rl.training.agents import make_agent

    cfg = config("algo=naf")
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz, max_policy_steps=300)
    env.append_transform(InitTracker())
    agent = make_agent(OmegaConf.to_container(cfg.algo), env.observation_spec[OBSERVATION_KEY].shape[-1],
                       env.action_spec, OmegaConf.to_container(cfg.train))
    agent.begin_episode(0)
    physics, calls = env.base_env.physics, []

    def policy(td):
        calls.append(None)
        if len(calls) == 3:
            physics.data.qvel[:] = np.nan  # an unstable state, as in the env's own test
        return agent.explore(td)

    torch.manual_seed(0)
    env.set_seed(0)
    episode = env.rollout(300, policy=policy, break_when_any_done=True)
    assert episode.batch_size == (3,)
    assert episode["next", "physics_error"].reshape(-1).tolist() == [False, False, True]
    assert bool(episode["next", "terminated"][-1]) and not episode["next", "violation"].any()
    agent.store(episode)
    stored = agent.replay[:]
    torch.testing.assert_close(stored["observation"], episode["observation"][:2])
    assert not stored["next", "terminated"].any()


def test_a_first_episode_with_nothing_to_store_leaves_the_replay_empty_and_usable():
    """An episode whose every transition is left out (its one step violated) stores nothing, and the
    next episode's transitions are stored as usual."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from nullspace_rl.training.agents import make_agent
    from torchrl.data import Bounded

    cfg = config("algo=naf")
    agent = make_agent(OmegaConf.to_container(cfg.algo), 4, Bounded(-1.0, 1.0, shape=(2,)),
                       OmegaConf.to_container(cfg.train))

    def episode(steps, violated):
        flags = torch.zeros(steps, 1, dtype=torch.bool)
        flags[-1] = violated
        return TensorDict({"observation": torch.randn(steps, 4), "action": torch.rand(steps, 2),
                           "next": {"observation": torch.randn(steps, 4), "reward": -torch.rand(steps, 1),
                                    "done": flags.clone(), "terminated": flags.clone(), "violation": flags.clone()}},
                          batch_size=[steps])

    assert agent.update(episode(1, violated=True)) == {}
    assert len(agent.replay) == 0
    second = episode(3, violated=False)
    agent.update(second)
    torch.testing.assert_close(agent.replay[:]["observation"], second["observation"])


def test_violating_transitions_left_out_need_violations_to_end_the_episode(tmp_path):
    """With safety.terminate=false the penalty is only on the violating transitions: leaving them out
    would train on no penalty at all, so the combination is refused before the run directory is touched."""
    with pytest.raises(TrainingError, match="algo.store_violating=false with safety.terminate=false"):
        train(config("algo=naf", "safety.terminate=false"), tmp_path)
    assert not any(tmp_path.iterdir())
    with pytest.raises(TrainingError, match="algo.store_violating=false with safety.terminate=false"):
        train(config("algo=ddpg", "safety.terminate=false"), tmp_path)


def test_reinforce_greedy_is_its_mean_and_the_saved_policy_acts_the_same(tmp_path):
    from omegaconf import OmegaConf
    from tensordict import TensorDict
    from torchrl.data import Bounded

    from nullspace_rl.experiment import make_experiment_env
    from nullspace_rl.training.agents import make_agent
    from nullspace_rl.training.checkpoint import load_actor, save_policy

    cfg = config("algo=reinforce")
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz,
                              max_policy_steps=cfg.episode.max_policy_steps)
    obs_dim = env.observation_spec["observation"].shape[-1]
    spec = Bounded(-1.0, 1.0, shape=env.action_spec.shape)
    agent = make_agent(OmegaConf.to_container(cfg.algo), obs_dim, spec, OmegaConf.to_container(cfg.train))
    td = TensorDict({"observation": torch.randn(16, obs_dim)}, [16])
    first, second = agent.greedy(td.clone())["action"], agent.greedy(td.clone())["action"]
    torch.testing.assert_close(first, second)  # no sampling without an exploration-type context
    assert not torch.allclose(agent.explore(td.clone())["action"], first)  # exploring samples
    save_policy(tmp_path / "policy.pt", "reinforce", agent, obs_dim, spec, cfg.algo.hidden)
    torch.testing.assert_close(load_actor(tmp_path / "policy.pt", env)(td.clone())["action"], first)


class _ReplayOnly:
    """An agent with a replay buffer and one module: what save_checkpoint and load_checkpoint touch."""

    def __init__(self, capacity):
        from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

        self.replay = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=2)
        self.net = torch.nn.Linear(2, 1)

    def modules(self):
        return {"net": self.net}


@pytest.mark.parametrize("stored", [3, 7])  # part of the capacity of 5; more than it (the writer has wrapped)
def test_a_checkpoint_keeps_the_filled_replay_only_and_its_writer_position(tmp_path, stored):
    from tensordict import TensorDict

    from nullspace_rl.training.checkpoint import load_checkpoint, save_checkpoint

    agent = _ReplayOnly(capacity=5)
    agent.replay.extend(TensorDict({"x": torch.arange(stored, dtype=torch.float64)}, [stored]))
    save_checkpoint(tmp_path, agent, 1)
    saved = TensorDict.load_memmap(tmp_path / "replay-1" / "transitions")
    assert saved.batch_size == (min(stored, 5),)  # the filled rows, not the whole capacity
    fresh = _ReplayOnly(capacity=5)
    assert load_checkpoint(tmp_path, fresh) == 1
    for rb in (agent.replay, fresh.replay):
        rb.extend(TensorDict({"x": torch.tensor([100.0], dtype=torch.float64)}, [1]))  # lands where the writer points
    torch.testing.assert_close(fresh.replay.storage[: len(fresh.replay)]["x"],
                               agent.replay.storage[: len(agent.replay)]["x"], atol=0, rtol=0)


def test_a_replay_written_whole_by_earlier_versions_still_loads(tmp_path):
    from tensordict import TensorDict

    from nullspace_rl.training.checkpoint import load_checkpoint, save_checkpoint

    agent = _ReplayOnly(capacity=5)
    agent.replay.extend(TensorDict({"x": torch.arange(3, dtype=torch.float64)}, [3]))
    save_checkpoint(tmp_path, agent, 1)
    import shutil

    shutil.rmtree(tmp_path / "replay-1")
    agent.replay.dumps(tmp_path / "replay-1")  # the format of ReplayBuffer.dumps: the whole storage
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    del state["replay_files"]  # recorded only since the transitions layout
    torch.save(state, tmp_path / "checkpoint.pt")
    fresh = _ReplayOnly(capacity=5)
    assert load_checkpoint(tmp_path, fresh) == 1
    torch.testing.assert_close(fresh.replay.storage[:3]["x"], agent.replay.storage[:3]["x"], atol=0, rtol=0)


def test_evaluate_a_run_on_its_own_settings(tmp_path):
    run = tmp_path / "run"
    run_script("algo=naf", "train.episodes=1", "episode.max_policy_steps=4", "++algo.batch_size=4",
               "++algo.updates_per_episode=1", "progress_bar=false", "safety=baseline", "safety.threshold=0.05",
               f"hydra.run.dir={run}")
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    # A start with other settings is refused, after Hydra has written them into the run's .hydra/;
    # the run's settings and command are those its accepted start recorded.
    other = subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), "algo=naf", "train.episodes=2",
                            "safety=nullspace", "seed=4", "resume=true", f"hydra.run.dir={run}"],
                           cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert other.returncode != 0 and "started with other settings" in other.stderr
    assert OmegaConf.load(run / ".hydra" / "config.yaml").seed == 4
    cfg = run_config(run)
    assert (cfg.seed, cfg.safety.mode, cfg.safety.threshold, cfg.train.episodes) == (0, "baseline", 0.05, 1)
    assert "safety=baseline" in run_command(run)["task"] and run_command(run)["mode"] == "RUN"
    evaluate = [sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"run={run}", "episodes=1"]
    ev = subprocess.run(evaluate, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert ev.returncode == 0, ev.stderr[-3000:]
    summary = json.loads(ev.stdout.strip().splitlines()[-1])
    assert summary["policy"] == str(run / "policy.pt") and (summary["env"], summary["safety"]) == ("planar_reach", "baseline")
    # filed under the run's own env and safety, not the defaults of conf/evaluate.yaml
    (out,) = (tmp_path / "outputs" / "evaluate" / "planar_reach" / "baseline").iterdir()
    (episode,) = read_episodes(out / "episodes.jsonl")
    assert episode["steps"] <= 4  # the run's own episode length, not conf/episode's 300
    saved = OmegaConf.load(out / ".hydra" / "config.yaml")  # the record says what ran
    assert (saved.safety.mode, saved.safety.threshold, saved.episode.max_policy_steps, saved.policy) == \
        ("baseline", 0.05, 4, str(run / "policy.pt"))
    refused = subprocess.run([*evaluate, "env=panda_reach", f"hydra.run.dir={tmp_path / 'eval2'}"], cwd=ROOT,
                             capture_output=True, text=True, timeout=600, env=env)
    assert refused.returncode != 0 and "drop ['env=panda_reach']" in refused.stderr


def test_top_level_settings_are_checked_before_the_run_directory_is_touched(tmp_path):
    """A setting of the wrong kind is refused by name, and a finished run resumed with one keeps its
    summary (the report reads only runs with a summary)."""
    train(config("train.episodes=1"), tmp_path)
    summary = (tmp_path / "summary.json").read_text()
    for override, match in (("resume=no", "resume must be true or false"), ("seed=1.5", "seed must be an integer"),
                            ("seed=-1", r"seed must lie in \[0, 2\*\*32\)"),
                            ("torch_threads=0", "torch_threads must be an integer >= 1"),
                            ("logger=csvv", "unknown logger 'csvv'"), ("progress_bar=maybe", "progress_bar")):
        with pytest.raises((TrainingError, ValueError), match=match):
            train(config("train.episodes=2", "resume=true", override) if not override.startswith("resume")
                  else config("train.episodes=2", override), tmp_path)
        assert (tmp_path / "summary.json").read_text() == summary
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]
    with pytest.raises(TrainingError, match="train.episodes must be an integer >= 1, got 0"):
        train(config("train.episodes=0", "resume=true"), tmp_path)


def test_a_run_is_not_resumed_to_fewer_episodes_nor_trained_by_two_processes(tmp_path):
    from nullspace_rl.training.provenance import RunDirectoryInUse, run_lock

    train(config("train.episodes=2"), tmp_path)
    with pytest.raises(TrainingError, match="train.episodes=1: .* has already trained 2 episodes"):
        train(config("train.episodes=1", "resume=true"), tmp_path)
    # a live process holding the directory (this one): a second run there is refused
    with run_lock(tmp_path):
        with pytest.raises(RunDirectoryInUse, match="is in use by process"):
            train(config("train.episodes=3", "resume=true"), tmp_path)
    train(config("train.episodes=3", "resume=true"), tmp_path)
    assert (tmp_path / ".lock").read_text() == ""  # released: the file stays, the lock is the OS's


def test_a_killed_run_leaves_its_directory_free(tmp_path):
    """A process killed while it holds a run directory (SIGKILL: no clean-up runs) leaves no lock
    behind: the next start takes the directory at once."""
    from nullspace_rl.training.provenance import RunDirectoryInUse, run_lock

    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom nullspace_rl.training.provenance import run_lock\n"
                               f"with run_lock({str(tmp_path)!r}):\n    print('held', flush=True)\n    time.sleep(600)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunDirectoryInUse, match=f"in use by process {holder.pid} on"):
            with run_lock(tmp_path):
                pass
    finally:
        holder.kill()
        holder.wait()
    with run_lock(tmp_path):
        assert (tmp_path / ".lock").read_text().endswith(f" {os.getpid()}")


def test_the_command_of_a_run_is_that_of_its_latest_start_from_the_first_episode(tmp_path):
    """A start that failed before its first checkpoint, a fresh start with other settings, then a
    resume: the run was made by the fresh start."""
    records = [{"start_episode": 0, "command": {"task": ["algo.lr=1e38"]}},
               {"start_episode": 0, "command": {"task": []}},
               {"start_episode": 2, "command": {"task": ["resume=true"]}}]
    (tmp_path / "run_info.json").write_text(json.dumps(records))
    assert run_command(tmp_path) == {"task": []}


def test_episodes_played_together_are_each_logged_stored_and_updated_on(tmp_path, monkeypatch):
    """``train.parallel_episodes=2``: two envs play two episodes at once, each until its own end (the
    baseline's violations end them at different steps); each is logged, stored and updated on alone,
    in order, and the run resumes after the last pair like a run that never stopped."""
    from nullspace_rl.training import agents

    updated = []
    real = agents.NAFAgent.update

    def update(self, episode_data):
        updated.append((episode_data.shape[0], bool(episode_data["next", "done"][-1]), len(self.replay)))
        return real(self, episode_data)

    monkeypatch.setattr(agents.NAFAgent, "update", update)
    pair = ["safety=baseline", "train.parallel_episodes=2", "episode.max_policy_steps=30", "seed=1"]
    full, part = tmp_path / "full", tmp_path / "part"
    full.mkdir()
    part.mkdir()
    train(config(*pair, "train.episodes=4"), full)
    records = read_episodes(full / "episodes.jsonl")
    assert [r["episode"] for r in records] == [0, 1, 2, 3]
    assert [(r["steps"], r["violated"] or r["success"]) for r in records] == [(n, done) for n, done, _ in updated]
    assert all(done or n == 30 for n, done, _ in updated)
    assert len({r["steps"] for r in records}) > 1  # each episode is cut at its own end
    # Each update stored the episode before it (violating transitions are not stored).
    stored = [n - done for n, done, _ in updated]
    assert [filled for _, _, filled in updated] == [sum(stored[:i]) for i in range(4)]
    updated.clear()
    train(config(*pair, "train.episodes=2"), part)
    train(config(*pair, "train.episodes=4", "resume=true"), part)
    resumed = read_episodes(part / "episodes.jsonl")
    assert [(r["episode_return"], r["losses"]) for r in resumed] == [(r["episode_return"], r["losses"])
                                                                       for r in records]
    with pytest.raises(TrainingError, match=r"train.parallel_episodes \(2 vs 1\)"):
        train(config(*[o for o in pair if "parallel" not in o], "train.episodes=6", "resume=true"), part)


@pytest.mark.parametrize("override, match", [
    ("train.parallel_episodes=0", "train.parallel_episodes must be an integer >= 1, got 0"),
    ("train.parallel_episodes=2", r"train.episodes \(3\) must be a multiple of train.parallel_episodes \(2\)"),
])
def test_parallel_episodes_that_cannot_play_the_run_are_refused(tmp_path, override, match):
    with pytest.raises(TrainingError, match=match):
        train(config(override), tmp_path)
    assert not any(tmp_path.iterdir())


def test_a_run_recorded_before_settings_existed_resumes_with_the_values_it_had():
    """``train.parallel_episodes``, ``episode.hold_reward``, ``algo.store_violating`` and the networks'
    layout were added to conf/ after runs were recorded without them: such a run resumes at the values
    it ran with (it stored every transition: refused with today's ``store_violating=false``)."""
    from nullspace_rl.training.loop import _resumable

    old = {"seed": 0, "train": {"episodes": 10, "noise_scale": 1.2}, "episode": {"policy_rate_hz": 10},
           "algo": {"name": "naf", "hidden": 128}}
    now = {"seed": 0, "train": {"episodes": 20, "noise_scale": 1.2, "parallel_episodes": 1},
           "episode": {"policy_rate_hz": 10, "hold_reward": "last"},
           "algo": {"name": "naf", "hidden": 128, "num_hidden_layers": 2, "output_init_scale": 0.1,
                    "diag_offset": 1e-3, "store_violating": True}}
    assert _resumable(old) == _resumable(now)
    for group, key, other in (("train", "parallel_episodes", 2), ("episode", "hold_reward", "sum"),
                              ("algo", "num_hidden_layers", 3), ("algo", "diag_offset", 0.01),
                              ("algo", "store_violating", False)):
        assert _resumable(old) != _resumable({**now, group: {**now[group], key: other}}), key


@pytest.mark.parametrize("algo", ["ddpg", "naf"])
def test_algo_gamma_reaches_the_value_estimator(algo):
    """Every config says 0.99, TorchRL's default too: a gamma that does not reach the TD target would go unseen."""
    from torchrl.data import Bounded

    from nullspace_rl.training.agents import make_agent

    cfg = config(f"algo={algo}", "algo.gamma=0.5")
    agent = make_agent(OmegaConf.to_container(cfg.algo), 4, Bounded(-1.0, 1.0, shape=(2,)),
                       OmegaConf.to_container(cfg.train))
    assert float(agent.loss.value_estimator.gamma) == 0.5


def _small_ddpg(updates_per_episode=3, tau=0.01, batch_size=4):
    """A DDPG agent on 3 observations and a 2-D action, small enough to update on a few transitions."""
    from torchrl.data import Bounded

    from nullspace_rl.training.agents import DDPGAgent

    algo = dict(gamma=0.99, tau=tau, actor_lr=1e-3, critic_lr=1e-3, hidden=16, output_init_scale=0.1,
                batch_size=batch_size, buffer_size=100,
                store_violating=True, updates_per_episode=updates_per_episode, grad_clip=0.0,
                noise=dict(theta=0.15, sigma=0.2, dt=1.0))
    return DDPGAgent(3, Bounded(-1.0, 1.0, shape=(2,)), algo, dict(noise_scale=1.0, noise_scale_end=0.0, exploration_end=10))


def _random_episode(steps):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(1)
    return TensorDict({
        "observation": torch.randn(steps, 3, generator=g), "action": torch.rand(steps, 2, generator=g) * 2 - 1,
        "next": {"observation": torch.randn(steps, 3, generator=g), "reward": torch.randn(steps, 1, generator=g),
                 "done": torch.zeros(steps, 1, dtype=torch.bool), "terminated": torch.zeros(steps, 1, dtype=torch.bool)},
    }, [steps])


def test_the_exploration_noise_decays_linearly_to_its_end_value():
    from nullspace_rl.training.agents import noise_scale

    assert [noise_scale(e, 1.0, 0.2, 10) for e in (0, 5, 10, 20)] == pytest.approx([1.0, 0.6, 0.2, 0.2])
    agent = _small_ddpg()
    agent.begin_episode(10)
    assert agent.exploration.ou.eps.item() == pytest.approx(0.0)


def test_an_update_makes_its_gradient_steps_and_moves_the_targets_by_tau():
    agent = _small_ddpg(updates_per_episode=1, tau=0.01)
    targets = [p.detach().clone() for p in agent.loss.target_value_network_params.values(True, True)]
    agent.update(_random_episode(8))
    online = agent.loss.value_network_params.values(True, True)
    for old, new, p in zip(targets, agent.loss.target_value_network_params.values(True, True), online, strict=True):
        torch.testing.assert_close(new, 0.99 * old + 0.01 * p, atol=1e-6, rtol=0)
    # the TD target's next action comes from the target actor, which lags the online one
    assert any(not torch.equal(t, o) for t, o in zip(agent.loss.target_actor_network_params.values(True, True),
                                                     agent.loss.actor_network_params.values(True, True)))
    agent = _small_ddpg(updates_per_episode=3)
    assert agent.update(_random_episode(4)) != {}  # one full batch in the replay is enough for the first update
    steps = [state["step"].item() for state in agent.actor_optimizer.state.values()]
    assert steps and all(step == 3 for step in steps)


@pytest.mark.parametrize("override, named", [("episode.max_policy_steps=5", r"episode.max_policy_steps \(4 vs 5\)"),
                                             ("episode.policy_rate_hz=5", r"episode.policy_rate_hz \(10 vs 5\)")])
def test_resume_with_other_episode_settings_is_refused_by_name(tmp_path, override, named):
    """A run is resumed with the episode settings it was started with; the refused resume records no start."""
    from nullspace_rl.training.provenance import read_run_info

    train(config("algo=ddpg", "train.episodes=1", "episode.max_policy_steps=4"), tmp_path)
    with pytest.raises(TrainingError, match=named):
        train(config("algo=ddpg", "train.episodes=2", "episode.max_policy_steps=4", override, "resume=true"), tmp_path)
    assert [r["start_episode"] for r in read_run_info(tmp_path)] == [0]
    assert read_run_info(tmp_path)[0]["settings"]["episode"]["max_policy_steps"] == 4
