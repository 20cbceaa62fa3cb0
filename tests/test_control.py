"""HierarchicalController, the config stack builder, and the closed loop on MuJoCo physics."""

from __future__ import annotations

import copy
import logging

import mujoco
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from hqp_backends import fail_problem

from nullspace_rl.control import (
    ControllerConfigError,
    HierarchicalController,
    StackSpecError,
    build_levels,
    build_task,
    run_closed_loop,
)
from nullspace_rl.hqp import HQPBatchResult
from nullspace_rl.robot import KinematicState, Robot, asset_path
from nullspace_rl.tasks import AccelerationCommand, CommandError, PlaneConstraint, Posture

STACK = OmegaConf.load("conf/stack/planar3_table1.yaml").levels
START = np.array([0.3, -0.8, -1.3])
DT = 0.01


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(asset_path("planar3"))


@pytest.fixture()
def controller(model):
    robot = Robot.from_model(model)
    return HierarchicalController(robot, build_levels(robot, STACK, DT), DT)


def test_single_equality_level_is_the_damped_pseudo_inverse(model):
    robot = Robot.from_model(model)
    lam = 1e-3
    controller = HierarchicalController(robot, [[Posture(START, kp=1.0, kd=2.0)]], DT, regularization=lam)
    q, qd = torch.tensor([0.1, 0.2, -0.3], dtype=torch.float64), torch.tensor([0.5, -0.2, 0.1], dtype=torch.float64)
    b = -(q - torch.as_tensor(START)) - 2.0 * qd
    qdd = controller.solve(q, qd).qdd[0]
    expected = b / (1.0 + lam)  # (AᵀA + λI)⁻¹ Aᵀ b with A = I
    torch.testing.assert_close(qdd, expected, atol=1e-7, rtol=0)


def test_command_reaches_the_end_effector_in_free_space(controller):
    q = torch.as_tensor(START)
    qd = torch.zeros(3, dtype=torch.float64)
    a = torch.tensor([0.3, -0.2], dtype=torch.float64)
    out = controller.solve(q, qd, a)
    assert out.failed_level.item() == -1 and not out.braked.item()
    state = controller.robot.state(q, qd)
    p = state.points([controller.robot.site("ee").link], controller.robot.site("ee").offset[None])
    ee_acc = p.jacobian[0, 0] @ out.qdd[0] + p.bias_acceleration[0, 0]
    # Away from every constraint the command is tracked up to the damping of λ‖q̈‖² (λ = 5e-5 against
    # squared singular values of J ~ 0.1: a relative error below 1e-3), and the RL level's reported
    # slack is that residual, up to the ±1e-5 band in which the posture level below may move it.
    torch.testing.assert_close(ee_acc[:2], a, atol=0, rtol=1e-3)
    band = controller.qp.equality_band
    torch.testing.assert_close(out.slacks[2][0], ee_acc[:2] - a, atol=band * 1.01, rtol=0)
    assert [w.shape[1] for w in out.slacks] == [sum(t.dim for t in level) for level in controller.levels]


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_batch_equals_single_solves(model, solver):
    robot = Robot.from_model(model)
    controller = HierarchicalController(robot, build_levels(robot, STACK, DT), DT, solver=solver)
    rng = np.random.default_rng(0)
    for _ in range(3):  # the batch's solvers set up, then updated (DAQP: warm-started per batch position)
        q = torch.as_tensor(START + rng.uniform(-0.2, 0.2, (4, 3)))
        qd = torch.as_tensor(rng.uniform(-0.5, 0.5, (4, 3)))
        a = torch.as_tensor(rng.uniform(-1, 1, (4, 2)))
        batch = controller.solve(q, qd, a)
        singles = [controller.solve(q[i], qd[i], a[i]) for i in range(4)]
        torch.testing.assert_close(batch.qdd, torch.cat([s.qdd for s in singles]), atol=1e-9, rtol=0)
        for p, w in enumerate(batch.slacks):
            torch.testing.assert_close(w, torch.cat([s.slacks[p] for s in singles]), atol=1e-9, rtol=0)
        assert (batch.failed_level == -1).all()


def test_compiled_rows_give_the_eager_solution_and_follow_changed_parameters(model):
    """``compile=True``: the same q̈ as the eager controller (the rows agree to rounding, DAQP is exact),
    a task parameter assigned anew is picked up (Dynamo's guards recompile), a bad flag is refused."""
    robot = Robot.from_model(model)
    eager, compiled = (HierarchicalController(robot, build_levels(robot, STACK, DT), DT, solver="daqp", compile=c)
                       for c in (False, True))
    rng = np.random.default_rng(3)
    q = torch.as_tensor(START + rng.uniform(-0.2, 0.2, (6, 3)))
    qd = torch.as_tensor(rng.uniform(-0.5, 0.5, (6, 3)))
    a = torch.as_tensor(rng.uniform(-1, 1, (6, 2)))
    for i in range(6):  # batch 1, each command new
        torch.testing.assert_close(compiled.solve(q[i], qd[i], a[i]).qdd, eager.solve(q[i], qd[i], a[i]).qdd,
                                   atol=1e-9, rtol=0)
    planes = [next(t for t in c.tasks if isinstance(t, PlaneConstraint)) for c in (eager, compiled)]
    for plane in planes:
        plane.offset = plane.offset + 0.3  # a plane much closer: other rows, another optimum
    before = eager.solve(q[0], qd[0], a[0]).qdd
    torch.testing.assert_close(compiled.solve(q[0], qd[0], a[0]).qdd, before, atol=1e-9, rtol=0)
    with pytest.raises(CommandError, match="batch size 2"):  # the task's own error, not the tracer's
        compiled.solve(q[0], qd[0], a[:2])
    assert compiled.compile  # a bad input does not turn compiling off
    copied = copy.deepcopy(compiled)  # without its graph, which the copy compiles again
    assert copied._compiled is None and copied.compile
    with pytest.raises(ControllerConfigError, match="compile"):
        HierarchicalController(robot, build_levels(robot, STACK, DT), DT, compile="yes")


def test_rows_that_cannot_be_compiled_are_evaluated_eagerly(model, monkeypatch, caplog):
    robot = Robot.from_model(model)
    eager, compiled = (HierarchicalController(robot, build_levels(robot, STACK, DT), DT, solver="daqp", compile=c)
                       for c in (False, True))

    def cannot_compile(fn, **kwargs):
        def graph(*args):
            raise RuntimeError("not traceable")
        return graph

    monkeypatch.setattr(torch, "compile", cannot_compile)
    q, qd = torch.as_tensor(START), torch.zeros(3, dtype=torch.float64)
    a = torch.tensor([0.2, 0.1], dtype=torch.float64)
    with caplog.at_level("WARNING"):
        out = compiled.solve(q, qd, a)
    torch.testing.assert_close(out.qdd, eager.solve(q, qd, a).qdd, atol=0, rtol=0)
    assert not compiled.compile and "could not be compiled (RuntimeError: not traceable)" in caplog.text


def test_frame_kinematics_trace_into_one_graph(model):
    """The frame terms (axis-alignment tasks) index the prefix sums with a tensor: traceable by Dynamo."""
    robot = Robot.from_model(model)
    link = robot.link_names[-1]

    def frame(q, qd):
        state = KinematicState(robot, q, qd, *robot.transforms(q))
        f = state.frame(link)
        return f.angular_velocity, f.angular_bias_acceleration

    q, qd = torch.as_tensor(START)[None], torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64)
    expected = frame(q, qd)
    got = torch.compile(lambda q, qd: frame(q, qd), fullgraph=True, dynamic=False)(q, qd)
    for e, g in zip(expected, got):
        torch.testing.assert_close(g, e, atol=1e-12, rtol=0)


def test_level_rows_are_each_levels_task_rows_in_order(controller):
    """The controller's rows (points of all tasks evaluated at once, one numpy conversion) are the
    tasks' own rows on a plain state, inequality tasks first within a level, in task order."""
    rng = np.random.default_rng(3)
    q = torch.as_tensor(START + rng.uniform(-0.3, 0.3, (3, 3)))
    qd = torch.as_tensor(rng.uniform(-0.5, 0.5, (3, 3)))
    controller.command_task.set_command(torch.as_tensor(rng.uniform(-1, 1, (3, 2))))
    rows = controller.level_rows(controller.state(q, qd))
    plain = controller.robot.state(q, qd)
    assert len(rows) == len(controller.levels)
    for level, got in zip(controller.levels, rows):
        expected = []
        for equality in (False, True):
            mine = [t.rows(plain) for t in level if t.equality == equality]
            if mine:
                expected += [torch.cat([r.A for r in mine], 1).numpy(), torch.cat([r.b for r in mine], 1).numpy()]
            else:
                expected += [None, None]
        for a, e in zip(got, expected):
            if e is None:
                assert a is None
            else:
                np.testing.assert_allclose(a, e, atol=1e-13, rtol=0)


def test_tasks_stay_differentiable_after_solving(controller):
    """solve runs without autograd; what it caches in the tasks must not be inference tensors."""
    q, qd = torch.as_tensor(START), torch.zeros(3, dtype=torch.float64)
    controller.solve(q, qd, torch.tensor([0.3, -0.2], dtype=torch.float64))
    qd = torch.full((3,), 0.1, dtype=torch.float64)
    for make_state in (controller.state, controller.robot.state):  # prefetched points, or each task's own
        q = torch.as_tensor(START).clone().requires_grad_(True)
        state = make_state(q, qd)
        total = sum(t.rows(state).b.sum() + t.error(state).sum() for t in controller.tasks)
        total.backward()
        assert torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_non_finite_rows_are_refused_before_the_qp_levels(model):
    from nullspace_rl.tasks import Rows, Task

    class Broken(Task):
        dim = 1

        def rows(self, state):
            return Rows(torch.full((state.q.shape[0], 1, 3), float("nan"), dtype=torch.float64),
                        torch.zeros(state.q.shape[0], 1, dtype=torch.float64), False)

        def error(self, state):
            return torch.zeros(state.q.shape[0], 1, dtype=torch.float64)

    robot = Robot.from_model(model)
    c = HierarchicalController(robot, [[Broken("broken")], [Posture(START)]], DT)
    with pytest.raises(ValueError, match=r"the rows of task 'broken' \(level 0, its row 0\) are not finite at batch element 0"):
        c.solve(torch.as_tensor(START), torch.zeros(3, dtype=torch.float64))


def level0_fails(levels, batch_size):
    """``HierarchicalQP.solve_batch`` of a QP that fails at level 0 for every element (3 joints)."""
    n = len(levels)
    return HQPBatchResult(x=np.full((batch_size, 3), np.nan), has_x=np.zeros(batch_size, dtype=bool),
                          slacks=[np.full((batch_size, lv.m_ineq + lv.m_eq), np.nan) for lv in levels],
                          failed_level=np.zeros(batch_size, dtype=np.int64), status=(("x",) * n,) * batch_size,
                          iterations=np.zeros((batch_size, n), dtype=np.int64))


def test_level0_failure_brakes_within_acceleration_limits(controller, monkeypatch, caplog):
    monkeypatch.setattr(controller.qp, "solve_batch", level0_fails)
    qd = torch.tensor([3.0, -0.001, 0.0], dtype=torch.float64)
    with caplog.at_level("WARNING"):
        out = controller.solve(torch.as_tensor(START), qd, torch.zeros(2, dtype=torch.float64))
    assert [r.getMessage() for r in caplog.records] == [
        "hierarchical QP failed at level 0 (x after 0 iterations) before any level with rows solved; braking (1 so far)"]
    assert not controller.qp.log_failures  # the one warning is the controller's
    acc = controller.robot.limits.acceleration
    torch.testing.assert_close(out.qdd[0], torch.clamp(-qd / DT, -acc, acc))
    assert out.braked.item() and out.failed_level.item() == 0 and controller.brake_count == 1
    assert all(torch.isfinite(w).all() for w in out.slacks)


def test_braking_keeps_within_a_joint_limit_tasks_tighter_acceleration_limits(model, monkeypatch):
    """The stack's JointLimits task may give tighter acceleration limits than the robot's (whose are
    infinite for a model without limit numerics): the brake keeps to the tighter of the two."""
    from nullspace_rl.robot import JointLimits as LimitRecord
    from nullspace_rl.tasks import JointLimits

    robot = Robot.from_model(model)
    hw = robot.limits
    tight = LimitRecord(hw.position_lower, hw.position_upper, hw.velocity, torch.tensor([2.0, 1e9, 2.0], dtype=torch.float64))
    controller = HierarchicalController(robot, [[JointLimits(tight, DT)], [Posture(START)]], DT)
    monkeypatch.setattr(controller.qp, "solve_batch", level0_fails)
    qd = torch.tensor([1.5, -1.5, 0.05], dtype=torch.float64)
    out = controller.solve(torch.as_tensor(START), qd)
    limit = torch.minimum(tight.acceleration, hw.acceleration)
    assert limit[1] == hw.acceleration[1] < 1e9  # the robot's, where it is the tighter one
    torch.testing.assert_close(out.qdd[0], torch.clamp(-qd / DT, -limit, limit))
    assert out.qdd[0].tolist() == [-2.0, 10.0, -2.0] and out.braked.item()


def test_levels_may_be_any_iterable_of_lists(model):
    """A generator of levels: checked and kept, not used up by the checks."""
    robot = Robot.from_model(model)
    levels = build_levels(robot, STACK, DT)
    controller = HierarchicalController(robot, (level for level in levels), DT)
    assert [list(level) for level in controller.levels] == levels


def test_lower_level_failure_keeps_the_higher_levels_solution(controller, monkeypatch):
    real_solve_batch = controller.qp.solve_batch
    q, qd = torch.as_tensor(START), torch.zeros(3, dtype=torch.float64)
    top = controller.qp.solve(controller_levels(controller, q, qd)[:2])

    def fail_from_level_2(levels, batch_size):
        r = real_solve_batch(levels[:2], batch_size)
        slacks = [*r.slacks, *(np.full((1, lv.m_ineq + lv.m_eq), np.nan) for lv in levels[2:])]
        return HQPBatchResult(x=r.x, has_x=r.has_x, slacks=slacks, failed_level=np.full(1, 2),
                              status=(("solved", "solved", "PIQP_NUMERICS", "skipped"),),
                              iterations=np.array([[1, 1, 0, 0]]))

    monkeypatch.setattr(controller.qp, "solve_batch", fail_from_level_2)
    out = controller.solve(q, qd, torch.tensor([5.0, 5.0], dtype=torch.float64))
    np.testing.assert_allclose(out.qdd[0].numpy(), top.x, atol=1e-9)
    assert out.failed_level.item() == 2 and not out.braked.item() and controller.partial_failure_count == 1
    assert all(torch.isfinite(w).all() for w in out.slacks)


def test_one_failed_element_of_a_batch_brakes_alone(controller, monkeypatch, caplog):
    """Element 1's top level fails: it brakes, the other elements get what they get without the failure."""
    rng = np.random.default_rng(3)
    q = torch.as_tensor(START + rng.uniform(-0.2, 0.2, (3, 3)))
    qd = torch.as_tensor(rng.uniform(-0.5, 0.5, (3, 3)))
    a = torch.as_tensor(rng.uniform(-1, 1, (3, 2)))
    controller.qp.shortcut = False  # level 0 goes to the backend, which can then fail
    reference = copy.deepcopy(controller)
    fail_problem(monkeypatch, controller.qp, element=1, level=0)
    with caplog.at_level("WARNING"):
        out = controller.solve(q, qd, a)
    expected = reference.solve(q, qd, a)
    assert out.braked.tolist() == [False, True, False] and out.failed_level.tolist() == [-1, 0, -1]
    acc = controller.robot.limits.acceleration
    torch.testing.assert_close(out.qdd[1], torch.clamp(-qd[1] / DT, -acc, acc))
    for i in (0, 2):
        torch.testing.assert_close(out.qdd[i], expected.qdd[i], atol=0, rtol=0)
    assert controller.brake_count == 1 and controller.solve_count == 3 and len(caplog.records) == 1
    assert all(torch.isfinite(w).all() for w in out.slacks)


def controller_levels(controller, q, qd):
    from nullspace_rl.hqp import Level

    controller.command_task.set_command(torch.zeros(2, dtype=torch.float64))
    rows = controller.level_rows(controller.robot.state(q, qd))
    return [Level(*(None if a is None else a[0] for a in r)) for r in rows]


def test_command_errors(controller):
    q, qd = torch.as_tensor(START), torch.zeros(3, dtype=torch.float64)
    with pytest.raises(ValueError, match="rl_command"):
        controller.solve(q, qd)
    with pytest.raises(ValueError, match="finite|NaN"):
        controller.solve(q, qd, torch.tensor([float("nan"), 0.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="shape"):
        controller.solve(q, qd, torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="q"):
        controller.solve(torch.tensor([float("nan"), 0.0, 0.0], dtype=torch.float64), qd, torch.zeros(2, dtype=torch.float64))
    empty = torch.zeros(0, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"q holds no state \(shape \(0, 3\)\): the controller solves a batch of one"):
        controller.solve(empty, empty, torch.zeros(0, 2, dtype=torch.float64))


def test_controller_config_errors(model):
    robot = Robot.from_model(model)
    plane = PlaneConstraint(robot.site("ee"), [0, 1, 0], -0.6)
    with pytest.raises(ControllerConfigError, match="at least one"):
        HierarchicalController(robot, [], DT)
    with pytest.raises(ControllerConfigError, match="unique"):
        HierarchicalController(robot, [[plane], [plane]], DT)
    for dt in (0.0, -0.01, float("inf"), float("nan"), True, "0.01", torch.tensor([0.01, 0.02])):
        with pytest.raises(ControllerConfigError, match="dt must be a finite positive number"):
            HierarchicalController(robot, [[plane]], dt)
    # A task that does not fit the robot is refused at construction, with its level and name.
    with pytest.raises(ControllerConfigError, match="level 1, task 'posture': nominal_q has 2 joints"):
        HierarchicalController(robot, [[plane], [Posture([0.0, 0.0])]], DT)
    from nullspace_rl.robot import PointRef

    elsewhere = PlaneConstraint(PointRef("no_such_link", torch.zeros(3, dtype=torch.float64)), [0, 1, 0], 0.0, name="far")
    with pytest.raises(ControllerConfigError, match="level 0, task 'far':.*no_such_link"):
        HierarchicalController(robot, [[elsewhere]], DT)
    lost = AccelerationCommand(PointRef("no_such_link", torch.zeros(3, dtype=torch.float64)), [[1, 0, 0]], name="rl")
    with pytest.raises(ControllerConfigError, match="level 1, task 'rl':.*no_such_link"):
        HierarchicalController(robot, [[plane], [lost]], DT)  # the command task too, before any command
    with pytest.raises(ControllerConfigError, match="level 0: a level is a list of tasks, got PlaneConstraint"):
        HierarchicalController(robot, [plane], DT)
    # The stack is fixed once checked: the command task and the unique names stay true.
    fixed = HierarchicalController(robot, [[plane]], DT)
    with pytest.raises(TypeError):
        fixed.levels[0] = [plane, plane]
    with pytest.raises(AttributeError):
        fixed.levels = [[plane], [plane]]
    a1 = AccelerationCommand(robot.site("ee"), [[1, 0, 0]], name="a1")
    a2 = AccelerationCommand(robot.site("ee"), [[0, 1, 0]], name="a2")
    with pytest.raises(ControllerConfigError, match="AccelerationCommand"):
        HierarchicalController(robot, [[a1], [a2]], DT)


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"type": "wall"}, r"levels\[0\]\[0\]\.type: unknown task type 'wall'"),
        ({"type": "plane", "points": "ee", "normal": [0, 1], "offset": 0.0}, r"levels\[0\]\[0\].*normal"),
        ({"type": "plane", "points": "ee", "normal": [0, 0, 0], "offset": 0.0}, r"normal"),
        ({"type": "plane", "points": "nowhere", "normal": [0, 1, 0], "offset": 0.0}, r"levels\[0\]\[0\]\.points.*nowhere"),
        ({"type": "plane", "points": "ee", "normal": [0, 1, 0], "offset": 0.0, "colour": 1}, r"unknown keys \['colour'\]"),
        ({"type": "plane", "points": "ee", "normal": [0, 1, 0], "offset": 0.0, "kp": -1.0}, r"kp"),
        ({"type": "self_collision", "point": "ee", "capsules": [{"link": "link9", "start": [0, 0, 0], "end": [1, 0, 0],
                                                                 "radius": 0.1, "spacing": 0.1}]}, r"capsules\[0\]\.link"),
        ({"type": "self_collision", "capsules": [{"link": "link1", "start": [0, 0, 0], "end": [1, 0, 0],
                                                  "radius": 0.1, "spacing": 0.1}]}, r"levels\[0\]\[0\]\.point: give"),
        ({"type": "self_collision", "point": "ee", "capsules": [{"link": "link1", "start": [0, 0, 0], "end": [1, 0, 0],
                                                                 "radius": -0.1, "spacing": 0.1}]}, r"capsules\[0\]: .*radius"),
        ({"type": "self_collision", "point": "ee", "capsules": ["link1"]}, r"capsules\[0\]: a capsule is a mapping"),
        ({"type": "plane", "points": {"link": "link3", "offset": None}, "normal": [0, 1, 0], "offset": 0.0},
         r"levels\[0\]\[0\]\.points\.offset: expected 3 finite numbers"),
        ({"type": "posture", "nominal_q": [0.0, 0.0]}, r"levels\[0\]\[0\]\.nominal_q: expected 3 joint positions"),
        ({"type": "posture", "nominal_q": np.zeros(5)}, r"levels\[0\]\[0\]\.nominal_q: expected 3 joint positions .*, got 5"),
        ({"type": "posture", "nominal_q": torch.zeros(2)}, r"levels\[0\]\[0\]\.nominal_q: expected 3 joint positions .*, got 2"),
        ({"type": "axis_alignment", "link": "nolink", "local_axis": [1, 0, 0], "target_axis": [1, 0, 0]},
         r"levels\[0\]\[0\]\.link: no link 'nolink'"),
    ],
)
def test_stack_spec_errors_name_the_entry(model, spec, match):
    robot = Robot.from_model(model)
    with pytest.raises(StackSpecError, match=match):
        build_levels(robot, [[spec]], DT)


def test_build_task_accepts_link_points(model):
    robot = Robot.from_model(model)
    task = build_task(robot, {"type": "plane", "points": [{"link": "link3", "offset": [0.2, 0, 0]}, "ee"],
                              "normal": [0, 1, 0], "offset": -0.6}, DT)
    state = robot.state(torch.as_tensor(START), torch.zeros(3, dtype=torch.float64))
    e = task.error(state)[0]
    assert e.shape == (2,) and torch.allclose(e[0], e[1])


def at_start(model, dt=DT):
    """MuJoCo data at rest in the start pose, the robot and its Table I controller (period ``dt``)."""
    data = mujoco.MjData(model)
    robot = Robot.from_model(model)
    controller = HierarchicalController(robot, build_levels(robot, STACK, dt), dt)
    data.qpos[robot.qpos_indices] = START
    mujoco.mj_forward(model, data)
    return data, robot, controller


def test_closed_loop_random_commands_never_violate_a_constraint(model):
    """1500 control steps (15 s) of random end-effector commands, held 0.1 s each, at 100 Hz."""
    data, robot, controller = at_start(model)
    commands = np.random.default_rng(7).uniform(-2.0, 2.0, size=(200, 2))
    ee = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")
    extremes = {"x": [np.inf, -np.inf], "y": [np.inf, -np.inf]}

    def command(step):
        x, y = data.site_xpos[ee][:2]  # the simulator's own end-effector position
        extremes["x"] = [min(extremes["x"][0], x), max(extremes["x"][1], x)]
        extremes["y"] = [min(extremes["y"][0], y), max(extremes["y"][1], y)]
        return commands[step // 10]

    log = run_closed_loop(model, data, controller, 1500, DT, command=command)
    assert log.steps == 1500 and log.brakes == 0
    above_rl = [t.name for level in controller.levels[:2] for t in level]
    assert set(above_rl) <= set(log.max_error)
    worst = {name: log.max_error[name] for name in above_rl}
    assert max(worst.values()) <= 0.02, worst
    # The workspace planes, read from MuJoCo's site position rather than our kinematics.
    assert -0.62 <= extremes["x"][0] and extremes["x"][1] <= 0.62, extremes
    assert -0.62 <= extremes["y"][0] and extremes["y"][1] <= 0.62, extremes
    q = data.qpos[robot.qpos_indices]
    assert np.all(np.abs(q) <= 2.0 + 0.02)


def test_closed_loop_measures_the_state_its_last_command_led_to(model):
    """One step: the log's largest errors are those of the start state and of the state after it."""
    data, robot, controller = at_start(model)

    def errors():
        state = controller.state(torch.from_numpy(data.qpos[robot.qpos_indices].copy()),
                                 torch.from_numpy(data.qvel[robot.qvel_indices].copy()))
        return {t.name: float(t.state_error(state).max()) for t in controller.tasks
                if not t.equality and t.state_error(state).numel()}

    before = errors()
    log = run_closed_loop(model, data, controller, 1, DT, command=lambda k: np.array([2.0, 2.0]))
    after = errors()
    assert any(after[n] != before[n] for n in before)  # the arm moved
    assert log.max_error == {n: max(before[n], after[n]) for n in before}


def test_closed_loop_stops_at_unstable_physics(model, caplog):
    """A state MuJoCo resets as unstable (a huge joint position) stops the run at that step, said in the
    log and its warning; the errors recorded are the finite ones measured before."""
    data, robot, controller = at_start(model)
    data.qpos[robot.qpos_indices[0]] = 1e12
    with caplog.at_level(logging.WARNING, logger="nullspace_rl.control.closed_loop"):
        log = run_closed_loop(model, data, controller, 50, DT, command=lambda k: np.zeros(2))
    assert log.steps == 1 and log.physics_error.startswith("MuJoCo reset the unstable simulation (mjWARN_BADQPOS")
    assert all(np.isfinite(v) for v in log.max_error.values())
    assert any("closed loop stopped" in r.getMessage() for r in caplog.records)


def test_closed_loop_stops_at_a_joint_state_that_is_not_finite(model):
    data, robot, controller = at_start(model)
    data.qvel[robot.qvel_indices[1]] = np.nan
    log = run_closed_loop(model, data, controller, 5, DT, command=lambda k: np.zeros(2))
    assert log.steps == 0 and log.physics_error == "the joint state is not finite after 0 control steps"
    assert log.max_error and all(v == -np.inf for v in log.max_error.values())


def test_velocity_actuators_refuses_other_actuator_kinds():
    from types import SimpleNamespace

    from nullspace_rl.control import velocity_actuators

    xml = ('<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1"/></body></worldbody>'
           '<actuator>{}</actuator></mujoco>')
    robot = SimpleNamespace(joint_names=["j"])
    assert velocity_actuators(mujoco.MjModel.from_xml_string(xml.format('<velocity joint="j" kv="10"/>')),
                              robot).tolist() == [0]
    for actuator in ('<position joint="j" kp="10"/>', '<position joint="j" kp="10" kv="1"/>', '<motor joint="j"/>'):
        with pytest.raises(ValueError, match="'j' is not a velocity actuator"):
            velocity_actuators(mujoco.MjModel.from_xml_string(xml.format(actuator)), robot)
    with pytest.raises(ValueError, match="'j' needs exactly one actuator, found 0"):
        velocity_actuators(mujoco.MjModel.from_xml_string(xml.format("")), robot)
    # With gear g it drives the joint to ctrl / g: the commanded velocity would not be tracked.
    with pytest.raises(ValueError, match="joint 'j' has gear 2"):
        velocity_actuators(mujoco.MjModel.from_xml_string(xml.format('<velocity joint="j" kv="10" gear="2"/>')), robot)


def test_closed_loop_refuses_a_period_other_than_the_controllers(model):
    """The velocity rows bound q̇ + q̈·dt for the controller's dt; integrating q̈ over another period
    would break them, so the loop refuses it by name."""
    data, _, controller = at_start(model)
    with pytest.raises(ValueError, match=rf"control_dt={2 * DT} differs from the controller's dt={DT}"):
        run_closed_loop(model, data, controller, 1, 2 * DT)


def test_rows_that_are_not_finite_are_refused_naming_the_task_and_the_state(controller):
    """A joint velocity so large that the rows overflow: the error names the first task whose rows
    overflow, its level, the batch element and its state."""
    q = torch.as_tensor(np.stack([START, START]))
    qd = torch.zeros(2, 3, dtype=torch.float64)
    qd[1, 0] = 1e160  # its square (the curved constraints' J̇q̇) overflows
    first = next(t for level in controller.levels for t in level
                 if not torch.isfinite(t.rows(controller.state(q[1:], qd[1:])).b).all())
    level = next(p for p, tasks in enumerate(controller.levels) if first in tasks)
    with pytest.raises(ValueError, match=rf"the rows of task '{first.name}' \(level {level}, its row \d+\) are not "
                                         r"finite at batch element 1, q = \[0.3, -0.8, -1.3\], q̇ = \[1e\+160, 0.0, 0.0\]"):
        controller.solve(q, qd, torch.zeros(2, 2, dtype=torch.float64))
