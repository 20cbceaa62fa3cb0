"""ConstraintMonitor: the constraints it accepts, stack specs, reset phase, float dtype and
constraints whose number of error rows changes."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, DoubleToFloat, TransformedEnv

from test_transforms_env import DT, STACK, KinematicEnv, Planar3Env
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import PlaneConstraint, Task
from nullspace_rl.transforms import ConstraintMonitor, TransformConfigError


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


class FixedErrors(Task):
    """An inequality task whose error rows are ``values`` (which may be reassigned, changing the
    number of rows)."""

    def __init__(self, name, values):
        super().__init__(name)
        self.values = values

    @property
    def dim(self):
        return len(self.values)

    def rows(self, state):
        raise NotImplementedError

    def error(self, state):
        return torch.tensor(self.values, dtype=torch.float64).expand(state.q.shape[0], -1)


def joint_state(n=1):
    q = torch.tensor([0.3, -0.8, -1.3], dtype=torch.float64).expand(n, 3).clone()
    return TensorDict({"joint_position": q, "joint_velocity": torch.zeros_like(q)}, batch_size=[n])


def test_constraints_must_be_sequences_of_distinct_tasks(robot):
    """A phase's constraints are a sequence of Task objects with distinct names; anything else is
    refused naming the phase."""
    plane = PlaneConstraint(robot.site("ee"), [1.0, 0.0, 0.0], 0.6, name="right")
    with pytest.raises(TransformConfigError, match=r"constraints\['C0'\]: expected a sequence of tasks"):
        ConstraintMonitor({"C0": plane}, robot=robot)
    with pytest.raises(TransformConfigError, match=r"constraints\['default'\]: 'right' is not a Task"):
        ConstraintMonitor([plane, "right"], robot=robot)
    twin = PlaneConstraint(robot.site("ee"), [0.0, 1.0, 0.0], 0.0, name="right")
    with pytest.raises(TransformConfigError, match=r"constraints\['default'\]: two constraints named 'right'"):
        ConstraintMonitor([plane, twin], robot=robot)


def test_from_stacks_takes_a_list_a_levels_mapping_or_phases(robot):
    """``from_stacks``: a list of levels and ``{levels: ...}`` are one phase; a mapping of names to
    stacks is one phase each."""
    as_list = ConstraintMonitor.from_stacks(robot, STACK, DT)
    as_file = ConstraintMonitor.from_stacks(robot, {"levels": STACK}, DT)
    assert as_list.phase_names == as_file.phase_names == ["default"]
    assert as_list.constraint_names == as_file.constraint_names and len(as_list.constraint_names) == 9
    phased = ConstraintMonitor.from_stacks(robot, {"C0": STACK, "C1": {"levels": STACK[1:]}}, DT, phase_key="phase")
    assert phased.phase_names == ["C0", "C1"]


def test_a_reset_without_a_phase_entry_is_measured_in_phase_0(robot):
    """At reset the phase is read from the reset output when present, else it is phase 0."""
    a = PlaneConstraint(robot.site("ee"), [1.0, 0.0, 0.0], 0.6, name="a")
    b = PlaneConstraint(robot.site("ee"), [0.0, 1.0, 0.0], 0.0, name="b")
    monitor = ConstraintMonitor({"C0": [a], "C1": [b]}, robot=robot, phase_key="phase")
    td = TransformedEnv(KinematicEnv(), monitor).reset()
    assert td["constraint_active"].tolist() == [True, False]


def test_float_outputs_take_the_dtype_of_the_joint_position(robot):
    """Behind a cast to float32 of the joint state, the errors, max error and penalty are float32."""
    monitor = ConstraintMonitor.from_stacks(robot, STACK, DT, terminate=False)
    env = TransformedEnv(KinematicEnv(), Compose(DoubleToFloat(), monitor))
    spec = env.observation_spec
    assert spec["constraint_errors"].dtype == spec["max_constraint_error"].dtype == torch.float32
    assert spec["constraint_penalty"].dtype == torch.float32
    td = env.reset()
    assert td["constraint_errors"].dtype == torch.float32 and td["max_constraint_error"].dtype == torch.float32


def test_a_constraint_whose_rows_change_in_number_is_still_maxed_over_its_own_rows(robot):
    """Each constraint's error is the largest of its rows at every measurement, also after the
    number of rows of a constraint has changed."""
    varying, fixed = FixedErrors("varying", [-0.5]), FixedErrors("fixed", [-0.1, -0.2])
    monitor = ConstraintMonitor([varying, fixed], robot=robot)
    assert monitor.measure(joint_state())["constraint_errors"].tolist() == [[-0.5, -0.1]]
    varying.values = [-0.4, -0.3, -0.7]
    assert monitor.measure(joint_state())["constraint_errors"].tolist() == [[-0.3, -0.1]]
    varying.values = [0.2]
    out = monitor.measure(joint_state())
    assert out["constraint_errors"].tolist() == [[0.2, -0.1]]
    assert out["violation"].tolist() == [[True]]
