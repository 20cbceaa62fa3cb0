"""The hierarchical QP's numerics (``safety.qp``, ``HierarchicalController(qp_settings=...)``) reach every
controller of an experiment env, the baseline's too, and bad ones are refused by name."""

from __future__ import annotations

import copy
import pickle

import pytest
import torch
from test_training import config

from nullspace_rl.control import ControllerConfigError, HierarchicalController
from nullspace_rl.experiment import ExperimentConfigError, make_experiment_env
from nullspace_rl.hqp import HQPConfigError
from nullspace_rl.robot import load_robot
from nullspace_rl.tasks import AccelerationCommand, Posture
from nullspace_rl.transforms import NullSpaceProjection, baseline_controller

SETTINGS = {"equality_band": 2e-5, "inequality_band": 3e-6, "eps_abs": 1e-10, "eps_rel": 1e-9, "max_iter": 40}


def _controller(**kw):
    robot = load_robot("planar3")
    ee = robot.site("ee")
    levels = [[AccelerationCommand(ee, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])], [Posture([0.3, -0.8, -1.3])]]
    return HierarchicalController(robot, levels, 0.01, **kw)


def _check(qp, settings=SETTINGS):
    assert (qp.equality_band, qp.inequality_band) == (settings["equality_band"], settings["inequality_band"])
    assert {k: qp.settings[k] for k in ("eps_abs", "eps_rel", "max_iter")} == {
        k: settings[k] for k in ("eps_abs", "eps_rel", "max_iter")}


def test_the_controllers_qp_takes_its_qp_settings_and_copies_keep_them():
    controller = _controller(qp_settings=SETTINGS)
    _check(controller.qp)
    assert dict(controller.qp_settings) == SETTINGS
    for other in (copy.deepcopy(controller), pickle.loads(pickle.dumps(controller)), baseline_controller(controller)):
        _check(other.qp)
    out = controller.solve(torch.tensor([0.3, -0.8, -1.3], dtype=torch.float64), torch.zeros(3, dtype=torch.float64),
                           torch.tensor([0.5, 0.0], dtype=torch.float64))
    assert bool(torch.isfinite(out.qdd).all())


@pytest.mark.parametrize("settings, error, match", [
    ({"regularization": 1e-4}, ControllerConfigError, r"qp_settings: unknown \['regularization'\]"),
    ([("max_iter", 5)], ControllerConfigError, r"qp_settings must be a mapping"),
    ({"max_iter": 0}, HQPConfigError, r"max_iter must be a positive integer, got 0"),
])
def test_bad_qp_settings_are_refused_by_name(settings, error, match):
    with pytest.raises(error, match=match):
        _controller(qp_settings=settings)


@pytest.mark.parametrize("safety", ["nullspace", "baseline"])
def test_safety_qp_reaches_every_controller_of_the_experiment_env(safety):
    cfg = config("env=panda_book", f"safety={safety}", *(f"safety.qp.{k}={v}" for k, v in SETTINGS.items()))
    env = make_experiment_env(cfg.env, cfg.safety, **cfg.episode)
    projection = next(t for t in env.transform if isinstance(t, NullSpaceProjection))
    assert len(projection.controllers) == 2  # the book's two phases
    for controller in projection.controllers:
        _check(controller.qp)


@pytest.mark.parametrize("override, match", [
    ("+safety.qp.eps=1e-9", r"safety.qp: unknown \['eps'\]"),
    ("safety.qp=3", r"safety.qp must be a mapping of the hierarchical QP's settings, got 3"),
])
def test_a_bad_safety_qp_is_refused_naming_it(override, match):
    cfg = config(override)
    with pytest.raises(ExperimentConfigError, match=match):
        make_experiment_env(cfg.env, cfg.safety, **cfg.episode)
