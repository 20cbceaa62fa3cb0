"""Geometric and motion tasks: J_e, ė, J̇_e q̇ against finite differences; errors against geometry."""

from __future__ import annotations

import gc
import math
import weakref

import pytest
import torch
from test_tasks_harness import ROBOTS, check_task_kinematics, ee_position, get_robot, random_state

from nullspace_rl.robot import load_robot
from nullspace_rl.robot.kinematics import KinematicState
from nullspace_rl.robot.types import PointRef
from nullspace_rl.tasks import (
    AccelerationCommand,
    AxisAlignment,
    BoxConstraint,
    CylinderConstraint,
    JointLimits,
    LinkSphere,
    PlaneConstraint,
    PointTarget,
    Posture,
    Quantity,
    SelfCollisionConstraint,
    SphereConstraint,
    TaskConfigError,
    TaskStack,
    spheres_along,
)

F64 = torch.float64
per_robot = pytest.mark.parametrize("robot_name", ROBOTS)


def _unit(g: torch.Generator) -> torch.Tensor:
    v = torch.randn(3, generator=g, dtype=F64)
    return v / v.norm()


def _perpendicular(a: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    v = torch.randn(3, generator=g, dtype=F64)
    v = v - (v @ a) * a
    return v / v.norm()


def _second_point(robot) -> PointRef:
    """Another point on the end effector's link, 5 cm away from the ``ee`` site."""
    ee = robot.site("ee")
    return PointRef(ee.link, ee.offset + torch.tensor([0.05, -0.03, 0.02], dtype=F64))


def _setup(robot_name: str, batch: int = 4, seed: int = 0):
    robot = get_robot(robot_name)
    q, qd = random_state(robot, batch, seed)
    return robot, q, qd, ee_position(robot, q)


@per_robot
def test_plane(robot_name):
    robot, q, qd, p = _setup(robot_name)
    g = torch.Generator().manual_seed(1)
    n = _unit(g)
    task = PlaneConstraint([robot.site("ee"), _second_point(robot)], 2.0 * n, 0.1, kp=3.0, kd=5.0)
    check_task_kinematics(task, robot, q, qd)
    e = task.error(robot.state(q, qd))
    assert e.shape == (4, 2)
    torch.testing.assert_close(e[:, 0], 0.1 - p @ n)


@per_robot
def test_box(robot_name):
    robot, q, qd, p = _setup(robot_name)
    lower, upper = torch.tensor([-0.2, -0.3, 0.1], dtype=F64), torch.tensor([0.4, 0.3, 0.9], dtype=F64)
    task = BoxConstraint([robot.site("ee"), _second_point(robot)], lower, upper, kp=2.0, kd=3.0)
    check_task_kinematics(task, robot, q, qd)
    e = task.error(robot.state(q, qd))
    assert e.shape == (4, 12) and len(task.row_labels) == 12
    torch.testing.assert_close(e[:, :6], torch.cat([lower - p, p - upper], dim=-1))
    assert task.row_labels[0].endswith("lower x") and task.row_labels[5].endswith("upper z")


@per_robot
def test_sphere(robot_name):
    robot, q, qd, p = _setup(robot_name)
    g = torch.Generator().manual_seed(2)
    for i in range(q.shape[0]):
        centers = torch.stack([p[i] + 0.2 * _unit(g), p[i] + 0.15 * _unit(g)])
        task = SphereConstraint(robot.site("ee"), centers, [0.1, 0.3], kp=2.0, kd=4.0)
        check_task_kinematics(task, robot, q[i : i + 1], qd[i : i + 1])
        e = task.error(robot.state(q[i : i + 1], qd[i : i + 1]))
        torch.testing.assert_close(e, torch.tensor([[0.1 - 0.2, 0.3 - 0.15]], dtype=F64))


@per_robot
def test_infinite_cylinder(robot_name):
    robot, q, qd, p = _setup(robot_name)
    g = torch.Generator().manual_seed(3)
    for i in range(q.shape[0]):
        axis = _unit(g)
        center = p[i] - 0.15 * _perpendicular(axis, g) + 0.3 * axis
        task = CylinderConstraint(robot.site("ee"), center, 3.0 * axis, radius=0.1, kp=2.0, kd=4.0)
        check_task_kinematics(task, robot, q[i : i + 1], qd[i : i + 1])
        e = task.error(robot.state(q[i : i + 1], qd[i : i + 1]))
        torch.testing.assert_close(e, torch.tensor([[0.1 - 0.15]], dtype=F64))


# (region, radial distance ρ, axial coordinate z, expected e) for a cylinder r = 0.2, h = 0.5.
FINITE_CASES = [
    ("SIDE", 0.3, 0.25, 0.2 - 0.3),
    ("TOP", 0.1, 0.6, 0.5 - 0.6),
    ("BOTTOM", 0.1, -0.08, -0.08),
    ("TOP_RIM", 0.26, 0.58, -math.hypot(0.06, 0.08)),
    ("BOTTOM_RIM", 0.29, -0.12, -math.hypot(0.09, 0.12)),
    ("INSIDE", 0.05, 0.2, 0.15),  # nearest face: side wall
    ("INSIDE", 0.02, 0.1, 0.1),  # nearest face: bottom cap
    ("INSIDE", 0.03, 0.42, 0.08),  # nearest face: top cap
]


@per_robot
@pytest.mark.parametrize("region,rho,z,expected", FINITE_CASES)
def test_finite_cylinder_region(robot_name, region, rho, z, expected):
    robot, q, qd, p = _setup(robot_name, batch=3, seed=4)
    g = torch.Generator().manual_seed(5)
    for i in range(q.shape[0]):
        axis = _unit(g)
        center = p[i] - z * axis - rho * _perpendicular(axis, g)  # so that p − c = z a + ρ u
        task = CylinderConstraint(robot.site("ee"), center, axis, radius=0.2, height=0.5, kp=2.0, kd=4.0)
        qi, qdi = q[i : i + 1], qd[i : i + 1]
        state = robot.state(qi, qdi)
        assert task.region(state).item() == getattr(CylinderConstraint, region)
        torch.testing.assert_close(task.error(state), torch.tensor([[expected]], dtype=F64))
        check_task_kinematics(task, robot, qi, qdi)


def test_finite_cylinder_in_point_space():
    """Geometry alone: e is minus the signed distance, 1-Lipschitz along a path through all regions,
    and J, J̇q̇ match finite differences for many points in every region."""
    space = get_robot("point_space")
    axis = torch.tensor([0.3, -0.2, 0.9], dtype=F64)
    axis = axis / axis.norm()
    center = torch.tensor([0.1, 0.2, -0.1], dtype=F64)
    task = CylinderConstraint(space.site("ee"), center, axis, radius=0.2, height=0.5, kp=2.0, kd=4.0)
    u = torch.linalg.cross(axis, torch.tensor([1.0, 0, 0], dtype=F64))
    u = u / u.norm()
    # A path in the (ρ, z) half-plane looping around the solid's section, then through it.
    ts = torch.linspace(0, 1, 4001, dtype=F64)
    rho = 0.2 + 0.15 * torch.cos(2 * math.pi * ts) + 0.05
    z = 0.25 + 0.45 * torch.sin(2 * math.pi * ts)
    p = center + z[:, None] * axis + rho[:, None] * u
    state = space.state(p, torch.zeros_like(p))
    e = task.error(state)[:, 0]
    assert set(task.region(state).flatten().tolist()) == set(range(6))
    step = (p[1:] - p[:-1]).norm(dim=-1)
    assert ((e[1:] - e[:-1]).abs() <= step + 1e-12).all()
    # Random points and velocities, keeping those ≥ 1 cm away from every region boundary.
    g = torch.Generator().manual_seed(8)
    q = center + 0.5 * torch.randn(400, 3, generator=g, dtype=F64)
    qd = torch.randn(400, 3, generator=g, dtype=F64)
    w = q - center
    zq = w @ axis
    rq = (w - zq[:, None] * axis).norm(dim=-1)
    inside_gaps = torch.stack([0.2 - rq, zq, 0.5 - zq], -1).sort(dim=-1).values
    far = ((rq - 0.2).abs() > 0.01) & (zq.abs() > 0.01) & ((zq - 0.5).abs() > 0.01)
    far &= (inside_gaps[:, 1] - inside_gaps[:, 0] > 0.01) | (inside_gaps[:, 0] < 0)
    regions = task.region(space.state(q[far], qd[far]))[:, 0]
    assert set(regions.tolist()) == set(range(6))
    check_task_kinematics(task, space, q[far], qd[far])


def _body_spheres(robot_name: str, robot):
    """Spheres on links other than the end effector's (kept away from it at the tested states)."""
    links = [link for link in robot.link_names if link != robot.site("ee").link]
    return spheres_along(links[1], [0, 0, 0], [0.1, 0.05, 0], radius=0.05, spacing=0.04)


@per_robot
def test_self_collision(robot_name):
    robot, q, qd, _ = _setup(robot_name, batch=6, seed=6)
    spheres = _body_spheres(robot_name, robot)
    assert len(spheres) >= 3
    task = SelfCollisionConstraint(robot.site("ee"), spheres, kp=2.0, kd=4.0)
    # Exact error: radius minus the distance between the two moving points.
    ee = robot.site("ee")
    links = [ee.link] + [s.link for s in spheres]
    offsets = torch.stack([ee.offset] + [s.center for s in spheres])
    pos = robot.state(q, qd).points(links, offsets).position
    dist = (pos[:, :1] - pos[:, 1:]).norm(dim=-1)
    torch.testing.assert_close(task.error(robot.state(q, qd)), 0.05 - dist)
    # the position-only error is the rows' own e
    torch.testing.assert_close(task.error(robot.state(q, qd)), task.kinematics(robot.state(q, qd)).error, atol=1e-14, rtol=0)
    keep = dist.min(dim=1).values > 0.03  # away from the singular point p = c
    assert keep.sum() >= 3
    check_task_kinematics(task, robot, q[keep], qd[keep])


def test_spheres_along():
    spheres = spheres_along("arm", [0, 0, 0], [0.3, 0, 0], radius=0.05, spacing=0.04)
    centers = torch.stack([s.center for s in spheres])
    assert len(spheres) == 9  # ceil(0.3 / 0.04) + 1
    torch.testing.assert_close(centers[0], torch.zeros(3, dtype=F64))
    torch.testing.assert_close(centers[-1], torch.tensor([0.3, 0, 0], dtype=F64))
    assert (centers[1:] - centers[:-1]).norm(dim=-1).max() <= 0.04 + 1e-12
    assert all(s.link == "arm" and s.radius == 0.05 for s in spheres)
    assert len(spheres_along("arm", [0, 0, 0], [0, 0, 0], 0.05, 0.04)) == 1


@per_robot
def test_point_target(robot_name):
    robot, q, qd, p = _setup(robot_name)
    goal = torch.tensor([-0.2, -0.5, 0.3], dtype=F64)
    task = PointTarget(robot.site("ee"), goal, kp=2.0, kd=3.0)
    check_task_kinematics(task, robot, q, qd)
    torch.testing.assert_close(task.error(robot.state(q, qd)), p - goal)
    # Two points, each with its own goal, only along y and z.
    axes = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    goals = torch.tensor([[0.0, -0.39, 0.78], [0.0, -0.25, 0.58]], dtype=F64)
    task2 = PointTarget([robot.site("ee"), _second_point(robot)], goals, axes=axes)
    assert task2.dim == 4 and task2.equality
    check_task_kinematics(task2, robot, q, qd)
    torch.testing.assert_close(task2.error(robot.state(q, qd))[:, :2], p[:, 1:] - goals[0, 1:])


@per_robot
def test_axis_alignment(robot_name):
    robot, q, qd, _ = _setup(robot_name)
    link = robot.site("ee").link
    task = AxisAlignment(link, [1.0, 0.2, -0.1], [0.0, 0.0, 2.0], kp=2.0, kd=3.0)
    check_task_kinematics(task, robot, q, qd)
    rot = robot.state(q, qd).frame(link).rotation
    u = torch.tensor([1.0, 0.2, -0.1], dtype=F64)
    torch.testing.assert_close(task.error(robot.state(q, qd)), rot @ (u / u.norm()) - torch.tensor([0, 0, 1.0], dtype=F64))


@per_robot
def test_posture(robot_name):
    robot, q, qd, _ = _setup(robot_name)
    nominal = torch.linspace(-0.5, 0.5, robot.dof, dtype=F64)
    task = Posture(nominal, kp=2.0, kd=3.0)
    check_task_kinematics(task, robot, q, qd)
    rows = task.rows(robot.state(q, qd))
    torch.testing.assert_close(rows.A, torch.eye(robot.dof, dtype=F64).expand(4, -1, -1))
    torch.testing.assert_close(rows.b, -2.0 * (q - nominal) - 3.0 * qd)


class _NamesOnlyState:
    """A state offering only ``points(links, offsets)``, ``q`` and ``q̇`` (as a duck-typed state would)."""

    def __init__(self, state):
        self.q, self.qd, self._state = state.q, state.qd, state

    def points(self, links, offsets):
        return self._state.points(links, offsets)

    def frame(self, link):
        return self._state.frame(link)


def _all_tasks(robot):
    ee, other = robot.site("ee"), _second_point(robot)
    pts = [ee, other]
    spheres = _body_spheres("", robot)
    command = AccelerationCommand(ee, [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return [
        JointLimits(robot.limits, 0.01),
        PlaneConstraint(pts, [0.2, 0.1, 1.0], 0.05),
        BoxConstraint(pts, [-1.0, -1.0, -0.5], [1.0, 1.0, 1.5]),
        SphereConstraint(pts, [[0.3, 0.1, 0.3], [0.5, 0.0, 0.5]], [0.1, 0.05]),
        CylinderConstraint(pts, [0.3, 0.2, 0.0], [0.0, 0.0, 1.0], 0.1),
        CylinderConstraint(pts, [0.1, 0.0, 0.2], [0.0, 0.3, 1.0], 0.1, height=0.4),
        SelfCollisionConstraint(ee, spheres),
        PointTarget(pts, [0.4, 0.0, 0.4]),
        command,
        Posture(torch.zeros(robot.dof, dtype=F64)),
        AxisAlignment(ee.link, [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]),
    ], command


@per_robot
def test_rows_do_not_depend_on_how_the_points_are_evaluated(robot_name, monkeypatch):
    """Rows and errors from a state that only resolves names, from a KinematicState, and from one whose
    points were all prefetched in one call, agree; after the prefetch no task evaluates points again."""
    robot, q, qd, _ = _setup(robot_name, batch=5, seed=21)
    tasks, command = _all_tasks(robot)
    command.set_command(torch.randn(5, 2, generator=torch.Generator().manual_seed(22), dtype=F64))
    names_only = _NamesOnlyState(robot.state(q, qd))
    plain = robot.state(q, qd)
    prefetched = robot.state(q, qd)
    sets = [ps for t in tasks for ps in t.point_sets(robot)]
    assert len(sets) == 8  # every task on points says which
    prefetched.prefetch(robot.point_union(sets))
    calls = []
    original = KinematicState._points
    monkeypatch.setattr(KinematicState, "_points", lambda self, ps: calls.append(ps) or original(self, ps))
    for task in tasks:
        ref_rows, ref_error = task.rows(names_only), task.error(names_only)
        for state in (plain, prefetched):
            rows = task.rows(state)
            assert rows.equality == ref_rows.equality
            torch.testing.assert_close(rows.A, ref_rows.A, atol=1e-14, rtol=0)
            torch.testing.assert_close(rows.b, ref_rows.b, atol=1e-13, rtol=0)
            torch.testing.assert_close(task.error(state), ref_error, atol=1e-14, rtol=0)
    plain_calls = [ps for ps in calls if ps.robot is robot]
    calls.clear()
    for task in tasks:
        task.rows(prefetched), task.error(prefetched)
    assert not calls and plain_calls


def test_quantity_packs_and_unpacks_its_four_parts():
    g = torch.Generator().manual_seed(23)
    value, rate, bias = (torch.randn(2, 3, 4, generator=g, dtype=F64) for _ in range(3))
    jac = torch.randn(2, 3, 4, 5, generator=g, dtype=F64)
    x = Quantity(value, rate, jac, bias)
    assert x.data.shape == (2, 3, 4, 8)
    for got, want in zip(x, (value, rate, jac, bias)):
        torch.testing.assert_close(got, want, atol=0, rtol=0)
    m = torch.randn(2, 4, generator=g, dtype=F64)
    y = x.linear(m, 0.5)
    torch.testing.assert_close(y.value, value @ m.T + 0.5, atol=1e-14, rtol=0)
    torch.testing.assert_close(y.jacobian, torch.einsum("ij,bkjn->bkin", m, jac), atol=1e-14, rtol=0)
    torch.testing.assert_close(y.bias, bias @ m.T, atol=1e-14, rtol=0)
    torch.testing.assert_close(x.take(torch.tensor([2, 0])).rate, rate[:, [2, 0]], atol=0, rtol=0)


@per_robot
def test_task_stack_rows_are_the_tasks_rows_concatenated(robot_name):
    """Runs of linear point tasks (planes and boxes on the same points, one and two points) are
    evaluated together; the stacked rows are still each task's own rows, in order."""
    robot, q, qd, _ = _setup(robot_name, batch=3, seed=24)
    from nullspace_rl.tasks import TaskStack

    ee, other = robot.site("ee"), _second_point(robot)
    tasks, command = _all_tasks(robot)
    command.set_command(torch.zeros(3, 2, dtype=F64))
    planes = [PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1 * i, kp=1.0 + i, kd=2.0 + i, name=f"p{i}") for i in range(3)]
    pair = [ee, other]
    linear_pair = [
        PlaneConstraint(pair, [1.0, 0.0, 0.0], -0.5),
        BoxConstraint(pair, [-1.0, -1.0, -0.5], [1.0, 1.0, 1.5], kp=3.0, kd=4.0),
        PlaneConstraint(pair, [0.0, 1.0, 0.0], -0.4, kp=16.0, kd=9.0),
    ]
    cylinders = [
        CylinderConstraint(ee, [0.3 + 0.1 * i, 0.2, 0.0], [0.1 * i, 0.0, 1.0], 0.1, kp=1.0 + i, kd=2.0 * i + 1, name=f"c{i}")
        for i in range(3)
    ]
    stacked_tasks = planes + tasks[:2] + linear_pair + tasks[2:] + cylinders + planes[:1]
    stack = TaskStack(stacked_tasks)
    state = robot.state(q, qd)
    A, b, counts = stack.rows(state)
    assert counts == [t.dim for t in stacked_tasks]
    ref = [t.rows(robot.state(q, qd)) for t in stacked_tasks]
    torch.testing.assert_close(A, torch.cat([r.A for r in ref], 1), atol=1e-14, rtol=0)
    torch.testing.assert_close(b, torch.cat([r.b for r in ref], 1), atol=1e-13, rtol=0)
    errors, error_counts = stack.state_errors(state)
    ref_errors = [t.state_error(robot.state(q, qd)) for t in stacked_tasks]
    assert error_counts == [e.shape[1] for e in ref_errors]
    torch.testing.assert_close(errors, torch.cat(ref_errors, 1), atol=1e-14, rtol=0)
    kinds = [(type(run).__name__, len(run.counts)) for run in stack._plan[1] if hasattr(run, "counts")]
    assert ("_LinearRun", 3) in kinds and ("_DistanceRun", 3) in kinds  # the planes, the cylinders
    assert ("_DistanceRun", 2) in kinds  # a sphere and an infinite cylinder on two points
    # a parameter changed between steps is picked up
    planes[1].offset = 0.7
    linear_pair[1].upper = torch.tensor([2.0, 2.0, 2.0], dtype=F64)
    cylinders[2].center = torch.tensor([0.0, 0.5, 0.0], dtype=F64)
    A2, b2, _ = stack.rows(robot.state(q, qd))
    ref2 = torch.cat([t.rows(robot.state(q, qd)).b for t in stacked_tasks], 1)
    torch.testing.assert_close(b2, ref2, atol=1e-13, rtol=0)
    assert not torch.allclose(b2, b)
    errors2, _ = stack.state_errors(robot.state(q, qd))
    torch.testing.assert_close(errors2, torch.cat([t.state_error(robot.state(q, qd)) for t in stacked_tasks], 1), atol=1e-14, rtol=0)
    assert not torch.allclose(errors2, errors)


@per_robot
def test_replaced_parameters_are_used_on_the_next_call(robot_name):
    """Tasks keep per-robot layouts and constants between calls; parameters assigned anew still count."""
    robot, q, qd, _ = _setup(robot_name, batch=2, seed=25)
    ee, other = robot.site("ee"), _second_point(robot)
    plane = PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1)
    posture = Posture(torch.zeros(robot.dof, dtype=F64))
    sphere = SphereConstraint(ee, [0.3, 0.1, 0.3], 0.1)
    before = [t.rows(robot.state(q, qd)).b for t in (plane, posture, sphere)]
    plane.points.offsets = other.offset[None].clone()
    posture.nominal_q = torch.full((robot.dof,), 0.2, dtype=F64)
    sphere.centers = torch.tensor([[0.0, 0.2, 0.4]], dtype=F64)
    fresh = [
        PlaneConstraint(other, [0.0, 0.0, 1.0], 0.1),
        Posture(torch.full((robot.dof,), 0.2, dtype=F64)),
        SphereConstraint(ee, [0.0, 0.2, 0.4], 0.1),
    ]
    for task, ref, old in zip((plane, posture, sphere), fresh, before):
        b = task.rows(robot.state(q, qd)).b
        torch.testing.assert_close(b, ref.rows(robot.state(q, qd)).b, atol=0, rtol=0)
        assert not torch.allclose(b, old)


@per_robot
def test_replaced_sphere_tables_are_rebuilt(robot_name):
    """Assigning spheres, centres, radii or point offsets of another count or value: the rows (and
    their number, ``dim``) are those of a task built with the new parameters, alone and in a stack."""
    robot, q, qd, _ = _setup(robot_name, batch=2, seed=26)
    ee, other = robot.site("ee"), _second_point(robot)
    link = robot.link_names[1]
    spheres = [(link, [0.0, 0.0, 0.0], 0.05)]
    obstacle = SphereConstraint(ee, [0.3, 0.1, 0.3], 0.1)
    own = SelfCollisionConstraint(ee, spheres)
    obstacle.centers = torch.tensor([[0.0, 0.2, 0.4], [0.2, 0.0, 0.1]], dtype=F64)
    obstacle.radii = torch.tensor([0.1, 0.2], dtype=F64)
    own.spheres = [LinkSphere(link, torch.zeros(3, dtype=F64), 0.05), LinkSphere(link, torch.tensor([0.1, 0.0, 0.0], dtype=F64), 0.02)]
    own.points.offsets = other.offset[None].clone()
    own.radii = torch.tensor([0.06, 0.03], dtype=F64)
    fresh = [SphereConstraint(ee, [[0.0, 0.2, 0.4], [0.2, 0.0, 0.1]], [0.1, 0.2]),
             SelfCollisionConstraint(PointRef(ee.link, other.offset), [(link, [0.0, 0.0, 0.0], 0.06), (link, [0.1, 0.0, 0.0], 0.03)])]
    state = robot.state(q, qd)
    for task, ref in zip((obstacle, own), fresh):
        assert task.dim == ref.dim == 2
        for a, b in ((task.rows(state).A, ref.rows(state).A), (task.rows(state).b, ref.rows(state).b),
                     (task.state_error(state), ref.state_error(state))):
            torch.testing.assert_close(a, b, atol=1e-14, rtol=0)
    A, b, counts = TaskStack([obstacle, own]).rows(state)
    assert counts == [2, 2]
    torch.testing.assert_close(b, torch.cat([fresh[0].rows(state).b, fresh[1].rows(state).b], 1), atol=1e-14, rtol=0)
    obstacle.radii = torch.tensor([0.1], dtype=F64)  # no longer one radius per centre
    with pytest.raises(TaskConfigError, match="one radius per centre"):
        obstacle.rows(state)
    with pytest.raises(TaskConfigError, match="radii must be > 0"):
        obstacle.radii = [0.1, -0.2]
    with pytest.raises(TaskConfigError, match=r"centers must have shape \(3,\) or \(S, 3\)"):
        obstacle.centers = [[0.0, 0.0]]


def test_assigned_parameters_are_checked_as_at_construction():
    """A plane's normal assigned anew is normalized as the constructor does; a bad gain, radius or
    height is refused naming it, and the task keeps its old value."""
    robot, q, qd, _ = _setup("planar3", batch=2, seed=27)
    ee = robot.site("ee")
    plane = PlaneConstraint(ee, [0.0, 1.0, 0.0], -0.6)
    plane.normal = [0.0, 2.0, 0.0]
    torch.testing.assert_close(plane.rows(robot.state(q, qd)).b,
                               PlaneConstraint(ee, [0.0, 1.0, 0.0], -0.6).rows(robot.state(q, qd)).b, atol=0, rtol=0)
    cylinder = CylinderConstraint(ee, [0.3, 0.2, 0.0], [0.0, 0.0, 1.0], 0.1, height=0.2)
    for task, name, bad in ((plane, "kp", -5.0), (plane, "kd", float("nan")), (cylinder, "radius", -0.1),
                            (cylinder, "height", 0.0), (plane, "normal", [0.0, 0.0, 0.0]), (plane, "offset", [1.0, 2.0]),
                            (plane.points, "offsets", "abc"), (plane.points, "offsets", torch.zeros(5)),
                            (plane.points, "links", ["link1", "link2"])):
        old = getattr(task, name)
        with pytest.raises(TaskConfigError, match=name):
            setattr(task, name, bad)
        assert getattr(task, name) is old
    cylinder.height = None  # infinite again
    assert cylinder.height is None


def test_joint_limit_posture_target_and_axes_assignments_act_like_the_constructor():
    """A joint-limit task's new dt sets the default velocity gain (1/dt) as a fresh task's; its limits
    change only together, checked as at construction; a posture's, target's and command's vectors
    assigned anew are checked and used."""
    robot, q, qd, _ = _setup("planar3", batch=2, seed=28)
    state = robot.state(q, qd)
    limits = JointLimits(robot.limits, 0.01)
    limits.rows(state)
    limits.dt = 0.1
    assert limits.velocity_gain == pytest.approx(10.0)
    torch.testing.assert_close(limits.rows(state).b, JointLimits(robot.limits, 0.1).rows(state).b, atol=0, rtol=0)
    limits.velocity_gain = 2.0
    torch.testing.assert_close(limits.rows(state).b, JointLimits(robot.limits, 0.1, velocity_gain=2.0).rows(state).b,
                               atol=0, rtol=0)
    with pytest.raises(TaskConfigError, match="velocity_gain must be a finite positive number"):
        limits.velocity_gain = -5.0
    with pytest.raises(AttributeError):
        limits.q_max = torch.full((robot.dof,), -3.0, dtype=F64)
    tighter = robot.limits._replace(position_upper=robot.limits.position_upper - 0.5)
    limits.limits = tighter
    torch.testing.assert_close(limits.limits.position_upper, tighter.position_upper, atol=0, rtol=0)
    torch.testing.assert_close(limits.rows(state).b, JointLimits(tighter, 0.1, velocity_gain=2.0).rows(state).b,
                               atol=0, rtol=0)
    with pytest.raises(TaskConfigError, match="position_lower must be < limits.position_upper"):
        limits.limits = robot.limits._replace(position_upper=robot.limits.position_lower - 1.0)
    posture = Posture(torch.zeros(robot.dof, dtype=F64))
    with pytest.raises(TaskConfigError, match=r"nominal_q must have shape \(n,\)"):
        posture.nominal_q = [[0.1, 0.2, 0.3]]
    posture.nominal_q = [0.1, 0.2, 0.3]  # converted as the constructor does
    torch.testing.assert_close(posture.rows(state).b, Posture([0.1, 0.2, 0.3]).rows(state).b, atol=0, rtol=0)
    ee = robot.site("ee")
    target = PointTarget(ee, [0.4, 0.0, 0.0])
    target.target = [0.1, 0.2, 0.0]
    torch.testing.assert_close(target.rows(state).b, PointTarget(ee, [0.1, 0.2, 0.0]).rows(state).b, atol=0, rtol=0)
    with pytest.raises(TaskConfigError, match="target must have shape"):
        target.target = [0.1, 0.2]
    command = AccelerationCommand(ee, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(TaskConfigError, match="axes must be a"):
        command.axes = [[1.0, 0.0]]
    command.axes = [[1.0, 0.0, 0.0]]
    assert command.dim == 1


def test_a_robot_used_by_point_tasks_is_released():
    """Point tasks share one robot PointSet per distinct set of points, and once the robot and its
    tasks are unreferenced the robot is garbage-collected."""
    robot = load_robot("planar3")
    ee = robot.site("ee")
    tasks = [
        PlaneConstraint(ee, [0.0, 0.0, 1.0], 0.1),
        PlaneConstraint(ee, [1.0, 0.0, 0.0], -0.5),
        CylinderConstraint(ee, [0.3, 0.2, 0.0], [0.0, 0.0, 1.0], 0.1),
        PointTarget(ee, [0.4, 0.0, 0.4]),
        AccelerationCommand(ee, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    ]
    sets = [t.point_sets(robot) for t in tasks]
    assert all(len(s) == 1 and s[0] is sets[0][0] for s in sets)
    tasks[-1].set_command(torch.zeros(2, 2, dtype=F64))
    state = robot.state(torch.zeros(2, robot.dof, dtype=F64))
    TaskStack(tasks).rows(state)
    for task in tasks:
        task.rows(state)
    alive = weakref.ref(robot)
    del robot, ee, tasks, sets, state, task
    gc.collect()
    assert alive() is None


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_empty_task_stack(robot_name):
    robot, q, qd, _ = _setup(robot_name, batch=3, seed=26)
    stack = TaskStack([])
    A, b, counts = stack.rows(robot.state(q, qd))
    assert A.shape == (3, 0, robot.dof) and b.shape == (3, 0) and counts == []
    assert A.dtype == b.dtype == F64
    errors, error_counts = stack.state_errors(robot.state(q, qd))
    assert errors.shape == (3, 0) and error_counts == []


def test_a_point_at_a_sphere_centre_gets_the_same_row_moving_or_not():
    """No direction at the centre: A = 0 and the curvature term 0, so the row stays ``0 ≤ −Kp·e``
    (met only by a slack) however fast the point moves, instead of switching off with ‖ṗ‖²/eps."""
    robot, q, qd, p = _setup("planar3", batch=2)
    qd[0] = 0.0
    sphere = SphereConstraint(robot.site("ee"), p[0].tolist(), 0.1)
    rows = sphere.rows(robot.state(q[:1].expand(2, -1).clone(), torch.stack([qd[0], qd[1]])))
    assert torch.equal(rows.A, torch.zeros_like(rows.A))
    torch.testing.assert_close(rows.b, torch.full_like(rows.b, -sphere.kp * 0.1))


def test_settings_assigned_after_construction_are_checked_as_at_construction():
    robot = get_robot("planar3")
    ee = robot.site("ee")
    state = robot.state(*random_state(robot, 1, 0))
    box = BoxConstraint(ee, [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    box.rows(state)
    box.lower = [2.0, 2.0, 2.0]  # moved to a disjoint box one corner after the other: checked at the next rows
    with pytest.raises(TaskConfigError, match=r"lower must be < upper on every axis; not on x, y, z"):
        box.rows(state)
    box.upper = [3.0, 3.0, 3.0]
    assert box.linear_map()[1].tolist() == [2.0, 2.0, 2.0, -3.0, -3.0, -3.0]
    box.upper = [3.0, 3.0, 2.0]
    with pytest.raises(TaskConfigError, match=r"lower must be < upper on every axis; not on z"):
        box.error(state)
    with pytest.raises(TaskConfigError, match=r"upper"):
        box.upper = [3.0, 3.0]

    target = PointTarget(ee, [0.5, 0.0, 0.0])
    target.points.offsets = torch.zeros(2, 3, dtype=F64)
    target.points.links = [ee.link, ee.link]
    with pytest.raises(TaskConfigError, match=r"target holds 1 goals for 2 points; assign a target"):
        target.rows(state)
    target.target = [0.5, 0.0, 0.0]
    assert target.rows(state).A.shape == (1, 6, robot.dof)

    command = AccelerationCommand(ee, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    a = torch.tensor([0.5, 0.0], dtype=F64)
    command.set_command(a)
    a[0] = float("nan")  # the caller's tensor, written after: not the command
    assert torch.isfinite(command.rows(state).b).all()
    command.axes = [[1.0, 0.0, 0.0]]
    with pytest.raises(Exception, match=r"the command has 2 components, the axes 1"):
        command.rows(state)
    command.axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    command.points.offsets = torch.zeros(2, 3, dtype=F64)
    command.points.links = [ee.link, "link2"]
    with pytest.raises(TaskConfigError, match=r"the command moves a single point, the task now has 2"):
        command.rows(state)

    stack = TaskStack([Posture([0.0, 0.0, 0.0])])
    with pytest.raises(TypeError):
        stack.tasks[0] = Posture([1.0, 1.0, 1.0])  # its plan holds the tasks: fixed at construction
    collision = SelfCollisionConstraint(ee, [LinkSphere("link1", [0.0, 0.0, 0.0], 0.05)])
    with pytest.raises(AttributeError):
        collision.spheres.append(LinkSphere("link1", [0.1, 0.0, 0.0], 0.05))
    with pytest.raises(TaskConfigError, match=r"spheres\[0\] is on link 'link3'"):
        collision.spheres = [LinkSphere(ee.link, [0.0, 0.0, 0.0], 0.05)]
    collision.points.links = ["link1"]  # the point moved onto the sphere's link: refused at the next rows
    with pytest.raises(TaskConfigError, match=r"spheres\[0\] is on link 'link1', the link of point 0"):
        collision.rows(state)
    with pytest.raises(TaskConfigError, match=r"normal: its length overflows float64"):
        PlaneConstraint(ee, [1e308, 1e308, 0.0], 0.0)


def test_runs_of_one_kind_on_different_points_keep_their_own_points():
    """Consecutive planes (and spheres) on different points are not fused into one run on the first
    task's points: the stack still gives every task's own rows and errors."""
    robot = get_robot("planar3")
    q, qd = random_state(robot, 3, seed=7)
    ee, elbow = robot.site("ee"), PointRef("link2", torch.zeros(3, dtype=F64))
    tasks = [PlaneConstraint(ee, [1, 0, 0], -0.3, name="a"), PlaneConstraint(elbow, [1, 0, 0], -0.3, name="b"),
             SphereConstraint(ee, [0.2, 0.1, 0.0], 0.1, name="c"), SphereConstraint(elbow, [0.2, 0.1, 0.0], 0.1, name="d")]
    A, b, counts = TaskStack(tasks).rows(robot.state(q, qd))
    ref = [t.rows(robot.state(q, qd)) for t in tasks]
    assert counts == [1, 1, 1, 1]
    torch.testing.assert_close(A, torch.cat([r.A for r in ref], 1), atol=1e-13, rtol=0)
    torch.testing.assert_close(b, torch.cat([r.b for r in ref], 1), atol=1e-13, rtol=0)
    errors, _ = TaskStack(tasks).state_errors(robot.state(q, qd))
    torch.testing.assert_close(errors, torch.cat([t.error(robot.state(q, qd)) for t in tasks], 1), atol=1e-13, rtol=0)


def test_gains_assigned_after_a_call_reach_the_fused_runs():
    """``b = −Kp e − Kd ė − J̇_e q̇`` (eq. 6) with the gains assigned since the stack's last call."""
    robot = get_robot("planar3")
    q, qd = random_state(robot, 2, seed=8)
    ee = robot.site("ee")
    planes = [PlaneConstraint(ee, [0, 0, 1], 0.1 * i, name=f"p{i}") for i in range(3)]
    spheres = [SphereConstraint(ee, [0.3, 0.1 * i, 0.0], 0.1, name=f"s{i}") for i in range(2)]
    stack = TaskStack(planes + spheres)
    stack.rows(robot.state(q, qd))
    planes[1].kp, planes[2].kd, spheres[0].kp = 5.0, 7.0, 3.0
    _, b, _ = stack.rows(robot.state(q, qd))
    ref = []
    for t in planes + spheres:
        k = t.kinematics(robot.state(q, qd))
        ref.append(-t.kp * k.error - t.kd * k.rate - k.bias)
    torch.testing.assert_close(b, torch.cat(ref, 1), atol=1e-13, rtol=0)


def test_self_collision_rows_use_each_spheres_own_radius():
    """``e_j = r_j − ‖p − c_j‖`` for spheres of different radii, positions from MuJoCo itself."""
    import mujoco

    robot = get_robot("planar3")
    q, qd = random_state(robot, 4, seed=9)
    spheres = [LinkSphere("link1", torch.tensor([0.1, 0.0, 0.0], dtype=F64), 0.05),
               LinkSphere("link1", torch.tensor([0.2, 0.0, 0.0], dtype=F64), 0.12),
               LinkSphere("base", torch.zeros(3, dtype=F64), 0.3)]
    task = SelfCollisionConstraint(robot.site("ee"), spheres)
    data = mujoco.MjData(robot.model)
    expected = []
    for qi in q:
        data.qpos[:] = qi.numpy()
        mujoco.mj_kinematics(robot.model, data)
        p = data.site("ee").xpos
        centers = [data.body(s.link).xpos + data.body(s.link).xmat.reshape(3, 3) @ s.center.numpy() for s in spheres]
        expected.append([s.radius - math.dist(p, c) for s, c in zip(spheres, centers)])
    expected = torch.tensor(expected, dtype=F64)
    torch.testing.assert_close(task.error(robot.state(q, qd)), expected, atol=1e-10, rtol=0)
    torch.testing.assert_close(task.kinematics(robot.state(q, qd)).error, expected, atol=1e-10, rtol=0)
