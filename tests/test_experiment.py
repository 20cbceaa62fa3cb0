"""The experiment env (task + safety layer + policy view), evaluation and rendering entry points."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.envs.utils import RandomPolicy, check_env_specs

from nullspace_rl.evaluation import constraint_names, run_episode, split_episodes, summarize
from nullspace_rl.experiment import ExperimentConfigError, make_experiment_env, policy_steps_per_decision
from nullspace_rl.policies import load_policy

ROOT = Path(__file__).resolve().parents[1]


def cfg(env: str, safety: str, *overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="evaluate", overrides=[f"env={env}", f"safety={safety}", *overrides])


def experiment_env(env: str, safety: str, steps: int = 300):
    c = cfg(env, safety)
    return make_experiment_env(c.env, c.safety, policy_rate_hz=c.episode.policy_rate_hz, max_policy_steps=steps)


@pytest.mark.parametrize("name", ["planar_reach", "panda_reach", "panda_book"])
def test_specs_and_random_commands_never_violate_with_the_null_space(name):
    torch.manual_seed(0)
    env = experiment_env(name, "nullspace", steps=40)
    check_env_specs(env)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.action_spec.dtype == torch.float32
    assert torch.equal(env.action_spec.space.high, torch.ones(env.action_spec.shape))
    _, stats = run_episode(env, RandomPolicy(env.action_spec), 40)
    assert stats.steps == 40 and not stats.physics_error
    assert not stats.violated and stats.max_error <= 0.02, stats


@pytest.mark.parametrize("name, error_key", [("planar_reach", "goal_error"), ("panda_book", "corner_error")])
def test_the_policy_observation_is_the_error_then_the_joint_state(name, error_key):
    """As docs/envs.md says: the task's error, then q and q̇, in float32."""
    td = experiment_env(name, "nullspace", steps=2).reset()
    expected = torch.cat([td[k] for k in (error_key, "joint_position", "joint_velocity")], -1)
    torch.testing.assert_close(td["observation"], expected.to(torch.float32), atol=0, rtol=0)


def test_baseline_is_measured_by_the_same_monitor():
    torch.manual_seed(0)
    env = experiment_env("planar_reach", "baseline", steps=300)
    _, stats = run_episode(env, RandomPolicy(env.action_spec), 300)
    summary = summarize([stats])
    # Reported, not assumed: whatever happened, the monitor's numbers are consistent.
    assert summary["violation_rate"] in (0.0, 1.0)
    assert (stats.max_error > 0.02) == stats.violated
    assert set(stats.constraint_max_error) >= {"back_plane", "front_plane", "left_plane", "right_plane"}


def test_episode_stats_report_the_last_command_and_the_constraints_at_the_end():
    torch.manual_seed(1)
    env = experiment_env("planar_reach", "nullspace", steps=300)
    rollout, stats = run_episode(env, RandomPolicy(env.action_spec), 12)
    assert stats.final_action == pytest.approx(rollout["action"][-1].tolist())
    names = constraint_names(env)
    last = rollout["next", "constraint_errors"][-1].tolist()
    assert stats.final_constraint_error == pytest.approx(dict(zip(names, last)))  # one phase: all active
    assert all(stats.final_constraint_error[n] <= stats.constraint_max_error[n] for n in names)


def test_a_batch_of_envs_steps_each_like_a_single_env():
    """``num_envs=3``: one safety layer over an ArmEnvBatch; every element follows the trajectory a
    single env takes under the same commands (the batched QP solves each element's problem)."""
    c = cfg("panda_book", "nullspace")
    kwargs = dict(policy_rate_hz=c.episode.policy_rate_hz, max_policy_steps=20)
    batched = make_experiment_env(c.env, c.safety, num_envs=3, **kwargs)
    single = make_experiment_env(c.env, c.safety, **kwargs)
    assert batched.batch_size == (3,) and batched.action_spec.shape == (3, single.action_spec.shape[-1])
    commands = torch.rand(6, 3, single.action_spec.shape[-1], generator=torch.Generator().manual_seed(3)) * 2 - 1
    td = batched.reset()
    for a in commands:
        td = batched.step(td.set("action", a))["next"]
    for i in range(3):
        one = single.reset()
        for a in commands:
            one = single.step(one.set("action", a[i]))["next"]
        for key in ("joint_position", "joint_velocity", "constraint_errors", "phase"):
            torch.testing.assert_close(td[key][i], one[key], atol=1e-7, rtol=0)
    assert not td["violation"].any()
    with pytest.raises(ExperimentConfigError, match="num_envs"):
        make_experiment_env(c.env, c.safety, num_envs=0, **kwargs)


def test_the_episodes_of_a_batch_rollout_end_each_at_its_own_end_as_a_single_env_plays_them():
    """``break_when_all_done``: the envs of a batch that are done stop (partial steps) while the others
    go on; ``split_episodes`` gives each element's episode up to its end, and a single env fed that
    episode's commands plays the same episode."""
    c = cfg("planar_reach", "baseline")
    kwargs = dict(policy_rate_hz=c.episode.policy_rate_hz, max_policy_steps=25)
    batched = make_experiment_env(c.env, c.safety, num_envs=3, **kwargs)
    single = make_experiment_env(c.env, c.safety, **kwargs)
    gen = torch.Generator().manual_seed(4)

    def policy(td):
        return td.set("action", torch.rand(td.batch_size + single.action_spec.shape, generator=gen) * 2 - 1)

    rollout = batched.rollout(25, policy=policy, break_when_all_done=True)
    episodes = split_episodes(rollout)
    lengths = [e.shape[0] for e in episodes]
    assert len(set(lengths)) > 1, lengths  # the violations end them at different steps
    for episode in episodes:
        ended = episode["next", "done"][-1].item()
        assert ended or episode.shape[0] == 25
        assert not episode["next", "done"][:-1].any()
        td = single.reset()
        for t in range(episode.shape[0]):
            td = single.step(td.set("action", episode["action"][t]))
            for key in ("observation", "reward", "done", "violation", "constraint_errors"):
                torch.testing.assert_close(td["next", key], episode["next", key][t], atol=1e-7, rtol=0)
            td = single.step_mdp(td)
    assert split_episodes(episodes[0]) == [episodes[0]]
    with pytest.raises(ValueError, match=r"\[T\] or \[B, T\], got \[1, 3, 3\]"):
        split_episodes(rollout[:, :3].unsqueeze(0))


def test_policy_rate_must_divide_into_controller_steps():
    assert policy_steps_per_decision(0.01, 10) == 10
    with pytest.raises(ExperimentConfigError, match="policy_rate_hz=30"):
        policy_steps_per_decision(0.01, 30)
    for bad in (0, -10, float("inf"), True, "10"):
        with pytest.raises(ExperimentConfigError, match="policy_rate_hz must be a finite positive number"):
            policy_steps_per_decision(0.01, bad)


def test_bad_experiment_settings_are_refused_by_name():
    c = cfg("planar_reach", "nullspace")
    for steps in (0, 2.5, True, "300"):
        with pytest.raises(ExperimentConfigError, match="max_policy_steps must be an integer >= 1"):
            make_experiment_env(c.env, c.safety, policy_rate_hz=10, max_policy_steps=steps)
    mistyped = {**c.safety, "treshold": 0.05}
    del mistyped["threshold"]
    with pytest.raises(ExperimentConfigError, match=r"safety: missing \['threshold'\]; unknown \['treshold'\]"):
        make_experiment_env(c.env, mistyped, policy_rate_hz=10, max_policy_steps=10)


def test_unknown_safety_mode_is_refused():
    c = cfg("planar_reach", "nullspace")
    c.safety.mode = "shielded"
    with pytest.raises(ValueError, match=r"safety.mode must be one of \['nullspace', 'baseline'\], got 'shielded'"):
        make_experiment_env(c.env, c.safety, policy_rate_hz=10, max_policy_steps=10)


def _script(name: str, *args):
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_evaluate_script_reports_rates(tmp_path):
    out = _script("evaluate.py", "env=planar_reach", "safety=baseline", "episodes=2", "episode.max_policy_steps=30",
                  f"hydra.run.dir={tmp_path}")
    assert {"env", "safety", "episodes", "violation_rate", "max_error", "success_rate"} <= set(out)
    assert out["env"] == "planar_reach" and out["safety"] == "baseline" and out["episodes"] == 2
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2
    assert out["violation_rate"] == sum(json.loads(ln)["violated"] for ln in lines) / 2
    # the same directory again (two evaluations started in the same second share the default one):
    # refused before anything is written there, Hydra's record of the job that made it included
    assert "- safety=baseline" in (tmp_path / ".hydra" / "overrides.yaml").read_text().splitlines()
    files = {p: p.read_bytes() for p in [tmp_path / "episodes.jsonl", *(tmp_path / ".hydra").iterdir()]}
    assert len(files) == 4  # episodes.jsonl and .hydra's config.yaml, hydra.yaml, overrides.yaml
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    again = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), "episodes=1", "env=panda_reach",
                            f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode != 0 and "episodes.jsonl already exists" in again.stderr, again.stderr[-2000:]
    assert {p: p.read_bytes() for p in files} == files


def test_evaluate_script_refuses_a_missing_checkpoint(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"policy={tmp_path / 'none.pt'}",
                           f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and "none.pt" in proc.stderr
    # the settings' own checks are tests/test_script_settings.py's; here, that the script makes them
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), "policy=toward_goal", "episodes=2.5",
                           f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and "episodes must be an integer >= 1, got 2.5" in proc.stderr, proc.stderr[-2000:]


def test_scripted_policies():
    env = experiment_env("planar_reach", "nullspace", steps=5)
    td = env.reset()
    const = load_policy("constant", env, command=[-1.0, -0.5])
    assert torch.equal(const(td.clone())["action"], torch.tensor([-1.0, -0.5]))
    toward = load_policy("toward_goal", env)
    a = toward(td.clone())["action"]
    assert a.dtype == env.action_spec.dtype
    direction = -td["goal_error"] / td["goal_error"].norm()
    torch.testing.assert_close(a.double(), direction, atol=1e-6, rtol=0)  # action bound 1: the unit vector
    _, stats = run_episode(env, toward, 5)
    assert stats.steps == 5 and not stats.violated
    with pytest.raises(ValueError, match="needs command"):
        load_policy("constant", env)
    with pytest.raises(ValueError, match="3 numbers"):
        load_policy("constant", env, command=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="outside the action bounds"):
        load_policy("constant", env, command=[2.0, 0.0])
    with pytest.raises(ValueError, match="goal_error"):
        load_policy("toward_goal", experiment_env("panda_book", "nullspace", steps=5))
    with pytest.raises(ValueError, match="policy=random does not take one"):
        load_policy("random", env, command=[2.0, 0.0])
    with pytest.raises(ValueError, match="command must be a list of finite numbers, got 'abc'"):
        load_policy("constant", env, command="abc")


def test_render_script_refuses_misread_settings(tmp_path):
    """Checked before anything is built or rendered (the checks themselves: tests/test_script_settings.py)."""
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "render.py"), "mp4=true", "fps=0",
                           f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and "fps must be a finite number > 0, got 0" in proc.stderr
    assert not list(tmp_path.glob("*.png"))
    taken = tmp_path / "a_file"
    taken.write_text("")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "render.py"), f"out_dir={taken}",
                           f"hydra.run.dir={tmp_path / 'h'}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0 and f"File exists: '{taken}'" in proc.stderr  # before the episode is played
    assert "Traceback" not in proc.stderr.split("FileExistsError")[-1]  # no GL context left for the exit


def test_the_book_task_is_solvable_through_the_safe_phase_entry():
    """A PD command on MuJoCo's own end-effector state, ``a = clip(4 (x* − p) − 4 ṗ)``: in C0 to a
    lift point, in C1 to the target. The switch's safe-entry condition fires, no constraint is
    violated, and the book reaches its target lines (the success of eq. 11)."""
    import mujoco
    import numpy as np

    env = experiment_env("panda_book", "nullspace", steps=300)
    physics = env.base_env.physics
    model, data = physics.model.ptr, physics.data.ptr
    ee = model.site("ee").id
    # The book's centre is at the end effector's height, 0.02 m further along y: z = 0.69 puts its
    # corners at 0.59 and 0.79, inside C1's [0.56, 0.8]; y = -0.34 puts the centre at -0.32, between
    # the target lines (y = -0.39, -0.25). The lift point is 0.1 m to the side: lifting straight up
    # from the reset pose (x = 0) switches too (at step 15), but the straight line to the target then
    # ends with joint 1 on its limit, 0.09 m short of it.
    lift, target = np.array([0.1, 0.0, 0.69]), np.array([0.0, -0.34, 0.69])
    jacobian = np.zeros((3, model.nv))
    td = env.reset()
    phases = []
    for _ in range(300):
        mujoco.mj_jacSite(model, data, jacobian, None, ee)
        p, v = data.site_xpos[ee].copy(), jacobian @ data.qvel
        phases.append(int(td["phase"].item()))
        goal = lift if phases[-1] == 0 else target
        td["action"] = torch.as_tensor(np.clip(4.0 * (goal - p) - 4.0 * v, -1.0, 1.0), dtype=torch.float32)
        out = env.step(td)
        if out["next", "done"].item():
            break
        td = env.step_mdp(out)
    print(f"success after {len(phases)} policy steps, switched at {phases.index(1)}")
    assert out["next", "success"].item() and not out["next", "violation"].item()
    assert 1 in phases and out["next", "max_constraint_error"].item() < 0
    corners = np.array([data.site_xpos[model.site(f"book_corner_{i}").id] for i in range(4)])
    assert np.all(corners >= [-0.2, -0.45, 0.56]) and np.all(corners <= [0.2, 0.2, 0.8])  # C1, by MuJoCo


def test_render_script_writes_pictures(tmp_path):
    # 800 wide: more than MuJoCo's default offscreen framebuffer (640 x 480), which the scene leaves unset
    out = _script("render.py", "env=panda_book", "episode.max_policy_steps=3", "frames=[0,3]", "width=800",
                  "height=120", "mp4=true", f"out_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'run'}")
    files = [Path(f) for f in out["files"]]
    assert [f.name for f in files] == ["panda_book_step000.png", "panda_book_step003.png", "panda_book.mp4"]
    from matplotlib import image

    picture = image.imread(files[1])
    assert picture.shape[:2] == (120, 800)
    assert picture[..., :3].std() > 0.01  # not a blank frame
    assert files[2].stat().st_size > 1000


def test_render_script_draws_a_run_on_its_own_settings(tmp_path):
    """``run=``: the run's policy on its env and episode settings (its episodes of 2 policy steps, so
    a frame asked for past them is its last), and an override of those settings is refused."""
    run = tmp_path / "run"
    _script("train.py", "algo=naf", "train.episodes=1", "episode.max_policy_steps=2", "++algo.batch_size=4",
            "++algo.updates_per_episode=1", "progress_bar=false", f"hydra.run.dir={run}")
    out = _script("render.py", f"run={run}", "frames=[0,9]", "width=80", "height=60", f"out_dir={tmp_path}",
                  f"hydra.run.dir={tmp_path / 'render'}")
    assert out["env"] == "planar_reach" and out["policy_steps"] <= 2
    assert [Path(f).name for f in out["files"]] == ["planar_reach_step000.png", f"planar_reach_step{out['policy_steps']:03d}.png"]
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "render.py"), f"run={run}", "env=panda_reach",
                           f"hydra.run.dir={tmp_path / 'refused'}"], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MUJOCO_GL": "osmesa"})
    assert proc.returncode != 0 and "settings are the run's own; drop ['env=panda_reach']" in proc.stderr


def test_the_qp_solver_is_chosen_in_the_safety_config():
    torch.manual_seed(1)
    c = cfg("planar_reach", "nullspace", "safety.qp_solver=daqp")
    env = make_experiment_env(c.env, c.safety, policy_rate_hz=10, max_policy_steps=20)
    projection = next(t for t in env.transform if type(t).__name__ == "NullSpaceProjection")
    assert {ctrl.qp.solver for ctrl in projection.controllers} == {"daqp"}
    _, stats = run_episode(env, RandomPolicy(env.action_spec), 20)
    assert not stats.violated
    baseline = make_experiment_env(c.env, {**c.safety, "mode": "baseline"}, policy_rate_hz=10, max_policy_steps=20)
    projection = next(t for t in baseline.transform if type(t).__name__ == "NullSpaceProjection")
    assert {ctrl.qp.solver for ctrl in projection.controllers} == {"daqp"}  # the baseline's RL-task QP too
    c.safety.qp_solver = "gurobi"
    with pytest.raises(ValueError, match=r"safety.qp_solver must be one of \['piqp', 'daqp'\], got 'gurobi'"):
        make_experiment_env(c.env, c.safety, policy_rate_hz=10, max_policy_steps=20)


def _ablation_cfg(name: str, *overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", return_hydra_config=True,
                       overrides=[f"+experiment={name}", "env=panda_book", "algo=naf", "safety=nullspace", *overrides])


def test_book_ablation_configs_change_only_what_they_name():
    """Each book ablation differs from conf/env/panda_book.yaml in C0's levels and the switch only,
    as its comment says; the default's C1 walls in C0 are C1's cuboid but for its floor."""
    import copy

    from omegaconf import OmegaConf

    default = OmegaConf.to_container(cfg("panda_book", "nullspace").env, resolve=True)
    c0, c1 = default["safety"]["phases"]["C0"]["levels"], default["safety"]["phases"]["C1"]["levels"]
    walls, c1_box = c0[1][1], c1[1][0]
    assert walls["name"] == "c1_walls" and walls["points"] == c1_box["points"] and walls["upper"] == c1_box["upper"]
    assert walls["lower"][:2] == c1_box["lower"][:2] and walls["lower"][2] < c1_box["lower"][2]  # no floor
    corners = [f"book_corner_{i}" for i in range(4)]
    above = {"type": "points_above", "points": corners, "height": 0.555}
    assert default["safety"]["switches"] == [{"from": "C0", "to": "C1", "condition": {
        "type": "all", "of": [above, {"type": "target_phase_safe", "tolerance": 1e-5}]}}]

    reference_c0 = copy.deepcopy(c0)
    del reference_c0[1][1]  # the end-effector cuboid alone
    c0_top = copy.deepcopy(reference_c0)
    c0_top[1].append({"type": "plane", "name": "c1_top", "points": corners, "normal": [0.0, 0.0, -1.0],
                      "offset": -c1_box["upper"][2], "kp": 1.0, "kd": 2.0})
    safe_entry = [{"from": "C0", "to": "C1", "condition": {"type": "all", "of": [above, {"type": "target_phase_safe"}]}}]
    reference_switch = [{"from": "C0", "to": "C1", "condition": above}]
    for name, levels, switches, thresholds in (("book_reference_c0", reference_c0, safe_entry, "0.02,0.05"),
                                               ("book_reference_switch", reference_c0, reference_switch, "0.02,0.05"),
                                               ("book_c0_top", c0_top, safe_entry, "0.02")):
        composed = _ablation_cfg(name)
        env = OmegaConf.to_container(composed.env, resolve=True)
        assert env["safety"]["phases"]["C0"]["levels"] == levels, name
        assert env["safety"]["switches"] == switches, name
        env["safety"]["phases"]["C0"]["levels"], env["safety"]["switches"] = c0, default["safety"]["switches"]
        assert env == default, name
        assert composed.hydra.sweeper.params == {"env": "panda_book", "algo": "naf", "safety": "nullspace",
                                                 "safety.threshold": thresholds, "seed": "0,1,2"}, name

    top = _ablation_cfg("book_c0_top")
    built = make_experiment_env(top.env, top.safety, policy_rate_hz=10, max_policy_steps=3)
    td = built.reset()
    assert "c1_top" in constraint_names(built) and "c1_walls" not in constraint_names(built)
    assert td["max_constraint_error"].item() < 0


def test_episode_stats_count_the_policy_steps_with_qp_failures_and_braking():
    from tensordict import TensorDict

    from nullspace_rl.evaluation import episode_stats

    t = 4
    flags = lambda *on: torch.tensor([[i in on] for i in range(t)])  # noqa: E731
    nxt = TensorDict({
        "constraint_errors": torch.tensor([[-0.1, 0.0], [-0.05, 0.0], [0.0, -0.2], [0.0, -0.01]], dtype=torch.float64),
        "constraint_active": torch.tensor([[True, False], [True, False], [False, True], [False, True]]),
        "reward": torch.ones(t, 1), "success": flags(3), "violation": flags(), "physics_error": flags(),
        "max_constraint_error": torch.tensor([[-0.1], [-0.05], [-0.2], [-0.01]]), "phase_switched": flags(2),
        "nullspace": {"qp_failed": flags(1, 2), "braked": flags(2)},
    }, [t])
    rollout = TensorDict({"next": nxt, "action": torch.zeros(t, 2)}, [t])
    stats = episode_stats(rollout, ["a", "b"], 1.0)
    assert (stats.qp_failed_steps, stats.braked_steps, stats.phase_switches) == (2, 1, 1)
    assert stats.constraint_max_error == {"a": -0.05, "b": -0.01}
    assert stats.final_constraint_error == {"b": -0.01}
    # A constraint never active has no entry; with none active, max_error is None: standard JSON.
    never = rollout.clone()
    never["next", "constraint_active"][:, 1] = False
    assert episode_stats(never, ["a", "b"], 1.0).constraint_max_error == {"a": -0.05}
    never["next", "constraint_active"][:] = False
    never["next", "max_constraint_error"][:] = -torch.inf
    none = episode_stats(never, ["a", "b"], 1.0)
    assert none.constraint_max_error == {} and none.max_error is None
    json.dumps(none.as_dict(), allow_nan=False)
    assert summarize([none, stats])["max_error"] == stats.max_error


def test_inspect_switch_lists_the_rows_that_block_the_safe_entry(tmp_path):
    """A book run whose greedy policy has not switched in its 5 steps: the script replays it and
    every row it names really fails the entry check at the episode's last state."""
    from nullspace_rl.control import build_levels
    from nullspace_rl.envs import make_env
    from nullspace_rl.transforms.phases import entry_rate

    run = tmp_path / "run"
    _script("train.py", "env=panda_book", "algo=naf", "train.episodes=1", "episode.max_policy_steps=5",
            "train.batch_size=4", "progress_bar=false", f"hydra.run.dir={run}")
    out = _script("inspect_switch.py", f"run={run}")
    assert out["steps"] == 5 and out["final_phase"] == "C0" and out["phase_switches"] == 0
    (switch,) = out["switches"]
    assert switch["to"] == "C1" and switch["other_conditions_hold"] is False  # the book is not lifted yet
    assert switch["unsafe_rows"], "at the reset pose the lower corners are below C1's floor"
    book = cfg("panda_book", "nullspace").env
    c1 = build_levels(make_env(cfg=book).robot, book.safety.phases.C1.levels, book.control_timestep)
    tasks = {t.name: t for level in c1 for t in level}
    for row in switch["unsafe_rows"]:
        rate = entry_rate(tasks[row["task"]])
        assert row["error"] - 1e-5 > 0 or row["rate"] + rate * (row["error"] - 1e-5) > 0, row
    errors = [row["error"] for row in switch["unsafe_rows"]]
    assert errors == sorted(errors, reverse=True)
