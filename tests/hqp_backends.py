"""Shared by the hqp and controller tests (no tests here): the ``make_qp`` fixture, HierarchicalQP with
each backend in turn, and :func:`fail_problem`, which makes one problem's level of a batch fail."""

from __future__ import annotations

import functools

import piqp
import pytest

from nullspace_rl.hqp import HierarchicalQP

BACKENDS = ("piqp", "daqp")


@pytest.fixture(params=BACKENDS)
def make_qp(request):
    """``HierarchicalQP`` with ``solver=`` each backend (the test runs once per backend)."""
    return functools.partial(HierarchicalQP, solver=request.param)


class FailingWorkspace:
    """A level's workspace that solves, then reports PIQP_NUMERICS."""

    def __init__(self, ws):
        self.ws = ws

    def __getattr__(self, name):
        return getattr(self.ws, name)

    def solve(self):
        self.ws.solve()
        return piqp.PIQP_NUMERICS


class NonFiniteWorkspace(FailingWorkspace):
    """A level's workspace that solves, reports success, and gives a NaN solution."""

    def solve(self):
        return self.ws.solve()

    @property
    def x(self):
        return self.ws.x * float("nan")


def fail_problem(monkeypatch, qp, element, level, non_finite=False):
    """Make level ``level`` of problem ``element`` fail in ``qp``'s batched solves: its solver reports
    PIQP_NUMERICS, or with ``non_finite`` success with a NaN solution."""
    original = qp._workspace
    wrapper = NonFiniteWorkspace if non_finite else FailingWorkspace

    def workspace(i, p, *args):
        ws = original(i, p, *args)
        return wrapper(ws) if (i, p) == (element, level) else ws

    monkeypatch.setattr(qp, "_workspace", workspace)
