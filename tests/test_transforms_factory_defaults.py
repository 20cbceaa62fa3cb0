"""make_safe_env: its defaults are the transforms' own, and a controller is used as given."""

import pytest
import torch

from test_transforms_env import DT, STACK, KinematicEnv, Planar3Env, table1
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import ConstraintMonitor, NullSpaceProjection, make_safe_env


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def test_the_defaults_are_those_of_the_transforms_and_the_controller(robot):
    """Unless told otherwise the monitor uses threshold 0.02, α1 = 1 and terminates on a violation, the
    projection's command bound is 1 and the controller's regularisation 5e-5, as when the transforms
    and controller are built directly."""
    env = make_safe_env(KinematicEnv(), robot, STACK, dt=DT)
    projection, monitor = env.transform[0], env.transform[1]
    ctrl = HierarchicalController(robot, build_levels(robot, STACK, DT), DT)
    direct = ConstraintMonitor.from_controllers(ctrl)
    assert torch.equal(monitor.thresholds, direct.thresholds) and monitor.thresholds.tolist() == [0.02] * 9
    assert monitor.penalty_weight == direct.penalty_weight == 1.0
    assert monitor.terminate is direct.terminate is True
    assert torch.equal(projection.command_bound, NullSpaceProjection(ctrl).command_bound)
    assert projection.command_bound.tolist() == [1.0, 1.0]
    assert projection.controllers[0].qp.regularization == ctrl.qp.regularization == 5e-5


def test_a_controller_is_used_as_the_stack(robot):
    """``stacks`` may be a HierarchicalController: the projection solves that very controller."""
    ctrl = table1(robot)
    env = make_safe_env(KinematicEnv(), robot, ctrl, dt=DT)
    assert env.transform[0].controllers[0] is ctrl
    assert env.transform[1].constraint_names == ConstraintMonitor.from_controllers(ctrl).constraint_names
