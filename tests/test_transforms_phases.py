"""ConstraintPhases: the switch fires exactly when its condition first holds, once per episode."""

import copy
import pickle
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from test_transforms_env import DT, KinematicEnv, Planar3Env, STACK
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.robot import Robot
from nullspace_rl.robot.types import PointRef
from nullspace_rl.transforms import (
    CONDITION_TYPES,
    ConstraintMonitor,
    ConstraintPhases,
    NullSpaceProjection,
    PhaseSpecError,
    Switch,
    TransformConfigError,
    baseline_controller,
    build_condition,
    register_condition,
)
from nullspace_rl.transforms.phases import AllOf, PointsAbove, TargetPhaseSafe

RIGHT_OF_055 = {"type": "points_above", "points": "ee", "axis": [1.0, 0.0, 0.0], "height": 0.55}


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def always(state, td):
    return torch.ones(state.q.shape[0], dtype=torch.bool)


def phased_env(robot, switches, batch=()):
    rl = baseline_controller(HierarchicalController(robot, build_levels(robot, STACK, DT), DT))
    return TransformedEnv(
        Planar3Env(batch_size=batch),
        Compose(
            NullSpaceProjection({"C0": rl, "C1": rl}, phase_key="phase"),
            ConstraintPhases(["C0", "C1"], switches, robot=robot),
        ),
    )


def push(cmd):
    cmd = torch.as_tensor(cmd, dtype=torch.float64)
    return lambda td: td.set("action", cmd.clone())


def test_switch_fires_when_the_condition_first_holds_and_once(robot):
    env = phased_env(robot, [{"from": "C0", "to": "C1", "condition": RIGHT_OF_055}])
    check_env_specs(env)
    td = env.reset()
    assert td["phase"].tolist() == [0] and td["phase"].dtype == torch.int64 and not td["phase_switched"].item()
    r = env.rollout(60, push([1.0, 0.0]))
    x = r["next", "ee_position"][:, 0]
    first = int(torch.nonzero(x > 0.55)[0])
    switched = r["next", "phase_switched"].squeeze(-1)
    assert switched.nonzero().flatten().tolist() == [first]
    phase = r["next", "phase"].squeeze(-1)
    assert (phase[:first] == 0).all() and (phase[first:] == 1).all()
    # The step after the switch is taken in the new phase (the projection reads it from the root).
    assert r["phase"][first + 1].item() == 1 and r["phase"][first].item() == 0


def test_each_switch_fires_only_once_per_episode(robot):
    switches = [
        {"from": "C0", "to": "C1", "condition": RIGHT_OF_055},
        {"from": "C1", "to": "C0", "condition": {"type": "callable", "fn": "test_transforms_phases:always"}},
    ]
    env = phased_env(robot, switches)
    r = env.rollout(60, push([1.0, 0.0]))
    first = int(torch.nonzero(r["next", "ee_position"][:, 0] > 0.55)[0])
    phase = r["next", "phase"].squeeze(-1)
    # C0 -> C1 when x > 0.55, C1 -> C0 at the next step, then C0 -> C1 never again although x > 0.55.
    assert r["next", "phase_switched"].squeeze(-1).nonzero().flatten().tolist() == [first, first + 1]
    assert phase[first].item() == 1 and (phase[first + 1 :] == 0).all()
    assert r["next", "phase_switches_fired"][-1].tolist() == [True, True]
    # A new episode can switch again.
    td = env.reset()
    assert td["phase_switches_fired"].tolist() == [False, False] and td["phase"].item() == 0


def test_batched_elements_switch_independently(robot):
    env = phased_env(robot, [{"from": "C0", "to": "C1", "condition": RIGHT_OF_055}], batch=(2,))
    check_env_specs(env)
    r = env.rollout(40, push([[1.0, 0.0], [-1.0, 0.0]]))
    assert r.shape == (2, 40)  # batch first, then time
    assert r["next", "phase"][:, -1].flatten().tolist() == [1, 0]
    assert r["next", "phase_switched"][0].sum().item() == 1 and not r["next", "phase_switched"][1].any()


def test_a_partial_step_switches_only_the_elements_it_advances(robot):
    env = phased_env(robot, [{"from": "C0", "to": "C1", "condition": {"type": "callable", "fn": "test_transforms_phases:always"}}],
                     batch=(2,))
    td = env.reset().set("action", torch.zeros(2, 2, dtype=torch.float64))
    out = env.step(td.set("_step", torch.tensor([False, True])))["next"]
    assert out["phase"].flatten().tolist() == [0, 1] and out["phase_switched"].flatten().tolist() == [False, True]
    assert out["phase_switches_fired"].flatten().tolist() == [False, True]


def test_the_first_listed_switch_that_holds_fires_and_only_it(robot):
    """Two switches out of C0 that both hold: the first listed one fires (C0 -> C1), the other does not."""
    rl = baseline_controller(HierarchicalController(robot, build_levels(robot, STACK, DT), DT))
    switches = [{"from": "C0", "to": "C1", "condition": always}, {"from": "C0", "to": "C2", "condition": always}]
    env = TransformedEnv(Planar3Env(), Compose(
        NullSpaceProjection({"C0": rl, "C1": rl, "C2": rl}, phase_key="phase"),
        ConstraintPhases(["C0", "C1", "C2"], switches, robot=robot),
    ))
    out = env.step(env.reset().set("action", torch.zeros(2, dtype=torch.float64)))["next"]
    assert out["phase"].tolist() == [1] and out["phase_switched"].tolist() == [True]
    assert out["phase_switches_fired"].tolist() == [True, False]


def test_projection_and_monitor_follow_the_phase(robot):
    ee = robot.site("ee")
    from nullspace_rl.tasks import PlaneConstraint

    levels0 = STACK
    ctrl0 = HierarchicalController(robot, build_levels(robot, levels0, DT), DT)
    rl = baseline_controller(ctrl0)
    wide = PlaneConstraint(ee, [-1.0, 0.0, 0.0], -0.9, name="far_right")
    ctrl1 = HierarchicalController(robot, [[wide], rl.levels[0]], DT)
    calls = {"C0": 0, "C1": 0}
    for name, c in (("C0", ctrl0), ("C1", ctrl1)):
        original = c.solve

        def solve(q, qd, command=None, _orig=original, _name=name):
            calls[_name] += 1
            return _orig(q, qd, command)

        c.solve = solve
    env = TransformedEnv(
        Planar3Env(),
        Compose(
            NullSpaceProjection({"C0": ctrl0, "C1": ctrl1}, phase_key="phase"),
            ConstraintMonitor.from_controllers({"C0": ctrl0, "C1": ctrl1}, phase_key="phase"),
            ConstraintPhases(["C0", "C1"], [{"from": "C0", "to": "C1", "condition": always}], robot=robot),
        ),
    )
    check_env_specs(env)
    calls.update(C0=0, C1=0)
    r = env.rollout(5, push([0.0, 0.0]))
    assert calls == {"C0": 1, "C1": 4}
    names = env.transform[1].constraint_names
    assert names[-1] == "far_right"
    # Step 0 is measured in C0 (the phase the action was taken in), the next ones in C1.
    assert r["next", "constraint_active"][0, -1].item() is False
    assert r["next", "constraint_active"][1:, -1].all() and not r["next", "constraint_active"][1:, 0].any()


def test_conditions(robot):
    state = robot.state(torch.tensor([[0.3, -0.8, -1.3], [2.0, 0.0, 0.0]], dtype=torch.float64))
    p = state.points([robot.site("ee")]).position[:, 0]
    box = build_condition(robot, {"type": "points_inside_box", "points": "ee", "lower": [0.4, 0.0, -0.1], "upper": [0.6, 0.4, 0.1]})
    assert box(state, None).tolist() == [bool(0.4 <= p[0, 0] <= 0.6 and 0 <= p[0, 1] <= 0.4), False]
    above = build_condition(robot, {"type": "points_above", "points": ["ee", {"link": "link3", "offset": [0, 0, 0]}], "height": -0.1})
    assert above(state, None).tolist() == [True, True]
    assert build_condition(robot, always) is always
    # Over several points, both conditions hold only when every point does (ee and link2's origin,
    # apart along x and y at the first state).
    link2 = {"link": "link2", "offset": [0, 0, 0]}
    two = state.points([robot.site("ee"), PointRef("link2", torch.zeros(3, dtype=torch.float64))]).position[0]
    (x_low, x_high), far = sorted(two[:, 0].tolist()), float((two[0] - two[1]).abs().max())
    assert x_high - x_low > 0.1 and far > 0.1
    above = {"type": "points_above", "points": ["ee", link2], "axis": [1.0, 0.0, 0.0]}
    assert build_condition(robot, {**above, "height": x_low - 0.01})(state, None).tolist()[0]
    assert not build_condition(robot, {**above, "height": 0.5 * (x_low + x_high)})(state, None).tolist()[0]
    around_ee = {"lower": (two[0] - 0.01).tolist(), "upper": (two[0] + 0.01).tolist()}
    inside = {"type": "points_inside_box", **around_ee}
    assert build_condition(robot, {**inside, "points": "ee"})(state, None).tolist()[0]
    assert not build_condition(robot, {**inside, "points": ["ee", link2]})(state, None).tolist()[0]

    register_condition("never", lambda robot, spec, path: (lambda state, td: torch.zeros(state.q.shape[0], dtype=torch.bool)))
    try:
        assert not build_condition(robot, {"type": "never"})(state, None).any()
    finally:
        CONDITION_TYPES.pop("never")


def test_spec_errors_name_the_entry(robot):
    ok = {"from": "C0", "to": "C1", "condition": RIGHT_OF_055}
    with pytest.raises(PhaseSpecError, match=r"switches\[1\]\.to: unknown phase 'C3'"):
        ConstraintPhases(["C0", "C1"], [ok, {**ok, "to": "C3"}], robot=robot)
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition\.type: unknown condition type 'above'"):
        ConstraintPhases(["C0", "C1"], [{**ok, "condition": {"type": "above"}}], robot=robot)
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition\.height: missing"):
        ConstraintPhases(["C0", "C1"], [{**ok, "condition": {"type": "points_above", "points": "ee"}}], robot=robot)
    for height in (float("nan"), float("-inf"), "inf", "0.555", True):  # never holds (NaN), always (-inf); not numbers
        with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition\.height: expected a finite number"):
            ConstraintPhases(["C0", "C1"], [{**ok, "condition": {**RIGHT_OF_055, "height": height}}], robot=robot)
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition\.points"):
        ConstraintPhases(["C0", "C1"], [{**ok, "condition": {**RIGHT_OF_055, "points": "nope"}}], robot=robot)
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition\.fn: cannot import"):
        ConstraintPhases(["C0", "C1"], [{**ok, "condition": {"type": "callable", "fn": "no_such_module:f"}}], robot=robot)
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]: a switch has keys"):
        ConstraintPhases(["C0", "C1"], [{"from": "C0", "to": "C1", "when": RIGHT_OF_055}], robot=robot)
    with pytest.raises(PhaseSpecError, match="unique"):
        ConstraintPhases(["C0", "C0"], [], robot=robot)
    phases = ConstraintPhases(["C0", "C1"], [ok], robot=robot)
    assert phases.phase_index("C1") == 1
    assert ConstraintPhases(["C0", "C1"], [Switch(0, 1, always, "go")], robot=robot).switches[0].name == "go"
    with pytest.raises(PhaseSpecError, match="unknown phase 'C9'"):
        phases.phase_index("C9")


def test_construction_checks_the_robot_switch_objects_and_joint_indices(robot):
    ok = {"from": "C0", "to": "C1", "condition": always}
    with pytest.raises(PhaseSpecError, match="robot: switch conditions"):
        ConstraintPhases(["C0", "C1"], [ok])
    with pytest.raises(PhaseSpecError, match="robot: switch conditions"):
        ConstraintPhases(["C0", "C1"], [Switch(0, 1, always, "go")])
    with pytest.raises(PhaseSpecError, match="robot must be"):
        ConstraintPhases(["C0", "C1"], [ok], robot="planar3")
    assert ConstraintPhases(["C0", "C1"]).switches == []  # without switches the robot is not needed
    for switch, match in ((Switch(0, 5, always, "x"), r"switches\[0\]\.target: unknown phase index 5"),
                          (Switch(-1, 1, always, "x"), r"switches\[0\]\.source: unknown phase index -1"),
                          (Switch(1, 1, always, "x"), r"switches\[0\]: source and target are the same phase 'C1'"),
                          (Switch(0, 1, None, "x"), r"switches\[0\]\.condition: expected a callable")):
        with pytest.raises(PhaseSpecError, match=match):
            ConstraintPhases(["C0", "C1"], [switch], robot=robot)
    with pytest.raises(TransformConfigError, match="joint_indices must list the robot's 3 joints"):
        ConstraintPhases(["C0"], robot=robot, joint_indices=[0])


def test_specs_check_the_joint_keys_and_that_outputs_are_new(robot):
    switch = [{"from": "C0", "to": "C1", "condition": always}]
    env = TransformedEnv(Planar3Env(), ConstraintPhases(["C0", "C1"], switch, robot=robot, joint_position_key="qpos"))
    with pytest.raises(TransformConfigError, match="joint_position_key 'qpos' is not among the environment's observations"):
        env.observation_spec
    env = TransformedEnv(KinematicEnv(extra_obs=["phase"]), ConstraintPhases(["C0", "C1"], switch, robot=robot))
    with pytest.raises(TransformConfigError, match="phase_key 'phase' is already an observation"):
        env.observation_spec
    env = TransformedEnv(KinematicEnv(extra_obs=["phase"]), ConstraintPhases(["C0", "C1"], switch, robot=robot, phase_key="stage"))
    check_env_specs(env)
    assert env.rollout(2)["next", "stage"].flatten().tolist() == [1, 1]


def test_bad_phase_in_the_data_names_the_key(robot):
    env = phased_env(robot, [{"from": "C0", "to": "C1", "condition": RIGHT_OF_055}])
    td = env.reset().set("action", torch.zeros(2, dtype=torch.float64))
    with pytest.raises(ValueError, match="'phase'.*unknown phase index 7"):
        env.step(td.clone().set("phase", torch.tensor([7])))
    with pytest.raises(ValueError, match="'phase'.*integer"):
        env.step(td.clone().set("phase", torch.tensor([0.5])))


def test_the_book_phases_pickle_and_copy_and_decide_as_the_original():
    """The book's switch (``all`` of ``points_above`` and ``target_phase_safe``) survives pickling
    and deep-copying, after steps, with every transform of its Compose; each copy's condition gives
    the original's value, and the switch fires at a state where it holds (the book lifted)."""
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=panda_book"])
    env = make_experiment_env(cfg.env, cfg.safety, policy_rate_hz=cfg.episode.policy_rate_hz, max_policy_steps=5)
    env.rollout(2)
    phases = next(t for t in env.transform if isinstance(t, ConstraintPhases))
    condition = phases.switches[0].condition
    assert isinstance(condition, AllOf)
    assert [type(c) for c in condition.conditions] == [PointsAbove, TargetPhaseSafe]
    robot = phases.robot
    q0 = env.reset()["joint_position"].reshape(1, -1)
    raised = q0 + torch.tensor([0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0], dtype=torch.float64)  # the elbow opened
    inside = q0 + torch.tensor([0.0, 0.25, 0.17, 0.48, 0.0, 0.10, 0.0], dtype=torch.float64)
    states = [robot.state(q, torch.zeros_like(q)) for q in (q0, raised, inside)]
    parts = [[bool(c(s, None)) for c in condition.conditions] for s in states]
    # the start: the book below the height; raised: above it, but C1's cuboid not yet safe to enter; then both
    assert parts == [[False, False], [True, False], [True, True]]
    original = [bool(condition(s, None)) for s in states]
    assert original == [False, False, True]
    for clone in (pickle.loads(pickle.dumps(env.transform)), copy.deepcopy(env.transform)):
        cloned = next(t for t in clone if isinstance(t, ConstraintPhases)).switches[0].condition
        assert [bool(cloned(s, None)) for s in states] == original
