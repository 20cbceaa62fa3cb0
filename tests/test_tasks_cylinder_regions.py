"""A finite cylinder's regions include their boundaries as its table states (SIDE: ρ > r, TOP: z > h,
BOTTOM: z < 0, INSIDE: ρ ≤ r and 0 ≤ z ≤ h): a point exactly on the mantle or a cap is INSIDE."""

from __future__ import annotations

import pytest
import torch

from nullspace_rl.robot.types import PointKinematics, PointRef
from nullspace_rl.tasks import CylinderConstraint

F64 = torch.float64


class _PointState:
    """Kinematics of points that are the joint vector itself: ``p = q + offset``, ``J = I``."""

    def __init__(self, q):
        self.q = q

    def points(self, links, offsets):
        bsz, k = self.q.shape[0], len(links)
        position = self.q[:, None] + offsets
        jac = torch.eye(3, dtype=F64).expand(bsz, k, 3, 3)
        return PointKinematics(position, torch.zeros_like(position), jac, torch.zeros_like(position))


def _cylinder(height):
    point = PointRef("point", torch.zeros(3, dtype=F64))
    return CylinderConstraint(point, [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5, height)


C = CylinderConstraint


@pytest.mark.parametrize("p, region", [
    ([0.5, 0.0, 0.5], C.INSIDE),   # on the mantle, ρ = r
    ([0.2, 0.0, 1.0], C.INSIDE),   # on the top cap, z = h
    ([0.2, 0.0, 0.0], C.INSIDE),   # on the bottom cap, z = 0
    ([0.5, 0.0, 1.0], C.INSIDE),   # on the top rim circle
    ([0.5, 0.0, 1.5], C.TOP),      # above the top cap, ρ = r
    ([0.5, 0.0, -0.5], C.BOTTOM),  # below the bottom cap, ρ = r
    ([0.7, 0.0, 1.0], C.SIDE),     # beside the mantle, level with the top cap
    ([0.7, 0.0, 0.0], C.SIDE),     # beside the mantle, level with the bottom cap
])
def test_a_point_on_a_boundary_is_in_the_region_that_includes_it(p, region):
    state = _PointState(torch.tensor([p], dtype=F64))
    assert _cylinder(1.0).region(state).tolist() == [[region]]


def test_on_the_mantle_of_an_infinite_cylinder_a_point_is_inside():
    state = _PointState(torch.tensor([[0.5, 0.0, 3.0], [0.5 + 1e-9, 0.0, 3.0]], dtype=F64))
    assert _cylinder(None).region(state).tolist() == [[C.INSIDE], [C.SIDE]]


def test_the_depth_of_a_point_on_a_boundary_is_zero():
    """``e = min(r − ρ, z, h − z)`` inside: 0 on the mantle and on either cap."""
    state = _PointState(torch.tensor([[0.5, 0.0, 0.5], [0.2, 0.0, 1.0], [0.2, 0.0, 0.0]], dtype=F64))
    e = _cylinder(1.0).quantity(state).value
    torch.testing.assert_close(e.reshape(-1), torch.zeros(3, dtype=F64), atol=1e-15, rtol=0)
