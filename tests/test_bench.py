"""scripts/bench.py end to end at tiny sizes: every section runs and its figures reach the JSON line."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_bench_reports_every_figure(tmp_path):
    overrides = [
        "envs=[planar_reach,panda_book]", "physics_steps=50", "controller_states=12", "env_policy_steps=1",
        "batch_policy_steps=1", "batch_env=planar_reach", "batch_sizes=[2,64]", "parallel_workers=[1]",
        "train_algos=[naf]", "train_episodes=1", "train_parallel_episodes=[2]", "episode.max_policy_steps=2", "gradient_steps=3",
        "gradient_replay=600",
        "train_overrides=['episode.max_policy_steps=3','algo.batch_size=4','algo.updates_per_episode=1']",
        f"hydra.run.dir={tmp_path}",
    ]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), *overrides],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    expected = {"physics_us_planar_reach", "physics_us_per_control_step_panda_book",
                "controller_us_planar_reach_C0_piqp", "controller_us_panda_book_C1_daqp",
                "controller_us_per_env_planar_reach_batch64_piqp", "env_ms_per_control_step_panda_book_baseline",
                "train_policy_steps_per_s_naf", "train_policy_steps_per_s_naf_parallel2", "gradient_step_ms_naf", "gradient_step_network_kernel_ms_naf",
                "parallel1_ms_per_env_control_step",
                "batch64_ms_per_env_control_step", "batch64_ms_per_env_control_step_daqp",
                "env_ms_per_control_step_planar_reach_nullspace_daqp", "controller_over_physics",
                "batch64_speedup_per_env", "batch64_speedup_per_env_daqp"}
    assert expected <= set(figures)
    assert all(v > 0 for k, v in figures.items() if k not in ("load_average",)), figures
    # a part of the gradient step, measured under the profiler: below the step's own time, not far above
    assert figures["gradient_step_network_kernel_ms_naf"] < 1.5 * figures["gradient_step_ms_naf"]
    # the ratios are the figures they are made of
    assert abs(figures["controller_over_physics"] - figures["controller_us_planar_reach_C0_piqp"]
               / figures["physics_us_per_control_step_planar_reach"]) < 0.06
    assert abs(figures["batch64_speedup_per_env"] - figures["env_ms_per_control_step_planar_reach_nullspace"]
               / figures["batch64_ms_per_env_control_step"]) < 0.02 * figures["batch64_speedup_per_env"] + 0.01


def _script(name: str):
    """scripts/<name>.py as a module, importing its sibling scripts as running it does."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"{name}_script", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    return module


def _composed(config_name: str, *overrides: str):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


#: Each benchmark script's check of its settings, run before any work.
CHECKS = {"bench": "check_config", "bench_controller": "check_config", "bench_qp_solvers": "check_backends"}


@pytest.mark.parametrize(("script", "override", "message"), [
    ("bench", "envs=[planar_reach] batch_env=panda_reach", "batch_env 'panda_reach' must be one of envs ['planar_reach']"),
    ("bench", "train_parallel_episodes=[1]", "train_parallel_episodes entry must be an integer >= 2, got 1"),
    ("bench", "repeats=1.5", "repeats must be an integer >= 1, got 1.5"),
    ("bench", "qp_solvers=[piqp,osqp]",
     "qp_solvers: give a list of one or more of ['piqp', 'daqp'], e.g. [piqp], got ['piqp', 'osqp']"),
    ("bench", "qp_solvers=piqp", "qp_solvers: give a list of one or more of ['piqp', 'daqp'], e.g. [piqp], got 'piqp'"),
    ("bench_controller", "physics_repeats=0", "physics_repeats must be an integer >= 1, got 0"),
    ("bench_controller", "qp_solvers=[]", "qp_solvers: give a list of one or more of ['piqp', 'daqp'], e.g. [piqp], got []"),
    ("bench_qp_solvers", "passes=0", "passes must be an integer >= 1, got 0"),
    ("bench_qp_solvers", "+solver_settings.pigp.eps_abs=1e-13",
     "solver_settings.pigp: not a backend of the hierarchical QP; known: ['piqp', 'daqp']"),
    ("bench_qp_solvers", "solver_settings.piqp=3", "solver_settings.piqp: expected a mapping of settings, got 3"),
    ("bench_qp_solvers", "solver_settings=null", "solver_settings: expected a mapping of backend to settings, got None"),
    ("bench", "+batch_size=[8]", "unknown settings ['batch_size']"),
    ("bench", "+episode.max_steps=3", "episode: unknown settings ['max_steps']"),
    ("bench_controller", "+brakdown=true", "unknown settings ['brakdown']"),
    ("bench_qp_solvers", "+repeat=3", "unknown settings ['repeat']"),
])
def test_benchmarks_refuse_bad_settings(script, override, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        getattr(_script(script), CHECKS[script])(_composed(script, *override.split()))


@pytest.mark.parametrize(("script", "override", "message"), [
    ("bench.py", "repeats=1.5", "repeats must be an integer >= 1, got 1.5"),
    ("bench_controller.py", "physics_repeats=0", "physics_repeats must be an integer >= 1, got 0"),
    ("bench_qp_solvers.py", "passes=0", "passes must be an integer >= 1, got 0"),
])
def test_benchmarks_check_their_settings_before_any_work(tmp_path, script, override, message):
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / script), override, f"hydra.run.dir={tmp_path}"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode != 0 and message in done.stderr, done.stderr[-2000:]


def test_bench_controller_reports_every_figure(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_controller.py"), "repeats=10", "batch=2",
                           "physics_repeats=10", "compile_kinematics=true", "breakdown=true", "qp_only=true", "qp_passes=1",
                           f"hydra.run.dir={tmp_path}"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    expected = {"planar_us_per_step", "panda_us_per_step", "panda_batch2_us_per_env", "physics_us_per_step",
                "planar_us_per_step_daqp", "panda_us_per_step_daqp", "panda_batch2_us_per_env_daqp",
                "kinematics_batch1_eager_us", "kinematics_batch1_compiled_us", "kinematics_batch2_eager_us",
                "kinematics_batch2_compiled_us", "kinematics_batch1_compile_s", "kinematics_batch2_compile_s"}
    expected |= {f"kinematics_rows_{k.removeprefix('kinematics_')}" for k in expected if k.startswith("kinematics_")}
    expected |= {f"qp_{case}_us_per_problem{suffix}" for case in ("planar", "panda", "panda_batch2") for suffix in ("", "_daqp")}
    sections = ("robot_kinematics", "point_kinematics", "task_rows", "step")
    breakdown = {f"breakdown_{s}_{k}_{f}" for s in ("piqp", "daqp") for k in sections for f in ("us", "torch_calls")}
    breakdown |= {"breakdown_piqp_qp_and_rest_us", "breakdown_daqp_qp_and_rest_us"}
    assert set(figures) == expected | breakdown
    # a difference of timings (the QP's share) can come out below 0 on a loaded machine at 10 states
    assert all(v > 0 for k, v in figures.items() if "qp_and_rest" not in k)
    for s in ("piqp", "daqp"):  # the same code runs whatever the backend: the same torch calls
        assert figures[f"breakdown_{s}_step_torch_calls"] == figures["breakdown_piqp_step_torch_calls"]
        assert figures[f"breakdown_{s}_robot_kinematics_torch_calls"] >= 10


def test_bench_qp_solvers_compares_the_backends_on_the_controllers_qps(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_qp_solvers.py"), "repeats=8", "passes=1",
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(figures) == {"planar", "panda"}
    for case, levels in (("planar", 4), ("panda", 3)):
        assert set(figures[case]) == {"piqp", "daqp", "quadprog"}
        for backend, r in figures[case].items():
            assert r["failed"] == 0 and len(r["level_us"]) == levels and r["us_per_solve"] > 0
            assert abs(sum(r["level_us"]) - r["us_per_solve"]) <= 0.1 * levels  # the levels' rounded shares
        # the same QPs: DAQP and quadprog (exact active-set solves) agree closely, PIQP to its tolerance
        assert figures[case]["daqp"]["max_x_difference"] == 0.0
        assert figures[case]["quadprog"]["max_x_difference"] < 1e-8
        assert figures[case]["piqp"]["max_x_difference"] < 1e-4
        assert len(figures[case]["piqp"]["solver_used"]) == levels


def test_bench_qp_solvers_refuses_an_unknown_backend_before_any_work(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_qp_solvers.py"), "backends=[piqp,osqp]",
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode != 0 and "backends: give a list of one or more of ['piqp', 'daqp', 'quadprog']" in done.stderr
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_qp_solvers.py"), "backends=[piqp]",
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode != 0 and "reference 'daqp' must be one of backends ['piqp']" in done.stderr


@pytest.mark.parametrize("override, match", [
    ("train_algos=[reinforce]", "train_algos: 'reinforce'"),
    ("gradient_replay=100", r"gradient_replay \(100\) must hold at least one batch of ddpg \(512, on planar_reach\)"),
    ("train_env=planar", "train_env 'planar': no schedule"),
])
def test_bench_refuses_gradient_settings_it_could_not_time(override, match):
    """Checked before any section runs: a learner without a replay, a replay smaller than a batch (no
    step would run, and the step time would be that of no step), an unknown training env."""
    import importlib.util

    from hydra import compose, initialize_config_dir

    spec = importlib.util.spec_from_file_location("bench_script", ROOT / "scripts" / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="bench", overrides=[override])
    with pytest.raises(ValueError, match=match):
        bench.check_config(cfg)


@pytest.mark.parametrize(("override", "message"), [
    ("start_q=[2.5,-0.8,-2.5]", "start_q: joints [0, 2] outside the joint limits"),
    ("start_q=[0.3,-0.8]", "start_q must have 3 entries, got 2"),
    ("command_rate_hz=30", "command_rate_hz (30) must divide control_rate_hz (100)"),
    ("+comand_bound=5", "unknown settings ['comand_bound']"),
])
def test_demo_controller_refuses_bad_settings_before_the_run(tmp_path, override, message):
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo_controller.py"), override,
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode != 0 and message in done.stderr, done.stderr[-2000:]
