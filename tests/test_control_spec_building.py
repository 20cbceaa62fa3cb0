"""Stack specs: default point offsets, refused point and level specs, capsules, axis alignment, OmegaConf input."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from nullspace_rl.control import StackSpecError, build_levels, build_task, resolve_points
from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import AxisAlignment, PlaneConstraint

DT = 0.01


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar3")


def test_a_link_point_without_an_offset_is_the_links_origin(robot):
    """{link: ...} without offset is the link frame's origin: offset (0, 0, 0)."""
    point = resolve_points(robot, {"link": "link3"}, "p")
    assert point.link == "link3"
    assert torch.equal(point.offset, torch.zeros(3, dtype=torch.float64))


@pytest.mark.parametrize("spec", [5, None, [], 0.5])
def test_a_point_spec_of_another_kind_is_refused_naming_the_path(robot, spec):
    """A point is a site name, {link, offset} or a non-empty list of those: anything else is a StackSpecError."""
    with pytest.raises(StackSpecError, match=r"levels\[0\]\[0\]\.points: a point is a site name"):
        resolve_points(robot, spec, "levels[0][0].points")


def test_a_capsule_missing_a_setting_is_refused_naming_it(robot):
    """A self-collision capsule without its radius is refused naming the capsule and the missing key."""
    spec = {"type": "self_collision", "point": "ee",
            "capsules": [{"link": "link1", "start": [0, 0, 0], "end": [0.5, 0, 0], "spacing": 0.04}]}
    with pytest.raises(StackSpecError, match=r"levels\[0\]\[0\]\.capsules\[0\]: missing 'radius'"):
        build_levels(robot, [[spec]], DT)


def test_an_axis_alignment_spec_builds_the_task(robot):
    """type axis_alignment builds an AxisAlignment on the named link with the given axes, kp and name."""
    task = build_task(robot, {"type": "axis_alignment", "link": "link3", "local_axis": [1, 0, 0],
                              "target_axis": [0, 1, 0], "kp": 2.0, "name": "point_up"}, DT)
    assert isinstance(task, AxisAlignment)
    assert task.name == "point_up" and task.link == "link3" and task.kp == 2.0


@pytest.mark.parametrize("level", [{"type": "plane", "points": "ee", "normal": [0, 1, 0], "offset": -0.6}, "plane"])
def test_a_level_that_is_not_a_list_of_task_specs_is_refused(robot, level):
    """Each level is a list of task specs: a bare task spec (or a string) in place of a level is refused by index."""
    ok = [{"type": "plane", "points": "ee", "normal": [0, 1, 0], "offset": -0.6}]
    with pytest.raises(StackSpecError, match=r"levels\[1\]: a level is a list of task specs"):
        build_levels(robot, [ok, level], DT)


def test_interpolations_inside_an_omegaconf_spec_are_resolved(robot):
    """A task spec taken from a Hydra config may interpolate inside its lists: they are resolved before building."""
    root = OmegaConf.create({"ny": 1.0, "d": -0.6,
                             "task": {"type": "plane", "points": "ee", "normal": [0.0, "${ny}", 0.0], "offset": "${d}"}})
    task = build_task(robot, root.task, DT)
    assert isinstance(task, PlaneConstraint)
    reference = build_task(robot, {"type": "plane", "points": "ee", "normal": [0.0, 1.0, 0.0], "offset": -0.6}, DT)
    state = robot.state(torch.tensor([0.3, -0.8, -1.3], dtype=torch.float64), torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close(task.error(state), reference.error(state))
