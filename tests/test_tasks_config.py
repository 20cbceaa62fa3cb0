"""Invalid parameters are refused at construction with a message naming the parameter."""

from __future__ import annotations

import re

import pytest
import torch

from nullspace_rl.robot.types import JointLimits as Limits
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
    SelfCollisionConstraint,
    SphereConstraint,
    TaskConfigError,
    spheres_along,
)

F64 = torch.float64
EE = PointRef("link3", torch.tensor([0.2, 0.0, 0.0], dtype=F64))
ORIGIN = [0.0, 0.0, 0.0]
Z = [0.0, 0.0, 1.0]


def _limits(**changes):
    ones = torch.ones(3, dtype=F64)
    fields = dict(position_lower=-2 * ones, position_upper=2 * ones, velocity=2 * ones, acceleration=ones)
    fields.update(changes)
    return Limits(**fields)


BAD = {
    # parameter named in the message: constructor call
    "plane normal of dimension 2": ("normal", lambda: PlaneConstraint(EE, [0.0, 1.0], 0.0)),
    "plane normal of zero length": ("normal", lambda: PlaneConstraint(EE, ORIGIN, 0.0)),
    "plane offset not a scalar": ("offset", lambda: PlaneConstraint(EE, Z, [0.0, 1.0])),
    "kp zero": ("kp", lambda: PlaneConstraint(EE, Z, 0.0, kp=0.0)),
    "kd negative": ("kd", lambda: PlaneConstraint(EE, Z, 0.0, kd=-1.0)),
    "kp infinite": ("kp", lambda: PlaneConstraint(EE, Z, 0.0, kp=float("inf"))),
    "kp a flag": ("kp must be a positive number, got True", lambda: PlaneConstraint(EE, Z, 0.0, kp=True)),
    "points not PointRef": ("points", lambda: PlaneConstraint("link3", Z, 0.0)),
    "points empty": ("points", lambda: PlaneConstraint([], Z, 0.0)),
    "point offset of dimension 2": ("offset", lambda: PlaneConstraint(PointRef("link3", torch.zeros(2)), Z, 0.0)),
    "cylinder radius zero": ("radius", lambda: CylinderConstraint(EE, ORIGIN, Z, 0.0)),
    "cylinder radius negative": ("radius", lambda: CylinderConstraint(EE, ORIGIN, Z, -0.1)),
    "cylinder axis zero": ("axis", lambda: CylinderConstraint(EE, ORIGIN, ORIGIN, 0.1)),
    "cylinder axis of dimension 2": ("axis", lambda: CylinderConstraint(EE, ORIGIN, [0.0, 1.0], 0.1)),
    "cylinder center of dimension 2": ("center", lambda: CylinderConstraint(EE, [0.0, 0.0], Z, 0.1)),
    "cylinder height zero": ("height", lambda: CylinderConstraint(EE, ORIGIN, Z, 0.1, height=0.0)),
    "cylinder height negative": ("height", lambda: CylinderConstraint(EE, ORIGIN, Z, 0.1, height=-1.0)),
    "box lower above upper": ("lower must be < upper", lambda: BoxConstraint(EE, [0, 0, 1], [1, 1, 0.5])),
    "box lower equal upper": ("not on y", lambda: BoxConstraint(EE, [0, 1, 0], [1, 1, 1])),
    "box lower of dimension 2": ("lower", lambda: BoxConstraint(EE, [0, 0], [1, 1, 1])),
    "box upper of dimension 4": ("upper", lambda: BoxConstraint(EE, ORIGIN, [1, 1, 1, 1])),
    "box upper not finite": ("upper", lambda: BoxConstraint(EE, ORIGIN, [1, 1, float("nan")])),
    "sphere radius zero": ("radius", lambda: SphereConstraint(EE, ORIGIN, 0.0)),
    "sphere center of dimension 2": ("center", lambda: SphereConstraint(EE, [0.0, 0.0], 0.1)),
    "sphere radii count": ("radius", lambda: SphereConstraint(EE, [ORIGIN, Z], [0.1, 0.2, 0.3])),
    "self-collision no spheres": ("spheres", lambda: SelfCollisionConstraint(EE, [])),
    "self-collision radius zero": ("spheres[0].radius", lambda: SelfCollisionConstraint(EE, [LinkSphere("link1", ORIGIN, 0.0)])),
    "self-collision center dim": ("spheres[0].center", lambda: SelfCollisionConstraint(EE, [LinkSphere("link1", [0.0], 0.1)])),
    "self-collision link empty": ("spheres[0].link", lambda: SelfCollisionConstraint(EE, [("", ORIGIN, 0.1)])),
    "self-collision point": ("point", lambda: SelfCollisionConstraint(None, [LinkSphere("link1", ORIGIN, 0.1)])),
    "self-collision sphere on the point's link": (  # rigidly together: a distance that never changes
        "spheres[1] is on link 'link3', the link of point 0",
        lambda: SelfCollisionConstraint(EE, [LinkSphere("link1", ORIGIN, 0.1), LinkSphere("link3", ORIGIN, 0.1)])),
    "spheres_along spacing": ("spacing", lambda: spheres_along("link1", ORIGIN, Z, 0.05, 0.0)),
    "spheres_along radius": ("radius", lambda: spheres_along("link1", ORIGIN, Z, -0.05, 0.1)),
    "spheres_along end": ("end", lambda: spheres_along("link1", ORIGIN, [1.0], 0.05, 0.1)),
    "target of wrong shape": ("target", lambda: PointTarget(EE, [0.0, 1.0])),
    "target per point count": ("target", lambda: PointTarget([EE, EE], torch.zeros(3, 3))),
    "target axes of wrong shape": ("axes", lambda: PointTarget(EE, ORIGIN, axes=[[1.0, 0.0]])),
    "command axes of wrong shape": ("axes", lambda: AccelerationCommand(EE, [[1.0, 0.0]])),
    "command axes too many": ("axes", lambda: AccelerationCommand(EE, torch.eye(4, 3))),
    "command axes zero row": ("axes", lambda: AccelerationCommand(EE, [[1.0, 0, 0], [0, 0, 0]])),
    "command point several": ("point", lambda: AccelerationCommand([EE, EE], [[1.0, 0, 0]])),
    "posture of wrong shape": ("nominal_q", lambda: Posture(torch.zeros(2, 3))),
    "posture not finite": ("nominal_q", lambda: Posture([0.0, float("inf")])),
    "alignment local axis zero": ("local_axis", lambda: AxisAlignment("hand", ORIGIN, Z)),
    "alignment target axis dim": ("target_axis", lambda: AxisAlignment("hand", Z, [1.0, 0.0])),
    "alignment link": ("link", lambda: AxisAlignment("", Z, Z)),
    "limits dt zero": ("dt", lambda: JointLimits(_limits(), 0.0)),
    "limits velocity gain": ("velocity_gain", lambda: JointLimits(_limits(), 0.01, velocity_gain=-1.0)),
    "limits kp": ("kp", lambda: JointLimits(_limits(), 0.01, kp=0.0)),
    "limits record": ("limits", lambda: JointLimits((1, 2), 0.01)),
    "limits lower ≥ upper": (
        "position_lower must be < limits.position_upper; not for joints [1]",
        lambda: JointLimits(_limits(position_lower=torch.tensor([-1.0, 3.0, -1.0], dtype=F64)), 0.01),
    ),
    "limits velocity zero": ("velocity", lambda: JointLimits(_limits(velocity=torch.zeros(3, dtype=F64)), 0.01)),
    "limits acceleration negative": (
        "acceleration",
        lambda: JointLimits(_limits(acceleration=-torch.ones(3, dtype=F64)), 0.01),
    ),
    "limits shape mismatch": ("velocity", lambda: JointLimits(_limits(velocity=torch.ones(2, dtype=F64)), 0.01)),
    "limits infinite": ("position_upper", lambda: JointLimits(_limits(position_upper=torch.full((3,), torch.inf)), 0.01)),
}


@pytest.mark.parametrize("case", list(BAD))
def test_refused_with_the_parameter_named(case):
    param, make = BAD[case]
    with pytest.raises(TaskConfigError) as info:
        make()
    assert param in str(info.value), str(info.value)


POSITIVE = {
    "kp": lambda v: PlaneConstraint(EE, Z, 0.0, kp=v),
    "dt": lambda v: JointLimits(_limits(), v),
    "radius": lambda v: CylinderConstraint(EE, ORIGIN, Z, v),
    "height": lambda v: CylinderConstraint(EE, ORIGIN, Z, 0.1, height=v),
    "spacing": lambda v: spheres_along("link1", ORIGIN, Z, 0.05, v),
    "spheres[0].radius": lambda v: SelfCollisionConstraint(EE, [LinkSphere("link1", ORIGIN, v)]),
}


@pytest.mark.parametrize("param", list(POSITIVE))
@pytest.mark.parametrize("value", [0.0, -1.0, float("inf"), float("nan")])
def test_positive_parameters_are_refused_alike(param, value):
    """Gains, time steps and lengths go through one check: the same message for each."""
    with pytest.raises(TaskConfigError, match=rf"^{re.escape(param)} must be a finite positive number, got"):
        POSITIVE[param](value)


def test_valid_parameters_are_normalised():
    plane = PlaneConstraint(EE, [0.0, 0.0, 2.0], 0.5)
    torch.testing.assert_close(plane.normal, torch.tensor(Z, dtype=F64))
    cyl = CylinderConstraint(EE, ORIGIN, [0.0, 3.0, 0.0], 0.1, height=0.2)
    torch.testing.assert_close(cyl.axis, torch.tensor([0.0, 1.0, 0.0], dtype=F64))
    assert JointLimits(_limits(), 0.05).velocity_gain == pytest.approx(20.0)


def test_a_name_and_a_link_assigned_later_are_checked_as_at_construction():
    task = AxisAlignment("link3", [1, 0, 0], [1, 0, 0])
    for attribute, value, message in (("name", "", "task name must be a non-empty string, got ''"),
                                      ("name", 3, "task name must be a non-empty string, got 3"),
                                      ("link", 5, "link must be a non-empty link name, got 5")):
        with pytest.raises(TaskConfigError, match=re.escape(message)):
            setattr(task, attribute, value)
    task.name, task.link = "held_axis", "link2"
    assert (task.name, task.link) == ("held_axis", "link2")
    with pytest.raises(TaskConfigError, match="task name must be a non-empty string"):
        PlaneConstraint(EE, [0, 1, 0], 0.0, name="")
