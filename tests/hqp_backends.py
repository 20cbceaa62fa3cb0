"""The ``make_qp`` fixture of the hqp tests: HierarchicalQP with each backend in turn (no tests here)."""

from __future__ import annotations

import functools

import pytest

from nullspace_rl.hqp import HierarchicalQP

BACKENDS = ("piqp", "daqp")


@pytest.fixture(params=BACKENDS)
def make_qp(request):
    """``HierarchicalQP`` with ``solver=`` each backend (the test runs once per backend)."""
    return functools.partial(HierarchicalQP, solver=request.param)
