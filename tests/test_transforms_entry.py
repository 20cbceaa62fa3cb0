"""Entering a constraint phase safely: the target_phase_safe condition and the `all` combinator."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import PlaneConstraint
from nullspace_rl.transforms.phases import PhaseSpecError, build_condition, entry_rate, target_phase_safe

F64 = torch.float64


@pytest.mark.parametrize("kp, kd", [(1.0, 2.0), (16.0, 9.0), (4.0, 5.0)])
def test_from_an_entry_safe_state_the_pd_dynamics_never_cross_the_boundary(kp, kd):
    robot = load_robot("planar3")
    task = PlaneConstraint(robot.site("ee"), [0, 1, 0], -0.6, kp=kp, kd=kd)
    lam = entry_rate(task)
    assert lam == pytest.approx(0.5 * (kd + math.sqrt(kd * kd - 4 * kp)))
    rng = np.random.default_rng(0)
    dt, worst_safe, crossed_unsafe = 1e-3, -np.inf, 0
    for _ in range(200):
        e0 = -rng.uniform(0.001, 0.2)
        de0 = rng.uniform(-1.0, 1.0)
        e, de, peak = e0, de0, e0
        for _ in range(int(8.0 / dt)):  # semi-implicit Euler of ë = −kp e − kd ė
            de += dt * (-kp * e - kd * de)
            e += dt * de
            peak = max(peak, e)
        if de0 + lam * e0 <= 0:
            worst_safe = max(worst_safe, peak)
        elif peak > 1e-6:
            crossed_unsafe += 1
    assert worst_safe <= 1e-9  # entry-safe states stay inside
    assert crossed_unsafe > 0  # and the condition is not vacuous: other states do cross


def test_underdamped_gains_are_refused():
    robot = load_robot("planar3")
    task = PlaneConstraint(robot.site("ee"), [0, 1, 0], -0.6, kp=16.0, kd=2.0, name="wobbly")
    with pytest.raises(PhaseSpecError, match="wobbly"):
        target_phase_safe([task], {}, "switches[0].condition")


def test_condition_on_robot_states():
    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=F64)
    state0 = robot.state(q, torch.zeros_like(q))
    y = float(state0.points([robot.site("ee").link], robot.site("ee").offset[None]).position[0, 0, 1])
    # A plane 5 cm beyond the end effector along +y: y <= y0 + 0.05.
    task = PlaneConstraint(robot.site("ee"), [0, -1, 0], -(y + 0.05))
    cond = target_phase_safe([task], {}, "c")
    assert bool(cond(state0, None))
    # Moving towards it: find the joint velocity giving ee velocity +y, then scale it.
    p = state0.points([robot.site("ee").link], robot.site("ee").offset[None])
    qd_dir = torch.linalg.pinv(p.jacobian[0, 0, :2]) @ torch.tensor([0.0, 1.0], dtype=F64)
    slow = robot.state(q, (0.02 * qd_dir)[None])   # ė = 0.02 < λ·0.05
    fast = robot.state(q, (0.2 * qd_dir)[None])    # ė = 0.2 > λ·0.05
    assert bool(cond(slow, None)) and not bool(cond(fast, None))
    with pytest.raises(PhaseSpecError, match="margin"):
        target_phase_safe([task], {"margin": -1}, "c")
    assert not bool(target_phase_safe([task], {"margin": 0.1}, "c")(state0, None))


def test_tolerance_moves_the_bounds_out_for_the_check():
    """A point at rest 1e-6 outside a plane (where a pressed constraint settles) blocks the entry
    without tolerance and passes with 1e-5; 2e-5 outside still blocks; moving outwards blocks."""
    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=F64)
    state = robot.state(q, torch.zeros_like(q))
    ee = robot.site("ee")
    y = float(state.points([ee.link], ee.offset[None]).position[0, 0, 1])
    just_outside = PlaneConstraint(ee, [0, -1, 0], -(y - 1e-6))  # e = y − (y − 1e-6) = 1e-6
    further_outside = PlaneConstraint(ee, [0, -1, 0], -(y - 2e-5))
    assert not bool(target_phase_safe([just_outside], {}, "c")(state, None))
    assert bool(target_phase_safe([just_outside], {"tolerance": 1e-5}, "c")(state, None))
    assert not bool(target_phase_safe([further_outside], {"tolerance": 1e-5}, "c")(state, None))
    p = state.points([ee.link], ee.offset[None])
    qd_out = torch.linalg.pinv(p.jacobian[0, 0, :2]) @ torch.tensor([0.0, 1e-4], dtype=F64)  # ė = 1e-4
    moving = robot.state(q, qd_out[None])
    assert not bool(target_phase_safe([just_outside], {"tolerance": 1e-5}, "c")(moving, None))
    with pytest.raises(PhaseSpecError, match="tolerance"):
        target_phase_safe([just_outside], {"tolerance": -1e-5}, "c")

    # The rows that block the entry, as unsafe_entry_rows lists them.
    from nullspace_rl.transforms import unsafe_entry_rows

    inside = PlaneConstraint(ee, [0, -1, 0], -(y + 0.05), name="inside")
    assert unsafe_entry_rows([just_outside, inside], state) == [
        {"task": just_outside.name, "row": 0, "error": pytest.approx(1e-6), "rate": pytest.approx(0.0, abs=1e-12)}]
    assert unsafe_entry_rows([just_outside, inside], state, {"tolerance": 1e-5}) == []
    blocked = unsafe_entry_rows([just_outside], moving, {"tolerance": 1e-5})
    assert len(blocked) == 1 and blocked[0]["rate"] == pytest.approx(1e-4)
    for tolerance in ("small", "1e-5", True):  # a number's string or a flag is not a number
        with pytest.raises(PhaseSpecError, match="tolerance: expected a number >= 0"):
            unsafe_entry_rows([just_outside], state, {"tolerance": tolerance})
    with pytest.raises(PhaseSpecError, match="no PD constraint"):
        unsafe_entry_rows([], state)


def test_every_row_of_a_task_must_be_entry_safe_and_the_worst_row_is_listed_first():
    """A plane on two points with only one of them on the wrong side blocks the entry;
    ``unsafe_entry_rows`` lists the rows by error, largest first (e = d − n·p by hand)."""
    from nullspace_rl.robot.types import PointRef
    from nullspace_rl.transforms import unsafe_entry_rows

    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=F64)
    state = robot.state(q, torch.zeros_like(q))
    points = [robot.site("ee"), PointRef("link2", torch.zeros(3, dtype=F64))]
    x = state.points(points).position[0, :, 0]
    assert float((x[0] - x[1]).abs()) > 0.1
    between = PlaneConstraint(points, [1, 0, 0], float(x.mean()))  # allowed side: x ≥ d
    assert ((float(x.mean()) - x) > 0).tolist().count(True) == 1  # one row violated, one not
    assert not bool(target_phase_safe([between], {}, "c")(state, None))
    clear = PlaneConstraint(points, [1, 0, 0], float(x.min()) - 0.5)
    assert bool(target_phase_safe([clear], {}, "c")(state, None))

    x_ee = float(x[0])
    small = PlaneConstraint(points[0], [1, 0, 0], x_ee + 0.01, name="small")
    large = PlaneConstraint(points[0], [1, 0, 0], x_ee + 0.2, name="large")
    rows = unsafe_entry_rows([small, large], state)
    assert [r["task"] for r in rows] == ["large", "small"]
    assert [r["error"] for r in rows] == [pytest.approx(0.2), pytest.approx(0.01)]


def test_all_combines_conditions_and_unknown_types_are_named():
    robot = load_robot("planar3")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=F64)
    state = robot.state(q, torch.zeros_like(q))
    task = PlaneConstraint(robot.site("ee"), [0, 1, 0], -0.6)
    both = build_condition(robot, {"type": "all", "of": [
        {"type": "points_above", "points": "ee", "height": -1.0},
        {"type": "target_phase_safe"}]}, "c", [task])
    assert bool(both(state, None))
    never = build_condition(robot, {"type": "all", "of": [
        {"type": "points_above", "points": "ee", "height": 5.0}, {"type": "target_phase_safe"}]}, "c", [task])
    assert not bool(never(state, None))
    with pytest.raises(PhaseSpecError, match=r"c\.of\[1\]\.type.*'nope'.*all"):
        build_condition(robot, {"type": "all", "of": [{"type": "target_phase_safe"}, {"type": "nope"}]}, "c", [task])
    with pytest.raises(PhaseSpecError, match="phases' tasks"):
        build_condition(robot, {"type": "target_phase_safe"}, "c")
