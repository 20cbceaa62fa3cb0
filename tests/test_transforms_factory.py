"""make_safe_env and baseline_controller: order of the transforms, baseline stack, phases, dtypes."""


import pytest
import torch
from torchrl.envs import DoubleToFloat, StepCounter
from torchrl.envs.utils import check_env_specs

from test_transforms_env import DT, Planar3Env, STACK
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import AccelerationCommand
from nullspace_rl.transforms import (
    ConstraintMonitor,
    ConstraintPhases,
    HoldCommand,
    NullSpaceProjection,
    TransformConfigError,
    baseline_controller,
    make_safe_env,
)



@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def test_baseline_controller_keeps_the_rl_task_alone(robot):
    full = HierarchicalController(robot, build_levels(robot, STACK, DT), DT, regularization=1e-4)
    base = baseline_controller(full)
    assert base.levels == ((full.command_task,),)
    assert isinstance(base.command_task, AccelerationCommand) and base.dt == DT and base.qp.regularization == 1e-4
    from_spec = baseline_controller(robot, STACK, DT)
    assert [t.name for t in from_spec.tasks] == ["rl_command"]
    with pytest.raises(TransformConfigError, match="acceleration_command"):
        baseline_controller(robot, STACK[:2], DT)


@pytest.mark.parametrize("safety", ["nullspace", "baseline"])
def test_order_and_stacks(robot, safety):
    env = make_safe_env(Planar3Env(), robot, {"levels": STACK}, safety=safety, dt=DT, policy_steps=10, double_to_float=True)
    kinds = [type(t) for t in env.transform]
    assert kinds == [NullSpaceProjection, ConstraintMonitor, HoldCommand, DoubleToFloat]
    projection, monitor = env.transform[0], env.transform[1]
    solved = [t.name for t in projection.controllers[0].tasks]
    everything = [t.name for level in build_levels(robot, STACK, DT) for t in level]
    assert solved == (["rl_command"] if safety == "baseline" else everything)
    assert len(monitor.constraint_names) == 9  # the full constraint set in both modes
    check_env_specs(env)
    r = env.rollout(3)
    assert r["action"].dtype == torch.float32 and r["next", "joint_position"].dtype == torch.float32
    assert r["next", "constraint_errors"].dtype == torch.float32


def test_phases_from_a_mapping(robot):
    switch = {"from": "C0", "to": "C1", "condition": {"type": "points_above", "points": "ee", "axis": [1, 0, 0], "height": 0.55}}
    env = make_safe_env(Planar3Env(), robot, {"C0": STACK, "C1": STACK[1:]}, dt=DT, switches=[switch])
    assert [type(t) for t in env.transform] == [NullSpaceProjection, ConstraintMonitor, ConstraintPhases]
    assert env.transform[0].phase_key == "phase" and env.transform[1].phase_names == ["C0", "C1"]
    check_env_specs(env)
    with pytest.raises(TransformConfigError, match="switches"):
        make_safe_env(Planar3Env(), robot, STACK, dt=DT, switches=[switch])
    with pytest.raises(TransformConfigError, match="safety"):
        make_safe_env(Planar3Env(), robot, STACK, dt=DT, safety="none")
    with pytest.raises(TransformConfigError, match="hold_reward must be one of"):
        make_safe_env(Planar3Env(), robot, STACK, dt=DT, hold_reward="bogus")


@pytest.mark.parametrize("steps", [0, -3, 2.5, True, "10"])
def test_policy_steps_must_be_a_positive_integer(robot, steps):
    with pytest.raises(TransformConfigError, match=r"policy_steps must be an integer ≥ 1, got " + repr(steps)):
        make_safe_env(Planar3Env(), robot, STACK, dt=DT, policy_steps=steps)


def test_batched_phases_and_hold_pass_the_spec_checks(robot):
    switch = {"from": "C0", "to": "C1", "condition": {"type": "points_above", "points": "ee", "axis": [1, 0, 0], "height": 0.5}}
    env = make_safe_env(Planar3Env(batch_size=(2,)), robot, {"C0": STACK, "C1": STACK[1:]}, dt=DT, switches=[switch],
                        policy_steps=3, double_to_float=True)
    check_env_specs(env)
    env.append_transform(StepCounter(max_steps=4))
    check_env_specs(env)
    assert env.rollout(4).shape == (2, 4)


def test_accepts_a_hydra_config(robot):
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({
        "stacks": {"C0": {"levels": STACK}, "C1": {"levels": STACK[1:]}},
        "switches": [{"from": "C0", "to": "C1", "condition": {"type": "points_above", "points": "ee", "height": -1.0}}],
    })
    env = make_safe_env(Planar3Env(), robot, cfg.stacks, dt=DT, switches=cfg.switches, safety="baseline")
    r = env.rollout(2)
    assert r["next", "phase"].flatten().tolist() == [1, 1]  # z = 0 > -1 holds at once
    assert r["next", "phase_switched"].flatten().tolist() == [True, False]


def test_settings_of_the_transforms_are_checked_by_name():
    """Flags must be bools, numbers finite, joint indices distinct, key lists lists, output keys
    distinct; a setting assigned later is held to the same rules."""
    from torchrl.envs import Compose, TransformedEnv
    from test_transforms_env import KinematicEnv, Planar3Env, table1
    from nullspace_rl.robot import Robot
    from nullspace_rl.transforms import ConstraintMonitor, ConstraintPhases, HoldCommand, NullSpaceProjection, TransformConfigError

    robot = Robot.from_model(Planar3Env().model)
    ctrl = table1(robot)
    for kwargs, match in ((dict(terminate="false"), "terminate must be True or False"),
                          (dict(penalty_weight=float("inf")), "penalty_weight .* must be a finite number"),
                          (dict(penalty_weight=None), "penalty_weight"),
                          (dict(threshold=None), "threshold must be a finite number"),
                          (dict(joint_indices=[0, 0, 1]), "joint_indices must name each joint once"),
                          (dict(max_error_key="violation"), "output keys must be distinct")):
        with pytest.raises(TransformConfigError, match=match):
            ConstraintMonitor.from_controllers(ctrl, **kwargs)
    for kwargs, match in ((dict(clip_command="no"), "clip_command must be True or False"), (dict(dt=True), "dt must be")):
        with pytest.raises(TransformConfigError, match=match):
            NullSpaceProjection(ctrl, **kwargs)
    with pytest.raises(TransformConfigError, match="any_keys must be a list of keys"):
        HoldCommand(3, any_keys="violation")
    with pytest.raises(Exception, match="must be distinct"):
        ConstraintPhases({"a": ctrl.tasks}, robot=robot, phase_key="p", switched_key="p")
    monitor, hold = ConstraintMonitor.from_controllers(ctrl), HoldCommand(3)
    for obj, name, bad, match in ((monitor, "penalty_weight", -5.0, "penalty_weight"), (monitor, "terminate", "false", "terminate"),
                                  (monitor, "thresholds", [0.1, 0.2], "thresholds must be a number or 9 numbers"),
                                  (monitor, "thresholds", {"nope": 0.1}, "thresholds: no constraint named \\['nope'\\]"),
                                  (monitor, "thresholds", {"right_plane": -1.0}, "thresholds\\['right_plane'\\] must be"),
                                  (monitor, "thresholds", "tight", "thresholds must be a number"),
                                  (monitor, "threshold", [0.1, 0.2], "thresholds must be a number or 9 numbers"),
                                  (hold, "num_steps", 0, "num_steps must be an integer")):
        old = getattr(obj, name)
        with pytest.raises(TransformConfigError, match=match):
            setattr(obj, name, bad)
        assert getattr(obj, name) is old
    env = TransformedEnv(KinematicEnv(), Compose(NullSpaceProjection(ctrl), monitor, HoldCommand(3, action_keys=["act"])))
    with pytest.raises(TransformConfigError, match="action_keys 'act' is not among the environment's actions"):
        env.observation_spec


def test_the_safety_layer_cloned_into_a_replay_buffer_leaves_the_recorded_data_alone(robot):
    """TorchRL users reuse ``env.transform.clone()`` on a replay buffer, whose ``extend`` runs the
    inverse passes: outside an env the transforms are identities (the data hold what they wrote)."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from test_transforms_env import KinematicEnv

    env = make_safe_env(KinematicEnv(), robot, STACK, dt=DT, policy_steps=2)
    data = env.rollout(3, lambda td: td.set("action", torch.full((2,), 0.3, dtype=torch.float64))).reshape(-1)
    for transform in (env.transform.clone(), *(t.clone() for t in env.transform)):
        buffer = ReplayBuffer(storage=LazyTensorStorage(10), transform=transform)
        buffer.extend(data)
        assert (buffer.storage[: len(data)] == data).all(), type(transform).__name__
        assert buffer.sample(2).batch_size == (2,)
