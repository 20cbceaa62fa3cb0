"""baseline_controller: the arguments it takes and what the RL-task-only controller inherits."""

import pytest

from test_transforms_env import DT, STACK, Planar3Env
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import TransformConfigError, baseline_controller


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def test_a_controller_keeps_its_solver_unless_one_is_given(robot):
    """From a full controller the baseline uses the full controller's QP backend, or the one passed."""
    full = HierarchicalController(robot, build_levels(robot, STACK, DT), DT, solver="daqp")
    assert baseline_controller(full).qp.solver == "daqp"
    assert baseline_controller(full, solver="piqp").qp.solver == "piqp"


def test_a_controller_takes_no_levels(robot):
    """``baseline_controller(controller, levels)`` is refused: the controller is the stack."""
    full = HierarchicalController(robot, build_levels(robot, STACK, DT), DT)
    with pytest.raises(TransformConfigError, match="takes no levels"):
        baseline_controller(full, STACK)


def test_a_stack_spec_needs_levels_and_dt(robot):
    """With a robot, both the stack and dt are required."""
    with pytest.raises(TransformConfigError, match="needs the stack and dt"):
        baseline_controller(robot, STACK)
    with pytest.raises(TransformConfigError, match="needs the stack and dt"):
        baseline_controller(robot, dt=DT)


def test_a_stack_spec_may_be_a_levels_mapping_and_defaults_to_5e_5(robot):
    """A ``{levels: [...]}`` stack spec (a ``conf/stack`` file) works as its list; the regularisation
    defaults to 5e-5 and the solver to PIQP."""
    base = baseline_controller(robot, {"levels": STACK}, DT)
    assert [t.name for t in base.tasks] == ["rl_command"]
    assert base.qp.regularization == 5e-5 and base.qp.solver == "piqp"
    assert baseline_controller(robot, STACK, DT, regularization=1e-3).qp.regularization == 1e-3
