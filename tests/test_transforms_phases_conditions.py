"""Phase-switch conditions: their bounds, their combination over tasks, their checks, and when they are evaluated."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

from test_transforms_env import DT, Planar3Env, STACK
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import JointLimits, PlaneConstraint, Posture
from nullspace_rl.transforms import (
    ConstraintPhases,
    NullSpaceProjection,
    PhaseSpecError,
    baseline_controller,
    build_condition,
    register_condition,
)
from nullspace_rl.transforms.phases import CONDITION_TYPES, target_phase_safe

F64 = torch.float64


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar3")


@pytest.fixture(scope="module")
def state(robot):
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=F64)
    return robot.state(q, torch.zeros_like(q))


def _ee(robot, state):
    return state.points([robot.site("ee")]).position[0, 0]


def test_points_above_compares_along_the_unit_axis_however_long_the_axis_given(robot, state):
    """The axis is normalized: axis [2, 0, 0] compares the point's x with the height, as [1, 0, 0] does."""
    x = float(_ee(robot, state)[0])
    for axis in ([1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.25, 0.0, 0.0]):
        spec = {"type": "points_above", "points": "ee", "axis": axis}
        assert bool(build_condition(robot, {**spec, "height": x - 0.01})(state, None))
        assert not bool(build_condition(robot, {**spec, "height": x + 0.01})(state, None))


def test_a_point_exactly_at_the_height_is_not_above_it(robot, state):
    """points_above is strict: a point whose coordinate equals the height does not satisfy it."""
    x = float(_ee(robot, state)[0])
    spec = {"type": "points_above", "points": "ee", "axis": [1.0, 0.0, 0.0]}
    assert not bool(build_condition(robot, {**spec, "height": x})(state, None))
    assert bool(build_condition(robot, {**spec, "height": x - 1e-9})(state, None))


def test_a_point_on_the_faces_of_the_box_is_inside_it(robot, state):
    """points_inside_box includes its bounds: a point equal to lower or to upper on every axis is inside."""
    p = _ee(robot, state)
    spec = {"type": "points_inside_box", "points": "ee"}
    assert bool(build_condition(robot, {**spec, "lower": (p - 0.1).tolist(), "upper": p.tolist()})(state, None))
    assert bool(build_condition(robot, {**spec, "lower": p.tolist(), "upper": (p + 0.1).tolist()})(state, None))
    below = (p - 1e-9).tolist()
    assert not bool(build_condition(robot, {**spec, "lower": (p - 0.1).tolist(), "upper": below})(state, None))


def test_a_box_spec_with_an_unknown_key_is_refused_by_name(robot):
    """points_inside_box takes points, lower and upper only: another key (e.g. a points_above height) is refused."""
    spec = {"type": "points_inside_box", "points": "ee", "lower": [0, 0, 0], "upper": [1, 1, 1], "height": 0.5}
    with pytest.raises(PhaseSpecError, match=r"c: unknown keys \['height'\] for type 'points_inside_box'"):
        build_condition(robot, spec, "c")


def test_a_row_exactly_at_the_margin_is_safe_to_enter(robot, state):
    """target_phase_safe asks e <= -margin: a row at rest whose error is exactly -margin passes."""
    task = PlaneConstraint(robot.site("ee"), [1, 0, 0], float(_ee(robot, state)[0]) - 0.1)
    e = float(task.kinematics(state).error[0, 0])
    assert e < 0
    assert bool(target_phase_safe([task], {"margin": -e}, "c")(state, None))
    assert not bool(target_phase_safe([task], {"margin": -e + 1e-9}, "c")(state, None))


def test_every_task_of_the_target_phase_must_be_safe_to_enter(robot, state):
    """With two constraints, the entry is safe only when both are: one violated blocks it, whichever comes first."""
    x = float(_ee(robot, state)[0])
    clear = PlaneConstraint(robot.site("ee"), [1, 0, 0], x - 0.1, name="clear")
    violated = PlaneConstraint(robot.site("ee"), [1, 0, 0], x + 0.1, name="violated")
    assert bool(target_phase_safe([clear], {}, "c")(state, None))
    assert not bool(target_phase_safe([violated], {}, "c")(state, None))
    assert not bool(target_phase_safe([clear, violated], {}, "c")(state, None))
    assert not bool(target_phase_safe([violated, clear], {}, "c")(state, None))


def test_a_target_phase_without_pd_constraints_is_refused(robot):
    """target_phase_safe needs a PD inequality to check: equality tasks and joint limits alone are refused."""
    tasks = [Posture(torch.zeros(3, dtype=F64)), JointLimits(robot.limits, DT)]
    with pytest.raises(PhaseSpecError, match=r"switches\[0\]\.condition: the target phase has no PD constraint"):
        target_phase_safe(tasks, {}, "switches[0].condition")


def test_built_conditions_are_hashable_and_equal_only_to_themselves(robot):
    """Conditions compare by identity (their tensors are not compared), so they can key a dict or fill a set."""
    box = {"type": "points_inside_box", "points": "ee", "lower": [0, 0, 0], "upper": [1, 1, 1]}
    above = {"type": "points_above", "points": "ee", "height": 0.5}
    conditions = [build_condition(robot, box), build_condition(robot, box),
                  build_condition(robot, {"type": "all", "of": [box, above]}),
                  build_condition(robot, {"type": "all", "of": [box, above]})]
    assert len({c: i for i, c in enumerate(conditions)}) == 4
    assert conditions[0] == conditions[0] and conditions[0] != conditions[1] and conditions[2] != conditions[3]


@pytest.mark.parametrize("name", ["", 5, None])
def test_a_condition_type_needs_a_non_empty_string_name(name):
    """register_condition refuses a name that is empty or not a string, and registers nothing."""
    before = dict(CONDITION_TYPES)
    with pytest.raises(ValueError, match="non-empty name"):
        register_condition(name, lambda robot, spec, path: None)
    assert CONDITION_TYPES == before


def _env(robot, switches):
    rl = baseline_controller(HierarchicalController(robot, build_levels(robot, STACK, DT), DT))
    return TransformedEnv(Planar3Env(), Compose(NullSpaceProjection({"C0": rl, "C1": rl}, phase_key="phase"),
                                                ConstraintPhases(["C0", "C1"], switches, robot=robot)))


def test_switches_may_name_their_phases_by_index(robot):
    """from/to given as phase indices: the switch goes from phase 0 to phase 1 and is named by the phases."""
    always = lambda state, td: torch.ones(state.q.shape[0], dtype=torch.bool)  # noqa: E731
    phases = ConstraintPhases(["C0", "C1"], [{"from": 0, "to": 1, "condition": always}], robot=robot)
    assert (phases.switches[0].source, phases.switches[0].target, phases.switches[0].name) == (0, 1, "C0->C1")
    env = _env(robot, [{"from": 0, "to": 1, "condition": always}])
    out = env.step(env.reset().set("action", torch.zeros(2, dtype=F64)))["next"]
    assert out["phase"].tolist() == [1] and out["phase_switched"].tolist() == [True]


def test_a_condition_is_evaluated_only_while_its_switch_can_fire(robot):
    """Once its switch has fired (or while no element is in its source phase), a condition is not called again."""
    calls = []

    def counting(state, td):
        calls.append(1)
        return torch.ones(state.q.shape[0], dtype=torch.bool)

    env = _env(robot, [{"from": "C0", "to": "C1", "condition": counting}])
    r = env.rollout(5, lambda td: td.set("action", torch.zeros(2, dtype=F64)))
    assert r["next", "phase"].flatten().tolist() == [1, 1, 1, 1, 1]
    assert len(calls) == 1


@pytest.mark.parametrize("result", [
    lambda n: torch.ones(n, dtype=F64),            # numbers, not bools
    lambda n: torch.ones(n + 1, dtype=torch.bool),  # one too many
])
def test_a_condition_that_does_not_return_one_bool_per_element_is_refused_naming_the_switch(robot, result):
    """A condition must return one bool per batch element: another dtype or count is a ValueError naming the switch."""
    env = _env(robot, [{"from": "C0", "to": "C1", "name": "go", "condition": lambda state, td: result(state.q.shape[0])}])
    with pytest.raises(ValueError, match=r"condition of switch 'go' must return one bool per batch element \(1\)"):
        env.step(env.reset().set("action", torch.zeros(2, dtype=F64)))
