"""NullSpaceProjection: specs, the recorded raw action and joint command, batching, phases, bad input."""


import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Unbounded
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from test_transforms_env import DT, KinematicEnv, Planar3Env, STACK, table1
from nullspace_rl.control import ControlOutput, HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import ConstraintMonitor, NullSpaceProjection, TransformConfigError, baseline_controller



@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def commands(n, d=2, seed=0, batch=()):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(*batch, d, generator=g, dtype=torch.float64) * 2 - 1 for _ in range(n)]


def replay(cmds, key="action"):
    it = iter(cmds)

    def policy(td):
        return td.set(key, next(it))

    return policy


def test_specs_and_output_keys(robot):
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot)))
    check_env_specs(env)
    spec = env.full_action_spec["action"]
    assert isinstance(spec, Bounded) and spec.shape == (2,) and spec.dtype == torch.float64
    assert torch.equal(spec.space.low, -torch.ones(2, dtype=torch.float64))
    assert torch.equal(spec.space.high, torch.ones(2, dtype=torch.float64))
    obs = env.full_observation_spec
    assert obs["nullspace", "joint_command"].shape == (3,)
    assert obs["nullspace", "qdd"].shape == (3,)
    # Table I: 18 joint-limit + 14 self-collision rows, 7 planes/cylinders, 2 RL rows, 3 posture rows.
    assert [obs["nullspace", f"slack_level_{p}"].shape[-1] for p in range(4)] == [32, 7, 2, 3]
    assert obs["nullspace", "qp_failed"].dtype == torch.bool
    assert obs["nullspace", "failed_level"].dtype == torch.int64
    # Asked directly, the transform maps the base env's action spec as the env's own spec says.
    assert env.transform.transform_action_spec(env.base_env.full_action_spec.clone()) == env.full_action_spec
    # The base env's specs are left as they were.
    assert env.base_env.full_action_spec["action"].shape == (3,)
    assert "nullspace" not in env.base_env.full_observation_spec.keys()


def test_raw_action_kept_and_executed_joint_command_recorded(robot):
    base = Planar3Env()
    env = TransformedEnv(base, NullSpaceProjection(table1(robot)))
    cmds = commands(20)
    r = env.rollout(20, replay(cmds))
    # The policy's task-space command stays at "action" in the collected data (what losses need) ...
    assert torch.equal(r["action"], torch.stack(cmds))
    # ... while the base env received the projected joint velocity command, recorded in next.
    executed = r["next", "nullspace", "joint_command"]
    assert torch.equal(base.logged_actions(20), executed)
    qdd = r["next", "nullspace", "qdd"]
    expected = (r["joint_velocity"] + qdd * DT).clamp(-2.175, 2.175)
    assert torch.allclose(executed, expected, atol=1e-12)
    assert not r["next", "nullspace", "qp_failed"].any()
    for p in range(4):
        assert torch.isfinite(r["next", "nullspace", f"slack_level_{p}"]).all()
    # Reset writes the entries too (zeros, failed_level -1).
    assert torch.equal(r[0]["nullspace", "qdd"], torch.zeros(3, dtype=torch.float64))
    assert r[0]["nullspace", "failed_level"].item() == -1


def test_solves_at_the_observed_state(robot):
    ctrl = table1(robot)
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(ctrl))
    td = env.reset()
    for cmd in commands(5, seed=1):
        td = env.step(td.set("action", cmd))
        expected = table1(robot).solve(td["joint_position"], td["joint_velocity"], cmd)
        assert torch.allclose(td["next", "nullspace", "qdd"], expected.qdd[0], atol=1e-9)
        td = td["next"]


def test_batched_env_matches_elementwise_solves(robot):
    base = Planar3Env(batch_size=(3,))
    env = TransformedEnv(base, NullSpaceProjection(table1(robot)))
    check_env_specs(env)
    td = env.reset()
    reference = table1(robot)
    for cmd in commands(4, batch=(3,), seed=2):
        td = env.step(td.set("action", cmd))
        for i in range(3):
            one = reference.solve(td["joint_position"][i], td["joint_velocity"][i], cmd[i])
            assert torch.allclose(td["next", "nullspace", "qdd"][i], one.qdd[0], atol=1e-8)
        td = td["next"]
    assert env.full_action_spec["action"].shape == (3, 2)


def test_acceleration_and_callable_joint_commands(robot):
    base = Planar3Env()
    env = TransformedEnv(base, NullSpaceProjection(table1(robot), joint_command="acceleration"))
    r = env.rollout(3, replay(commands(3)))
    qdd = r["next", "nullspace", "qdd"]
    assert torch.allclose(base.logged_actions(3), qdd.clamp(-2.175, 2.175))

    seen = []

    def damped(qdd, q, qd, td):
        seen.append((qdd.shape, q.shape, qd.shape, td.get("joint_position").clone()))
        return 0.5 * qd + 0.01 * qdd

    base = Planar3Env()
    env = TransformedEnv(base, NullSpaceProjection(table1(robot), joint_command=damped))
    r = env.rollout(3, replay(commands(3)))
    assert all(s[:3] == ((3,), (3,), (3,)) for s in seen)
    assert torch.equal(torch.stack([s[3] for s in seen]), r["joint_position"])
    expected = 0.5 * r["joint_velocity"] + 0.01 * r["next", "nullspace", "qdd"]
    assert torch.allclose(r["next", "nullspace", "joint_command"], expected)


def test_a_callable_joint_command_may_write_a_base_action_of_several_dimensions(robot):
    class TwoColumnEnv(KinematicEnv):
        """Action (3, 2): column 0 the joint velocity, column 1 ignored."""

        def __init__(self):
            super().__init__()
            self.action_spec = Unbounded(shape=(3, 2), dtype=torch.float64)

        def _step(self, td):
            qd = td["action"][..., 0].clone()
            return self._out(td["joint_position"] + qd * DT, qd, td.batch_size, reward=True)

    def velocity_column(qdd, q, qd, td):
        return torch.stack([qd + qdd * DT, torch.zeros_like(qd)], -1)

    env = TransformedEnv(TwoColumnEnv(), NullSpaceProjection(table1(robot), joint_command=velocity_column))
    assert env.action_spec.shape == (2,)  # the command's, not the base action's dimensions
    check_env_specs(env)
    r = env.rollout(2, replay(commands(2)))
    assert r["next", "nullspace", "joint_command"].shape == (2, 3, 2)


def test_separate_policy_and_base_action_keys(robot):
    base = Planar3Env()
    env = TransformedEnv(base, NullSpaceProjection(table1(robot), action_key="task_command", base_action_key="action"))
    assert list(env.full_action_spec.keys()) == ["task_command"]
    check_env_specs(env)
    cmds = commands(4)
    r = env.rollout(4, replay(cmds, "task_command"))
    assert torch.equal(r["task_command"], torch.stack(cmds))
    assert torch.equal(base.logged_actions(4), r["next", "nullspace", "joint_command"])


def test_bad_actions_name_the_key(robot):
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot)))
    td = env.reset()
    with pytest.raises(ValueError, match=r"'action'.*NaN"):
        env.step(td.clone().set("action", torch.tensor([float("nan"), 0.0], dtype=torch.float64)))
    with pytest.raises(ValueError, match=r"'action'.*shape \(2,\)"):
        env.step(td.clone().set("action", torch.zeros(3, dtype=torch.float64)))
    td = env.reset().set("action", torch.zeros(2, dtype=torch.float64))
    with pytest.raises(KeyError, match="'joint_position'"):
        env.step(td.exclude("joint_position"))


def test_bad_joint_commands_name_the_base_action_key(robot):
    def env(fn, batch=(2,)):
        return TransformedEnv(KinematicEnv(batch_size=batch), NullSpaceProjection(table1(robot), joint_command=fn))

    nan = env(lambda qdd, q, qd, td: qdd * float("nan"))
    with pytest.raises(ValueError, match=r"'action' contains NaN or inf"):
        nan.step(nan.reset().set("action", torch.zeros(2, 2, dtype=torch.float64)))
    # Same number of elements, wrong layout: the batch must come first.
    for wrong in (lambda qdd, q, qd, td: qd.T.contiguous(), lambda qdd, q, qd, td: qd.reshape(-1)):
        bad = env(wrong)
        with pytest.raises(ValueError, match=r"'action' must have shape \(2, 3\)"):
            bad.step(bad.reset().set("action", torch.zeros(2, 2, dtype=torch.float64)))
    # The built-in commands check the QP's output too.
    ctrl = table1(robot)
    solve = ctrl.solve

    def nan_solve(q, qd, command=None):
        out = solve(q, qd, command)
        out.qdd[:] = float("nan")
        return out

    ctrl.solve = nan_solve
    inf = TransformedEnv(KinematicEnv(), NullSpaceProjection(ctrl))
    with pytest.raises(ValueError, match=r"'action' contains NaN or inf"):
        inf.step(inf.reset().set("action", torch.zeros(2, dtype=torch.float64)))


def test_a_non_batch_locked_env_steps_any_batch(robot):
    """An env of batch size [] that is not batch-locked takes tensordicts of batch [4]: the joint
    command and the reset entries follow the tensordict's batch, as in a batch-locked env of batch [4]."""
    ctrl = table1(robot)

    def env(base):
        return TransformedEnv(base, Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl)))

    free, locked = env(KinematicEnv(batch_locked=False)), env(KinematicEnv(batch_size=(4,)))
    check_env_specs(free)
    td_f, td_l = free.reset(TensorDict(batch_size=[4])), locked.reset()
    assert td_f["nullspace", "joint_command"].shape == (4, 3)
    assert (td_f == td_l).all()
    for cmd in commands(3, batch=(4,), seed=5):
        out_f, out_l = free.step(td_f.set("action", cmd)), locked.step(td_l.set("action", cmd))
        assert out_f["next", "nullspace", "joint_command"].shape == (4, 3)
        assert (out_f["next"] == out_l["next"]).all()
        td_f, td_l = out_f["next"], out_l["next"]


def test_commands_outside_the_bound_are_clipped(robot):
    ctrl = table1(robot)
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(ctrl, command_bound=0.5))
    td = env.reset()
    out = env.step(td.clone().set("action", torch.tensor([3.0, -3.0], dtype=torch.float64)))
    expected = table1(robot).solve(td["joint_position"], td["joint_velocity"], torch.tensor([0.5, -0.5], dtype=torch.float64))
    assert torch.allclose(out["next", "nullspace", "qdd"], expected.qdd[0], atol=1e-9)
    assert torch.equal(env.full_action_spec["action"].space.high, torch.full((2,), 0.5, dtype=torch.float64))


def spy(controller):
    calls = []
    original = controller.solve

    def solve(q, qd, command=None):
        calls.append((q.clone(), qd.clone(), None if command is None else command.clone()))
        return original(q, qd, command)

    controller.solve = solve
    return calls


def test_phase_selects_the_controller_and_pads_slacks(robot):
    full, rl_only = table1(robot), baseline_controller(table1(robot))
    calls_full, calls_rl = spy(full), spy(rl_only)
    env = TransformedEnv(Planar3Env(batch_size=(2,)), NullSpaceProjection({"C0": full, "C1": rl_only}, phase_key="phase"))
    td = env.reset()
    td.set("phase", torch.tensor([[1], [0]])).set("action", torch.tensor([[0.3, 0.1], [-0.2, 0.4]], dtype=torch.float64))
    out = env.step(td)["next"]
    assert len(calls_full) == 1 and len(calls_rl) == 1
    assert torch.equal(calls_full[0][0], td["joint_position"][1:])
    assert torch.equal(calls_rl[0][0], td["joint_position"][:1])
    # Slacks are padded to the largest row count per level over the phases.
    assert out["nullspace", "slack_level_0"].shape == (2, 32)
    assert torch.equal(out["nullspace", "slack_level_1"][0], torch.zeros(7, dtype=torch.float64))
    with pytest.raises(ValueError, match="'phase'.*unknown phase index 2"):
        env.step(td.clone().set("phase", torch.tensor([[2], [0]])))
    with pytest.raises(KeyError, match="'phase'"):
        env.step(td.clone().exclude("phase"))


def test_a_partial_step_solves_only_the_elements_it_advances(robot):
    ctrl = table1(robot)
    calls = spy(ctrl)
    env = TransformedEnv(Planar3Env(batch_size=(3,)), NullSpaceProjection(ctrl))
    td = env.reset().set("action", torch.tensor([[0.3, 0.1], [-0.2, 0.4], [0.5, -0.5]], dtype=torch.float64))
    out = env.transform.project(td.clone().set("_step", torch.tensor([True, False, True])))
    assert len(calls) == 1 and torch.equal(calls[0][0], td["joint_position"][[0, 2]])
    full = env.transform.project(td.clone())  # every element advanced: all solved
    assert torch.equal(calls[1][0], td["joint_position"])
    for i in (0, 2):
        assert torch.equal(out["nullspace", "qdd"][i], full["nullspace", "qdd"][i])
        assert torch.equal(out["action"][i], full["action"][i])
    assert torch.equal(out["nullspace", "qdd"][1], torch.zeros(3, dtype=torch.float64))
    assert torch.equal(out["action"][1], td["joint_velocity"][1])  # q̇ + 0·dt
    assert not out["nullspace", "qp_failed"][1] and out["nullspace", "failed_level"][1] == -1


def test_a_failure_at_level_zero_and_the_brake_are_recorded(robot):
    """The controller reports level 0 failed and the brake used: the step says so in ``next``
    (``qp_failed`` is "any level failed", level 0 included)."""
    ctrl = table1(robot)
    solve = ctrl.solve

    def failing(q, qd, command=None):
        out = solve(q, qd, command)
        return ControlOutput(out.qdd, out.slacks, torch.zeros_like(out.failed_level), torch.ones_like(out.braked))

    ctrl.solve = failing
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(ctrl))
    out = env.step(env.reset().set("action", torch.zeros(2, dtype=torch.float64)))["next"]
    assert out["nullspace", "failed_level"].tolist() == [0]
    assert out["nullspace", "qp_failed"].tolist() == [True]
    assert out["nullspace", "braked"].tolist() == [True]


def test_configuration_errors(robot):
    no_command = HierarchicalController(robot, build_levels(robot, STACK[:2], DT), DT)
    with pytest.raises(TransformConfigError, match="acceleration_command"):
        NullSpaceProjection(no_command)
    with pytest.raises(TransformConfigError, match="phase_key"):
        NullSpaceProjection({"C0": table1(robot), "C1": table1(robot)})
    with pytest.raises(TransformConfigError, match="joint_command"):
        NullSpaceProjection(table1(robot), joint_command="torque")
    with pytest.raises(TransformConfigError, match="command_bound"):
        NullSpaceProjection(table1(robot), command_bound=-1.0)
    projection = NullSpaceProjection(table1(robot), command_bound=0.5)
    with pytest.raises(TransformConfigError, match="command_bound is fixed at construction"):
        projection.command_bound = 2.0  # the action spec was built from it
    assert torch.equal(projection.command_bound, torch.full((2,), 0.5, dtype=torch.float64))
    # A velocity command needs one action entry per joint.
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot), joint_indices=[0, 1, 2]))
    assert env.full_action_spec["action"].shape == (2,)
    bad = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot), base_action_key="missing"))
    with pytest.raises(KeyError, match="'missing'"):
        bad.full_action_spec
    with pytest.raises(TransformConfigError, match="joint_indices"):
        NullSpaceProjection(table1(robot), joint_indices=[-1, 0, 1])
    # Joint keys and indices are checked against the env's observations, output keys against them too.
    for kwargs, match in ((dict(joint_position_key="qpos"), "joint_position_key 'qpos'"),
                          (dict(joint_velocity_key=("robot", "qvel")), r"joint_velocity_key \('robot', 'qvel'\)"),
                          (dict(joint_indices=[0, 1, 7]), r"joint_indices \[0, 1, 7\] are out of range"),
                          (dict(qdd_key="ee_position"), "qdd_key 'ee_position' is already an observation")):
        bad = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot), **kwargs))
        with pytest.raises(TransformConfigError, match=match):
            bad.observation_spec


def test_projection_does_not_touch_the_input_tensordict(robot):
    env = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot)))
    td = env.reset().set("action", torch.tensor([0.2, 0.2], dtype=torch.float64))
    before = td.clone()
    out = env.step(td)
    assert (out.exclude("next") == before).all()
    assert "_nullspace_projection" not in out.keys() and "_nullspace_projection" not in out["next"].keys()
    assert isinstance(out, TensorDict)



def test_the_transforms_pickle_and_copy_after_stepping(robot):
    """The QP solvers' objects cannot be pickled: a copy leaves them out, sets up its own at its first
    step and computes the same joint commands."""
    import copy
    import pickle

    controller = table1(robot)
    env = TransformedEnv(Planar3Env(), Compose(NullSpaceProjection(controller),
                                               ConstraintMonitor.from_controllers(controller)))
    cmds = commands(3, seed=4)
    first = env.rollout(3, policy=replay(cmds))
    for clone in (pickle.loads(pickle.dumps(env.transform)), copy.deepcopy(env.transform)):
        again = TransformedEnv(Planar3Env(), clone).rollout(3, policy=replay(cmds))
        torch.testing.assert_close(again["next", "nullspace", "qdd"], first["next", "nullspace", "qdd"],
                                   atol=1e-6, rtol=0)
