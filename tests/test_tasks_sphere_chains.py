"""``spheres_along``: spheres evenly on a segment that need not start at the link's origin, at most
``spacing`` apart with both ends included, on a named link."""

from __future__ import annotations

import pytest
import torch

from nullspace_rl.tasks import TaskConfigError, spheres_along

F64 = torch.float64


def test_a_segment_away_from_the_origin_is_covered_end_to_end():
    spheres = spheres_along("arm", [0.1, 0.2, 0.0], [0.4, 0.2, 0.0], radius=0.05, spacing=0.04)
    centers = torch.stack([s.center for s in spheres])
    assert len(spheres) == 9  # ceil(0.3 / 0.04) + 1, the segment's own length
    torch.testing.assert_close(centers[0], torch.tensor([0.1, 0.2, 0.0], dtype=F64))
    torch.testing.assert_close(centers[-1], torch.tensor([0.4, 0.2, 0.0], dtype=F64))
    gaps = (centers[1:] - centers[:-1]).norm(dim=-1)
    torch.testing.assert_close(gaps, torch.full((8,), 0.3 / 8, dtype=F64))


def test_a_segment_of_exactly_whole_spacings_needs_no_extra_sphere():
    """0.5 m at 0.25 m spacing: 3 spheres, exactly 0.25 m apart (spacing is a largest gap, met exactly)."""
    spheres = spheres_along("arm", [0.0, 0.0, 0.0], [0.0, 0.0, 0.5], radius=0.3, spacing=0.25)
    assert [float(s.center[2]) for s in spheres] == [0.0, 0.25, 0.5]


@pytest.mark.parametrize("link", ["", None, 3])
def test_a_link_that_is_not_a_non_empty_name_is_refused(link):
    with pytest.raises(TaskConfigError, match=r"link must be a non-empty link name"):
        spheres_along(link, [0, 0, 0], [0.1, 0, 0], radius=0.05, spacing=0.04)
