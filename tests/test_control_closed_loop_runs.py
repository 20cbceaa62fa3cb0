"""run_closed_loop: per-run failure counts, the period tolerances, and the velocity actuators it accepts."""

from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from test_control import DT, at_start, level0_fails
from nullspace_rl.control import run_closed_loop, velocity_actuators
from nullspace_rl.robot import asset_path


def _setup(dt=DT):
    model = mujoco.MjModel.from_xml_path(asset_path("planar3"))
    data, _, controller = at_start(model, dt)
    return model, data, controller


def test_the_brakes_of_a_run_are_counted_from_its_own_start(monkeypatch):
    """A controller that braked in an earlier run: the next run's log counts only the brakes of that run."""
    model, data, controller = _setup()
    with monkeypatch.context() as m:
        m.setattr(controller.qp, "solve_batch", level0_fails)
        first = run_closed_loop(model, data, controller, 2, DT, command=lambda k: np.zeros(2))
    assert first.brakes == 2 and controller.brake_count == 2
    second = run_closed_loop(model, data, controller, 2, DT, command=lambda k: np.zeros(2))
    assert second.steps == 2 and second.brakes == 0 and second.partial_failures == 0
    assert controller.brake_count == 2


def test_a_model_other_than_the_robots_is_refused():
    """Even the same arm compiled again: the joints' indices and world frame are those of the robot's model."""
    model, data, controller = _setup()
    other = mujoco.MjModel.from_xml_path(asset_path("planar3"))
    with pytest.raises(ValueError, match="not the model the controller's robot was built from"):
        run_closed_loop(other, mujoco.MjData(other), controller, 1, DT)


def test_a_period_that_differs_from_the_controllers_by_more_than_1e_12_is_refused():
    """control_dt must be the controller's dt to 1e-12 s: 1.5e-12 off is refused, 0.5e-12 off is accepted."""
    model, data, controller = _setup()
    with pytest.raises(ValueError, match="differs from the controller's dt"):
        run_closed_loop(model, data, controller, 0, DT + 1.5e-12)
    assert run_closed_loop(model, data, controller, 0, DT + 0.5e-12).steps == 0


def test_a_period_more_than_1e_9_off_a_whole_number_of_physics_steps_is_refused():
    """The period must be a whole number of 0.002 s physics steps to 1e-9 s: 1.5e-9 off is refused, 0.5e-9 off is not."""
    dt = DT + 1.5e-9
    model, data, controller = _setup(dt)
    with pytest.raises(ValueError, match="must be a whole multiple of the physics timestep"):
        run_closed_loop(model, data, controller, 0, dt)
    dt = DT + 0.5e-9
    model, data, controller = _setup(dt)
    assert run_closed_loop(model, data, controller, 0, dt).steps == 0


@pytest.mark.parametrize("kv", [0.5, 1.0, 10.0])
def test_a_velocity_actuator_of_any_positive_gain_is_accepted(kv):
    """A <velocity> actuator tracks ctrl for any gain kv > 0, a weak one (kv <= 1) included."""
    xml = ('<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1"/></body></worldbody>'
           f'<actuator><velocity joint="j" kv="{kv}"/></actuator></mujoco>')
    model = mujoco.MjModel.from_xml_string(xml)
    assert velocity_actuators(model, SimpleNamespace(joint_names=["j"])).tolist() == [0]
