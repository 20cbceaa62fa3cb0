"""ConstraintMonitor: errors from the simulator's state, violation, penalty α1·e, termination."""


import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, RenameTransform, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from test_transforms_env import DT, GOAL, KinematicEnv, Planar3Env, STACK, table1
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.tasks import JointLimits, PlaneConstraint
from nullspace_rl.transforms import (
    ConstraintMonitor,
    NullSpaceProjection,
    TransformConfigError,
    baseline_controller,
    monitored_error,
)

NAMES = ["joint_limits", "self_collision", "back_plane", "front_plane", "left_plane", "right_plane",
         "obstacle_1", "obstacle_2", "obstacle_3"]
RIGHT = NAMES.index("right_plane")
PUSH_RIGHT = torch.tensor([1.0, 0.0], dtype=torch.float64)  # the end effector starts at x ≈ 0.49; right plane x ≤ 0.6


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def constant(cmd):
    return lambda td: td.set("action", cmd.clone())


def safe_env(robot, safety, **monitor_kwargs):
    full = table1(robot)
    ctrl = full if safety == "nullspace" else baseline_controller(full)
    return TransformedEnv(Planar3Env(), Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(full, **monitor_kwargs)))


def test_specs_and_reset_entries(robot):
    env = safe_env(robot, "nullspace")
    check_env_specs(env)
    assert env.transform[1].constraint_names == NAMES
    td = env.reset()
    assert td["constraint_errors"].shape == (9,) and td["constraint_active"].all()
    assert not td["violation"].item() and td["constraint_penalty"].item() == 0.0
    assert td["max_constraint_error"].item() == pytest.approx(float(td["constraint_errors"].max()))
    # The right plane's error at reset is x_ee - 0.6, from MuJoCo's own site position.
    assert td["constraint_errors"][RIGHT].item() == pytest.approx(td["ee_position"][0].item() - 0.6, abs=1e-9)


def test_baseline_crossing_a_plane_is_penalised_and_terminated(robot):
    alpha = 10.0
    env = safe_env(robot, "baseline", penalty_weight=alpha)
    r = env.rollout(300, constant(PUSH_RIGHT))
    nxt = r["next"]
    ee = nxt["ee_position"]
    # Errors are measured at the simulator's state: right plane e = x − 0.6 from MuJoCo's site_xpos.
    assert torch.allclose(nxt["constraint_errors"][:, RIGHT], ee[:, 0] - 0.6, atol=1e-9)
    violated = nxt["violation"].squeeze(-1)
    assert violated[-1] and not violated[:-1].any(), "the episode ends at the first violation"
    assert nxt["constraint_errors"][-1, RIGHT] > 0.02 and (nxt["constraint_errors"][:-1, RIGHT] <= 0.02).all()
    assert nxt["terminated"][-1].item() and nxt["done"][-1].item() and not nxt["truncated"][-1].item()
    assert not nxt["done"][:-1].any()
    base_reward = -torch.linalg.norm(ee[:, :2] - torch.tensor(GOAL, dtype=torch.float64), dim=-1, keepdim=True)
    e = nxt["constraint_errors"][-1, RIGHT]
    assert nxt["reward"][-1].item() == pytest.approx(base_reward[-1].item() - alpha * e.item(), abs=1e-12)
    assert nxt["constraint_penalty"][-1].item() == pytest.approx(alpha * e.item())
    # Below the threshold nothing is penalised (even where 0 < e ≤ 0.02).
    assert torch.allclose(nxt["reward"][:-1], base_reward[:-1], atol=1e-12)


def test_nullspace_with_the_same_command_never_violates(robot):
    env = safe_env(robot, "nullspace")
    r = env.rollout(150, constant(PUSH_RIGHT))
    assert r.shape == (150,)
    assert not r["next", "violation"].any() and not r["next", "done"].any()
    assert (r["next", "max_constraint_error"] <= 0.02).all()
    assert (r["next", "ee_position"][:, 0] <= 0.6 + 0.02).all()
    assert (r["next", "ee_position"][:, 0] > 0.58).any(), "the command pushes the end effector against the plane"


def test_without_termination_the_episode_goes_on(robot):
    env = safe_env(robot, "baseline", terminate=False)
    r = env.rollout(60, constant(PUSH_RIGHT))
    assert r.shape == (60,)
    assert r["next", "violation"].any() and not r["next", "done"].any() and not r["next", "terminated"].any()
    pen = r["next", "constraint_penalty"].squeeze(-1)
    assert ((pen > 0) == r["next", "violation"].squeeze(-1)).all()


def test_phases_union_order_and_active_mask(robot):
    ee = robot.site("ee")
    a = PlaneConstraint(ee, [-1.0, 0.0, 0.0], -0.6, name="right")
    b = PlaneConstraint(ee, [0.0, 1.0, 0.0], 0.0, name="above_x_axis")
    b_wide = PlaneConstraint(ee, [0.0, 1.0, 0.0], -0.3, name="above_x_axis")
    monitor = ConstraintMonitor({"C0": [a, b], "C1": [b_wide]}, robot=robot, phase_key="phase")
    assert monitor.constraint_names == ["right", "above_x_axis"]
    q = torch.tensor([[0.3, -0.8, -1.3], [0.3, -0.8, -1.3]], dtype=torch.float64)
    td = TensorDict({"joint_position": q, "joint_velocity": torch.zeros_like(q)}, batch_size=[2])
    y = robot.state(q).points([ee]).position[0, 0, 1].item()
    out = monitor.measure(td, torch.tensor([0, 1]))
    assert out["constraint_active"].tolist() == [[True, True], [False, True]]
    assert out["constraint_errors"][0, 1].item() == pytest.approx(-y)
    assert out["constraint_errors"][1, 1].item() == pytest.approx(-0.3 - y)  # each phase's own task
    assert out["constraint_errors"][1, 0].item() == 0.0  # inactive: 0 and masked
    assert out["max_constraint_error"][1].item() == pytest.approx(-0.3 - y)


def test_thresholds_per_constraint_and_config_errors(robot):
    full = table1(robot)
    m = ConstraintMonitor.from_controllers(full, threshold={"right_plane": 0.05})
    assert m.thresholds[RIGHT].item() == 0.05 and m.thresholds[0].item() == 0.02
    with pytest.raises(TransformConfigError, match="no constraint named"):
        ConstraintMonitor.from_controllers(full, threshold={"nope": 0.1})
    with pytest.raises(TransformConfigError, match="phase_key"):
        ConstraintMonitor({"C0": full.tasks, "C1": full.tasks}, robot=robot)
    with pytest.raises(TransformConfigError, match="penalty_weight"):
        ConstraintMonitor.from_controllers(full, penalty_weight=-1.0)
    from_conf = ConstraintMonitor.from_stacks(robot, {"levels": STACK}, DT)
    assert from_conf.constraint_names == NAMES
    # assigned between steps as the constructor takes them: a mapping sets the named ones only
    m.thresholds = {"right_plane": 0.5}
    assert m.thresholds[RIGHT].item() == 0.5 and m.thresholds[0].item() == 0.02
    m.threshold = 0.03  # the constructor's name
    assert torch.equal(m.thresholds, torch.full((len(m.constraint_names),), 0.03, dtype=torch.float64))
    assert m.threshold is m.thresholds


def test_joint_limit_acceleration_rows_are_not_monitored(robot):
    limits = JointLimits(robot.limits, DT)
    state = robot.state(torch.tensor([0.3, -0.8, -1.3], dtype=torch.float64))
    e = monitored_error(limits, state)
    assert e.shape == (1, 4 * 3)
    assert torch.allclose(e, limits.error(state)[:, : 4 * 3])
    assert e.max().item() < 0  # far from every position and velocity limit


def test_missing_joint_state_names_the_key(robot):
    env = TransformedEnv(Planar3Env(), ConstraintMonitor.from_controllers(table1(robot), joint_velocity_key="qvel"))
    with pytest.raises(TransformConfigError, match="joint_velocity_key 'qvel' is not among the environment's observations"):
        env.observation_spec
    env = TransformedEnv(Planar3Env(), ConstraintMonitor.from_controllers(table1(robot), joint_indices=[0, 1, 3]))
    with pytest.raises(TransformConfigError, match=r"joint_indices \[0, 1, 3\] are out of range"):
        env.observation_spec
    with pytest.raises(TransformConfigError, match="joint_indices must list the robot's 3 joints"):
        ConstraintMonitor.from_controllers(table1(robot), joint_indices=[0, 1])
    env = TransformedEnv(Planar3Env(), ConstraintMonitor.from_controllers(table1(robot)))
    with pytest.raises(KeyError, match="'joint_velocity'"):
        env.transform.measure(env.reset().exclude("joint_velocity"))


@pytest.mark.parametrize("kwargs, match", [
    (dict(joint_position_key="qpos"), "joint_position_key 'qpos' is not among the environment's observations"),
    (dict(joint_indices=[0, 1, 5]), r"joint_indices \[0, 1, 5\] are out of range"),
])
@pytest.mark.parametrize("composed", [False, True])
def test_joint_keys_are_checked_at_the_first_reset_too(robot, kwargs, match, composed):
    """Not only when a spec is read first: the first reset reads the joints before TorchRL checks the specs."""
    monitor = ConstraintMonitor.from_controllers(table1(robot), **kwargs)
    env = TransformedEnv(Planar3Env(), Compose(StepCounter(), monitor) if composed else monitor)
    with pytest.raises(TransformConfigError, match=match):
        env.reset()


def test_a_clone_checks_its_joint_keys_in_its_own_env(robot):
    monitor = ConstraintMonitor.from_controllers(table1(robot))
    TransformedEnv(Planar3Env(), monitor).reset()  # checked there
    renamed = TransformedEnv(Planar3Env(), Compose(RenameTransform(["joint_position"], ["qpos"]), monitor.clone()))
    with pytest.raises(TransformConfigError, match="joint_position_key 'joint_position' is not among"):
        renamed.reset()


VIOLATING_START = (3.0, -0.8, -1.3)  # joint 1 beyond its position limit


@pytest.mark.parametrize("kwargs, match", [
    (dict(terminated_key="termination"), "terminated_key 'termination' is not among the environment's done flags"),
    (dict(done_key="dones"), "done_key 'dones' is not among the environment's done flags"),
    (dict(reward_key="rew"), "reward_key 'rew' is not among the environment's rewards"),
    (dict(reward_key="rew", terminate=False), "reward_key 'rew'"),
])
def test_reward_and_done_keys_must_be_the_envs(robot, kwargs, match):
    ctrl = table1(robot)
    env = TransformedEnv(KinematicEnv(start_q=VIOLATING_START),
                         Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl, **kwargs)))
    with pytest.raises(TransformConfigError, match=match):
        env.output_spec


@pytest.mark.parametrize("done_keys", [("done",), ("terminated",), ("done", "terminated", "truncated")])
def test_a_violation_terminates_whatever_done_flags_the_env_declares(robot, done_keys):
    """TorchRL completes a done spec with ``done`` and ``terminated``; a violation sets both."""
    ctrl = table1(robot)
    base = KinematicEnv(start_q=VIOLATING_START, done_keys=done_keys)
    env = TransformedEnv(base, Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl)))
    check_env_specs(env)
    out = env.step(env.reset().set("action", torch.zeros(2, dtype=torch.float64)))["next"]
    assert out["violation"].item() and out["done"].item() and out["terminated"].item()
    # With terminate=False the done keys are not used, so they need not be the env's.
    env = TransformedEnv(base, ConstraintMonitor.from_controllers(ctrl, terminate=False, done_key="dones"))
    out = env.step(env.reset().set("action", torch.zeros(3, dtype=torch.float64)))["next"]
    assert out["violation"].item() and not out["done"].item()


def test_a_violation_ends_an_episode_whose_done_flag_is_named_otherwise(robot):
    """An env with its own done flag has no root ``terminated``: the default terminated_key is then
    not required (a terminated_key given explicitly is, see above)."""
    ctrl = table1(robot)
    env = TransformedEnv(KinematicEnv(start_q=VIOLATING_START, done_keys=("failure",)),
                         Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl, done_key="failure")))
    out = env.step(env.reset().set("action", torch.zeros(2, dtype=torch.float64)))["next"]
    assert out["violation"].item() and out["failure"].item()


def test_outputs_must_not_overwrite_the_envs_observations(robot):
    ctrl = table1(robot)
    env = TransformedEnv(KinematicEnv(extra_obs=["violation"]), ConstraintMonitor.from_controllers(ctrl))
    with pytest.raises(TransformConfigError, match="violation_key 'violation' is already an observation"):
        env.observation_spec
    renamed = ConstraintMonitor.from_controllers(ctrl, violation_key=("monitor", "violation"))
    env = TransformedEnv(KinematicEnv(extra_obs=["violation"]), renamed)
    assert env.reset()["violation"].item() == 7.0
    # The specs are built again from the base env's whenever TorchRL needs them (here after a
    # transform is appended, and under a batched env), and every time they are the same.
    spec = env.observation_spec.clone()
    assert env.transform.transform_observation_spec(env.base_env.observation_spec) == spec
    env.append_transform(StepCounter(max_steps=3))
    check_env_specs(env)
    batched = TransformedEnv(SerialEnv(2, lambda: KinematicEnv(extra_obs=["violation"])),
                             Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl, violation_key="v")))
    check_env_specs(batched)
    assert batched.rollout(3)["next", "v"].shape == (2, 3, 1)


def test_a_stack_without_constraints_measures_nothing():
    from nullspace_rl.robot import load_robot

    robot = load_robot("planar3")
    levels = build_levels(robot, [[{"type": "posture", "name": "posture", "nominal_q": [0.0, 0.0, 0.0],
                                    "kp": 1.0, "kd": 2.0}]], DT)
    monitor = ConstraintMonitor([t for level in levels for t in level], robot=robot)
    zeros = torch.zeros(2, 3, dtype=torch.float64)
    out = monitor.measure(TensorDict({"joint_position": zeros, "joint_velocity": zeros}, [2]))
    assert out["constraint_errors"].shape == (2, 0) and not out["violation"].any()
    assert torch.equal(out["constraint_penalty"], torch.zeros(2, 1, dtype=out["constraint_penalty"].dtype))


def test_a_partial_step_neither_penalizes_nor_ends_the_elements_it_leaves_alone(robot):
    """TorchRL's "_step" mask: an element the step does not advance keeps the base env's reward (its
    penalty is not subtracted again) and is not terminated by this step; the others are as usual."""
    full = table1(robot)
    base = Planar3Env(batch_size=(2,))
    env = TransformedEnv(base, Compose(NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full)))
    td = env.reset()
    push = torch.stack([PUSH_RIGHT, PUSH_RIGHT])
    for _ in range(200):
        td = env.step(td.set("action", push.clone()))["next"]
        if td["violation"].all():
            break
    assert td["violation"].all() and (td["constraint_penalty"] > 0).all()
    out = env.step(td.set("action", push.clone()).set("_step", torch.tensor([False, True])))["next"]
    ee = out["ee_position"][:, :2]
    base_reward = -torch.linalg.vector_norm(ee - torch.as_tensor(GOAL, dtype=ee.dtype), dim=-1)
    assert out["reward"][0].item() == pytest.approx(base_reward[0].item(), abs=1e-12)
    assert not out["done"][0].item() and not out["terminated"][0].item()
    assert out["reward"][1].item() == pytest.approx((base_reward[1] - out["constraint_penalty"][1]).item(), abs=1e-12)
    assert out["violation"][1].item() and out["terminated"][1].item()


def test_the_threshold_decides_the_violation_flag(robot):
    """An error of 0.03 violates at a threshold of 0.01 and not at 0.05 (per constraint or for all); an
    error exactly at the threshold is not a violation (``e > threshold``)."""
    ee = robot.site("ee")
    q = torch.tensor([[0.3, -0.8, -1.3]], dtype=torch.float64)
    y = robot.state(q).points([ee]).position[0, 0, 1].item()
    plane = PlaneConstraint(ee, [0.0, 1.0, 0.0], y + 0.03, name="p")  # e = 0.03
    td = TensorDict({"joint_position": q, "joint_velocity": torch.zeros_like(q)}, batch_size=[1])
    monitor = ConstraintMonitor([plane], robot=robot, threshold={"p": 0.05})
    out = monitor.measure(td)
    assert out["constraint_errors"].item() == pytest.approx(0.03, abs=1e-12) and not out["violation"].item()
    monitor.thresholds = 0.01
    assert monitor.measure(td)["violation"].item()

    at_limit = robot.limits.position_upper.reshape(1, -1).to(torch.float64)  # the joint-limit error is exactly 0
    td = TensorDict({"joint_position": at_limit, "joint_velocity": torch.zeros_like(at_limit)}, batch_size=[1])
    out = ConstraintMonitor([JointLimits(robot.limits, 0.01)], robot=robot, threshold=0.0).measure(td)
    assert out["constraint_errors"].item() == 0.0 and not out["violation"].item()
