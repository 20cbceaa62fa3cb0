"""NullSpaceProjection: base actions it cannot write, commands it cannot read, and partial steps over phases."""

from __future__ import annotations

import copy

import pytest
import torch
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import TransformedEnv

from test_transforms_env import KinematicEnv, Planar3Env, table1
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import NullSpaceProjection, TransformConfigError, baseline_controller
from nullspace_rl.transforms._common import MissingEntryError


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


class _ActionEnv(KinematicEnv):
    """KinematicEnv with another base action spec (the step uses its first three values as q̇)."""

    def __init__(self, spec):
        super().__init__()
        self.action_spec = spec

    def _step(self, td):
        qd = td["action"].reshape(-1)[:3].to(torch.float64)
        return self._out(td["joint_position"] + qd * 0.01, qd, td.batch_size, reward=True)


@pytest.mark.parametrize("joint_command", ["velocity", "acceleration"])
@pytest.mark.parametrize("shape", [(4,), (3, 2)])
def test_a_built_in_joint_command_refuses_a_base_action_not_one_per_joint(robot, joint_command, shape):
    """velocity/acceleration write one value per joint: a base action of another shape is refused when the specs are built."""
    env = TransformedEnv(_ActionEnv(Unbounded(shape=shape, dtype=torch.float64)),
                         NullSpaceProjection(table1(robot), joint_command=joint_command))
    with pytest.raises(ValueError, match=rf"joint_command='{joint_command}' writes one value per robot joint \(3\)"):
        env.full_action_spec


def test_an_integer_base_action_is_refused_when_the_specs_are_built(robot):
    """The joint command is real-valued: an integer base action spec is refused by name."""
    env = TransformedEnv(_ActionEnv(Bounded(-2, 2, shape=(3,), dtype=torch.int64)), NullSpaceProjection(table1(robot)))
    with pytest.raises(ValueError, match="'action' must be a floating-point action"):
        env.full_action_spec


def test_a_base_action_key_that_is_no_action_is_refused_by_name(robot):
    """base_action_key must name an action of the env: another key is a MissingEntryError listing the actions."""
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot), action_key="command", base_action_key="torque"))
    with pytest.raises(MissingEntryError, match=r"base_action_key 'torque' is not an action of the environment"):
        env.full_action_spec


def test_a_missing_or_integer_command_is_refused_naming_the_action_key(robot):
    """project() needs the policy's command: a missing one is a MissingEntryError, an integer one a ValueError."""
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot)))
    td = env.reset()
    with pytest.raises(MissingEntryError, match=r"'action': the policy's task-space command is missing"):
        env.transform.project(td.clone())
    with pytest.raises(ValueError, match=r"'action' \(the policy's task-space command\) must be floating point"):
        env.transform.project(td.clone().set("action", torch.zeros(2, dtype=torch.int64)))


def test_a_partial_step_solves_no_phase_whose_elements_it_leaves_alone(robot):
    """Element 0 in phase C1 is left alone by a partial step: C1's controller is not called, C0's solves element 1."""
    c0, c1 = table1(robot), baseline_controller(table1(robot))
    calls = {"C0": [], "C1": []}
    for name, ctrl in (("C0", c0), ("C1", c1)):
        solve = ctrl.solve

        def spy(q, qd, command=None, solve=solve, name=name):
            calls[name].append(q.shape[0])
            return solve(q, qd, command)

        ctrl.solve = spy
    env = TransformedEnv(Planar3Env(batch_size=(2,)), NullSpaceProjection({"C0": c0, "C1": c1}, phase_key="phase"))
    td = env.reset().set("phase", torch.tensor([[1], [0]]))
    td.set("action", torch.tensor([[0.3, 0.1], [-0.2, 0.4]], dtype=torch.float64))
    out = env.transform.project(td.set("_step", torch.tensor([False, True])))
    assert calls == {"C0": [1], "C1": []}
    assert torch.equal(out["nullspace", "qdd"][0], torch.zeros(3, dtype=torch.float64))
    assert out["nullspace", "failed_level"][0].item() == -1


def test_the_recorded_slacks_are_the_controllers_own(robot):
    """Each level's slacks in the step's output are those the controller's solve returns (non-zero ones included)."""
    ctrl = table1(robot)
    reference = copy.deepcopy(ctrl)
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(ctrl))
    td = env.reset().set("action", torch.tensor([1.0, -1.0], dtype=torch.float64))
    out = env.step(td.clone())["next"]
    expected = reference.solve(td["joint_position"], td["joint_velocity"], td["action"])
    assert any(bool((w != 0).any()) for w in expected.slacks)
    for p, w in enumerate(expected.slacks):
        recorded = out["nullspace", f"slack_level_{p}"]
        torch.testing.assert_close(recorded[: w.shape[-1]], w[0].to(torch.float64), rtol=0, atol=1e-12)


class _NestedActionEnv(KinematicEnv):
    """KinematicEnv whose action is nested: ("arm", "velocity")."""

    def __init__(self):
        super().__init__()
        self.full_action_spec = Composite(arm=Composite(velocity=Bounded(-2.0, 2.0, shape=(3,), dtype=torch.float64)))

    def _step(self, td):
        qd = td["arm", "velocity"].clone()
        return self._out(td["joint_position"] + qd * 0.01, qd, td.batch_size, reward=True)


@pytest.mark.parametrize("spec", ["full_action_spec", "full_observation_spec"])
def test_a_base_action_key_naming_a_group_of_actions_is_refused_by_name(robot, spec):
    """base_action_key must name an action itself: the group ("arm",) holding ("arm", "velocity") is refused."""
    env = TransformedEnv(_NestedActionEnv(), NullSpaceProjection(table1(robot), action_key="command",
                                                                  base_action_key=("arm",)))
    with pytest.raises(MissingEntryError, match=r"base_action_key 'arm' is not an action of the environment"):
        getattr(env, spec)


def test_a_nested_base_action_is_written_where_it_is(robot):
    """A nested base_action_key ("arm", "velocity") receives the joint command; the policy's command is its own key."""
    env = TransformedEnv(_NestedActionEnv(), NullSpaceProjection(table1(robot), action_key="command",
                                                                  base_action_key=("arm", "velocity")))
    assert list(env.full_action_spec.keys(True, True)) == ["command"]
    out = env.step(env.reset().set("command", torch.tensor([0.5, 0.0], dtype=torch.float64)))
    executed = out["next", "nullspace", "joint_command"]
    assert executed.abs().sum() > 0
    torch.testing.assert_close(out["next", "joint_velocity"], executed)  # the env moved with what it received


def test_clip_command_assigned_later_is_checked_as_at_construction(robot):
    projection = NullSpaceProjection(table1(robot))
    with pytest.raises(TransformConfigError, match="clip_command must be True or False, got 'no'"):
        projection.clip_command = "no"  # a true string: clipping would stay on, silently
    projection.clip_command = False
    assert projection.clip_command is False
