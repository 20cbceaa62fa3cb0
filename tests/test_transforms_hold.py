"""HoldCommand: each repeat is projected at the fresh joint state; aggregation; early stop on done."""


import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from test_transforms_env import DT, KinematicEnv, Planar3Env, STACK, table1
from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms import ConstraintMonitor, HoldCommand, NullSpaceProjection, TransformConfigError, baseline_controller

PUSH_RIGHT = torch.tensor([1.0, 0.0], dtype=torch.float64)


@pytest.fixture(scope="module")
def robot():
    return Robot.from_model(Planar3Env().model)


def spy(controller):
    calls = []
    original = controller.solve

    def solve(q, qd, command=None):
        calls.append((q.clone(), qd.clone(), command.clone()))
        return original(q, qd, command)

    controller.solve = solve
    return calls


def test_each_repeat_is_projected_at_the_fresh_joint_state(robot):
    ctrl = table1(robot)
    calls = spy(ctrl)
    base = Planar3Env()
    env = TransformedEnv(base, Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl), HoldCommand(5)))
    check_env_specs(env)
    td = env.reset()
    calls.clear()
    base.step_log.clear()
    base.action_log.clear()
    cmd = torch.tensor([0.4, -0.7], dtype=torch.float64)
    out = env.step(td.set("action", cmd))
    assert len(calls) == 5 and len(base.step_log) == 5
    for k, (q, qd, c) in enumerate(calls):
        assert torch.equal(q[0], torch.from_numpy(base.step_log[k][0])), f"sub-step {k} solved at a stale q"
        assert torch.equal(c[0], cmd), "the policy's command is held"
    assert all(not torch.equal(calls[k][0], calls[k + 1][0]) for k in range(4))
    # Five different joint commands were executed; the policy's action in the data is its own.
    executed = base.logged_actions(5)
    assert all(not torch.equal(executed[k], executed[k + 1]) for k in range(4))
    assert torch.equal(out["action"], cmd)
    assert torch.equal(out["next", "nullspace", "joint_command"], executed[-1])


@pytest.mark.parametrize("reward", ["last", "sum"])
def test_equals_the_unheld_env_stepped_with_the_same_command(robot, reward):
    cmds = [torch.tensor(c, dtype=torch.float64) for c in ([0.5, 0.5], [-0.8, 0.2], [0.1, -0.9])]
    held = TransformedEnv(Planar3Env(), Compose(NullSpaceProjection(table1(robot)), HoldCommand(4, reward=reward)))
    plain = TransformedEnv(Planar3Env(), NullSpaceProjection(table1(robot)))
    td_h, td_p = held.reset(), plain.reset()
    for cmd in cmds:
        out_h = held.step(td_h.set("action", cmd))
        rewards = []
        for _ in range(4):
            out_p = plain.step(td_p.set("action", cmd))
            rewards.append(out_p["next", "reward"])
            td_p = out_p["next"]
        assert torch.allclose(out_h["next", "joint_position"], td_p["joint_position"], atol=1e-12)
        assert torch.allclose(out_h["next", "nullspace", "qdd"], td_p["nullspace", "qdd"], atol=1e-12)
        expected = rewards[-1] if reward == "last" else sum(rewards)
        assert torch.allclose(out_h["next", "reward"], expected, atol=1e-12)
        td_h = out_h["next"]


def test_stops_at_the_sub_step_that_violates(robot):
    full = table1(robot)

    def env(hold):
        base = Planar3Env()
        ts = [NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full)]
        return base, TransformedEnv(base, Compose(*ts, *([HoldCommand(hold)] if hold > 1 else [])))

    base1, plain = env(1)
    r1 = plain.rollout(500, lambda td: td.set("action", PUSH_RIGHT.clone()))
    base10, held = env(10)
    r10 = held.rollout(500, lambda td: td.set("action", PUSH_RIGHT.clone()))
    n = r1.shape[0]
    assert r1["next", "terminated"][-1].item() and n % 10 != 0, "the violation happens inside a held step"
    assert r10.shape[0] == -(-n // 10)
    assert int(base10.steps[0]) == n == int(base1.steps[0])
    last = r10[-1]["next"]
    assert last["violation"].item() and last["terminated"].item() and not last["truncated"].item()
    assert torch.allclose(last["joint_position"], r1[-1]["next", "joint_position"], atol=1e-12)
    assert last["max_constraint_error"].item() == pytest.approx(r1[-1]["next", "max_constraint_error"].item())


def test_batched_elements_that_finish_stop_while_others_go_on(robot):
    full = table1(robot)
    base = Planar3Env(batch_size=(2,))
    env = TransformedEnv(
        base,
        Compose(NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full), HoldCommand(10)),
    )
    check_env_specs(env)
    cmd = torch.stack([PUSH_RIGHT, torch.tensor([0.0, 0.3], dtype=torch.float64)])
    r = env.rollout(100, lambda td: td.set("action", cmd.clone()))
    n_first = int(base.steps[0])
    assert r["next", "terminated"][0].any() and not r["next", "terminated"][1].any()
    assert n_first % 10 != 0 and int(base.steps[1]) == 10 * r.shape[-1]
    # Each element's outputs are those of its own last sub-step.
    single = Planar3Env()
    s_env = TransformedEnv(single, Compose(NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full)))
    rs = s_env.rollout(500, lambda td: td.set("action", PUSH_RIGHT.clone()))
    assert rs.shape[0] == n_first
    done_at = int(torch.nonzero(r["next", "done"][0].squeeze(-1))[0])
    assert torch.allclose(r["next", "joint_position"][0, done_at], rs[-1]["next", "joint_position"], atol=1e-12)


def test_an_element_that_finishes_sums_only_its_own_sub_steps(robot):
    """``reward="sum"`` in a batch of 2 whose first element violates within a policy step: that step's
    reward is the sum over the sub-steps it executed, as the unheld env collects them; and under a
    partial ``_step`` it stops at its own sub-step too."""
    full = table1(robot)
    single = TransformedEnv(Planar3Env(), Compose(NullSpaceProjection(baseline_controller(full)),
                                                  ConstraintMonitor.from_controllers(full)))
    rs = single.rollout(500, lambda td: td.set("action", PUSH_RIGHT.clone()))
    n = rs.shape[0]
    assert n % 10 != 0
    cmd = torch.stack([PUSH_RIGHT, torch.tensor([0.0, 0.3], dtype=torch.float64)])

    def held():
        base = Planar3Env(batch_size=(2,))
        return base, TransformedEnv(base, Compose(NullSpaceProjection(baseline_controller(full)),
                                                  ConstraintMonitor.from_controllers(full), HoldCommand(10, reward="sum")))

    _, env = held()
    r = env.rollout(100, lambda td: td.set("action", cmd.clone()))
    k = int(torch.nonzero(r["next", "done"][0].squeeze(-1))[0])
    torch.testing.assert_close(r["next", "reward"][0, k].sum(), rs["next", "reward"][10 * k:].sum(), atol=1e-9, rtol=0)

    base, env = held()
    td = env.reset()
    for _ in range(100):
        out = env.step(td.set("action", cmd.clone()).set("_step", torch.tensor([True, False])))["next"]
        if out["done"][0].any():
            break
        td = out
    assert int(base.steps[0]) == n


@pytest.mark.parametrize("reward", ["last", "sum"])
def test_no_sub_step_penalty_or_error_peak_is_lost(robot, reward):
    """Without termination on violation: the held step's penalty is the sum of its sub-steps', its
    reward carries all of them, and each constraint's error is its largest over the sub-steps."""
    full = table1(robot)

    def env(hold):
        ts = [NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full, terminate=False)]
        return TransformedEnv(Planar3Env(), Compose(*ts, *([HoldCommand(hold, reward=reward)] if hold > 1 else [])))

    held, plain = env(10), env(1)
    td_h, td_p = held.reset(), plain.reset()
    penalised = 0
    for cmd in [PUSH_RIGHT] * 12 + [-PUSH_RIGHT] * 6:
        out_h = held.step(td_h.set("action", cmd.clone()))["next"]
        subs = []
        for _ in range(10):
            out_p = plain.step(td_p.set("action", cmd.clone()))
            subs.append(out_p["next"])
            td_p = out_p["next"]
        penalties = torch.stack([x["constraint_penalty"] for x in subs])
        rewards = torch.stack([x["reward"] for x in subs])
        expected = rewards.sum(0) if reward == "sum" else rewards[-1] - penalties[:-1].sum(0)
        assert torch.allclose(out_h["constraint_penalty"], penalties.sum(0), atol=1e-12)
        assert torch.allclose(out_h["reward"], expected, atol=1e-12)
        errors = torch.stack([x["constraint_errors"] for x in subs]).amax(0)
        assert torch.allclose(out_h["constraint_errors"], errors, atol=1e-12)
        assert out_h["violation"].item() == any(x["violation"].item() for x in subs)
        penalised += int(bool((penalties[:-1] > 0).any()))
        td_h = out_h
    assert penalised > 0, "some held step had a penalty before its last sub-step"


class TwoRewardPlanar3Env(Planar3Env):
    """Planar3Env with a second reward entry, ``bonus`` (1 at every step)."""

    def __init__(self):
        super().__init__()
        self.full_reward_spec = Composite(reward=Unbounded(shape=(1,), dtype=torch.float64),
                                          bonus=Unbounded(shape=(1,), dtype=torch.float64))

    def _step(self, tensordict):
        return super()._step(tensordict).set("bonus", torch.ones(1, dtype=torch.float64))


def test_reward_last_adds_the_earlier_penalties_to_the_reward_the_monitor_penalizes(robot):
    full = table1(robot)

    def env(hold):
        ts = [NullSpaceProjection(baseline_controller(full)), ConstraintMonitor.from_controllers(full, terminate=False)]
        return TransformedEnv(TwoRewardPlanar3Env(), Compose(*ts, *([HoldCommand(hold, reward="last")] if hold > 1 else [])))

    held, plain = env(10), env(1)
    assert len(held.reward_keys) == 2
    td_h, td_p = held.reset(), plain.reset()
    penalised = 0
    for cmd in [PUSH_RIGHT] * 12:
        out_h = held.step(td_h.set("action", cmd.clone()))["next"]
        subs = []
        for _ in range(10):
            td_p = plain.step(td_p.set("action", cmd.clone()))["next"]
            subs.append(td_p)
        penalties = torch.stack([x["constraint_penalty"] for x in subs])
        assert torch.allclose(out_h["reward"], subs[-1]["reward"] - penalties[:-1].sum(0), atol=1e-12)
        assert out_h["bonus"].item() == 1.0
        penalised += int(bool((penalties[:-1] > 0).any()))
        td_h = out_h
    assert penalised > 0, "some held step had a penalty before its last sub-step"


def test_errors_are_maxed_over_the_sub_steps_their_phase_was_active():
    """A constraint active only in the later sub-steps (a phase switch inside the held step)
    reports its largest error there, not the 0 it reads while inactive."""

    class PhasedScript(EnvBase):
        def __init__(self):
            super().__init__(batch_size=torch.Size([]))
            # (errors of constraints a, b; active a, b): a in the first phase, b after the switch.
            self.script = [([-0.3, 0.0], [True, False]), ([-0.2, 0.0], [True, False]),
                           ([0.0, -0.05], [False, True]), ([0.0, -0.04], [False, True])]
            self.t = 0
            self.action_spec = Unbounded(shape=(1,), dtype=torch.float32)
            self.observation_spec = Composite(constraint_errors=Unbounded(shape=(2,), dtype=torch.float64),
                                              constraint_active=Categorical(2, shape=(2,), dtype=torch.bool))
            self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)

        def _obs(self, e, a):
            return {"constraint_errors": torch.tensor(e, dtype=torch.float64), "constraint_active": torch.tensor(a)}

        def _reset(self, td=None, **kwargs):
            self.t = 0
            return TensorDict({**self._obs([-0.4, 0.0], [True, False]), "done": torch.tensor([False]),
                               "terminated": torch.tensor([False])}, [])

        def _step(self, td):
            e, a = self.script[self.t]
            self.t += 1
            return TensorDict({**self._obs(e, a), "reward": torch.tensor([0.0]), "done": torch.tensor([False]),
                               "terminated": torch.tensor([False])}, [])

        def _set_seed(self, seed):
            return seed

    env = TransformedEnv(PhasedScript(), HoldCommand(4))
    out = env.step(env.reset().set("action", torch.tensor([0.0])))["next"]
    assert out["constraint_errors"].tolist() == pytest.approx([-0.2, -0.04])
    assert out["constraint_active"].tolist() == [True, True]


class ScriptEnv(EnvBase):
    """Replays scripted observations: ``max_constraint_error``, ``violation``, reward, done."""

    def __init__(self, errors, violations, rewards, dones):
        super().__init__(batch_size=torch.Size([]))
        self.script = list(zip(errors, violations, rewards, dones))
        self.t = 0
        self.actions = []
        self.action_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.observation_spec = Composite(
            max_constraint_error=Unbounded(shape=(1,), dtype=torch.float32),
            violation=Categorical(2, shape=(1,), dtype=torch.bool),
        )
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)

    def _obs(self, e, v):
        return {"max_constraint_error": torch.tensor([e], dtype=torch.float32), "violation": torch.tensor([v])}

    def _reset(self, td=None, **kwargs):
        self.t = 0
        return TensorDict({**self._obs(-1.0, False), "done": torch.tensor([False]), "terminated": torch.tensor([False])}, [])

    def _step(self, td):
        self.actions.append(td["action"].clone())
        e, v, r, d = self.script[self.t]
        self.t += 1
        return TensorDict(
            {**self._obs(e, v), "reward": torch.tensor([r], dtype=torch.float32),
             "done": torch.tensor([d]), "terminated": torch.tensor([d])},
            [],
        )

    def _set_seed(self, seed):
        return seed


def test_aggregation_over_sub_steps():
    script = dict(errors=[0.1, 0.5, 0.2, 0.0, 0.3, 0.1], violations=[False, True, False, False, False, False],
                  rewards=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], dones=[False] * 6)
    for mode, r0, r1 in (("last", 3.0, 6.0), ("sum", 6.0, 15.0)):
        base = ScriptEnv(**script)
        env = TransformedEnv(base, HoldCommand(3, reward=mode))
        td = env.reset().set("action", torch.tensor([7.0]))
        out = env.step(td)["next"]
        assert out["max_constraint_error"].item() == pytest.approx(0.5)
        assert out["violation"].item() is True  # from the middle sub-step
        assert out["reward"].item() == r0
        out = env.step(out.set("action", torch.tensor([8.0])))["next"]
        assert out["max_constraint_error"].item() == pytest.approx(0.3) and out["violation"].item() is False
        assert out["reward"].item() == r1
        assert [a.item() for a in base.actions] == [7.0] * 3 + [8.0] * 3


def test_stops_early_when_done():
    base = ScriptEnv([0.0] * 4, [False] * 4, [1.0, 2.0, 3.0, 4.0], [False, True, False, False])
    env = TransformedEnv(base, HoldCommand(4, reward="sum"))
    out = env.step(env.reset().set("action", torch.tensor([1.0])))["next"]
    assert base.t == 2 and out["done"].item() and out["reward"].item() == 3.0


def test_configuration_errors():
    with pytest.raises(TransformConfigError, match="num_steps"):
        HoldCommand(0)
    with pytest.raises(TransformConfigError, match="reward"):
        HoldCommand(2, reward="mean")
    with pytest.raises(TransformConfigError, match="masked_max_keys"):
        HoldCommand(2, masked_max_keys=["constraint_errors"])
    base = ScriptEnv([0.0], [False], [1.0], [False])
    env = TransformedEnv(base, HoldCommand(1))
    env.step(env.reset().set("action", torch.tensor([1.0])))
    assert base.t == 1


def test_configured_entries_must_be_the_envs(robot):
    """A monitor writing under other keys is aggregated once HoldCommand is given them; a configured
    entry the env does not have is an error naming it (the defaults are used when present)."""
    ctrl = table1(robot)

    def reward(monitor_kwargs, hold_kwargs):
        monitor = ConstraintMonitor.from_controllers(ctrl, terminate=False, **monitor_kwargs)
        env = TransformedEnv(KinematicEnv(start_q=(3.0, -0.8, -1.3)),
                             Compose(NullSpaceProjection(ctrl), monitor, HoldCommand(4, **hold_kwargs)))
        return env.step(env.reset().set("action", torch.zeros(2, dtype=torch.float64)))["next", "reward"].item()

    default = reward({}, {})
    assert reward(dict(penalty_key="pen"), dict(penalty_key="pen")) == default
    # What the earlier transforms write under other keys than HoldCommand's must be passed to it, or
    # the sub-steps' penalties and flags would be lost silently; a monitor without a penalty entry
    # cannot serve reward="last".
    for monitor_kwargs, hold_kwargs, match in (
            ({}, dict(penalty_key=None), "ConstraintMonitor writes 'constraint_penalty' \\(penalty_key\\)"),
            (dict(penalty_key="pen"), {}, "ConstraintMonitor writes 'pen' \\(penalty_key\\)"),
            (dict(violation_key="unsafe"), {}, "writes 'unsafe' \\(violation_key\\).*pass it in any_keys"),
            (dict(penalty_key=None), {}, "reward='last'\\) adds the earlier sub-steps' penalties")):
        with pytest.raises(TransformConfigError, match=match):
            reward(monitor_kwargs, hold_kwargs)
    assert reward(dict(penalty_key=None), dict(penalty_key=None, reward="sum")) < 0
    for hold_kwargs, match in ((dict(penalty_key="pen"), "penalty_key 'pen'"),
                               (dict(any_keys=["violation", "unsafe"]), "any_keys 'unsafe'"),
                               (dict(max_keys=[("monitor", "max_error")]), r"max_keys \('monitor', 'max_error'\)"),
                               (dict(masked_max_keys={"constraint_errors": "active"}), "masked_max_keys 'active'")):
        env = TransformedEnv(KinematicEnv(), Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl),
                                                     HoldCommand(4, **hold_kwargs)))
        with pytest.raises(TransformConfigError, match=match + " is not among the environment's observations"):
            env.observation_spec


def test_must_come_after_the_transforms_it_repeats(robot):
    ctrl = table1(robot)
    env = TransformedEnv(KinematicEnv(), Compose(HoldCommand(3), NullSpaceProjection(ctrl)))
    with pytest.raises(TransformConfigError, match="HoldCommand must come after NullSpaceProjection.*its joint command would be reused"):
        env.reset()
    env = TransformedEnv(KinematicEnv(), Compose(NullSpaceProjection(ctrl), HoldCommand(3), ConstraintMonitor.from_controllers(ctrl)))
    with pytest.raises(TransformConfigError, match="HoldCommand must come after ConstraintMonitor.*it would see only the last of the"):
        env.observation_spec
    nested = Compose(NullSpaceProjection(ctrl), Compose(HoldCommand(3), ConstraintMonitor.from_controllers(ctrl)))
    with pytest.raises(TransformConfigError, match="HoldCommand must come after ConstraintMonitor"):
        TransformedEnv(KinematicEnv(), nested).observation_spec


@pytest.mark.parametrize("nested", [False, True])
def test_attributes_set_between_steps_reach_every_repeat(robot, nested):
    """TorchRL's parent env of HoldCommand holds clones of the transforms before it, built at the
    first step; a setting changed after it must reach the clones' sub-steps too."""
    ctrl = table1(robot)
    monitor = ConstraintMonitor.from_controllers(ctrl, terminate=False)
    projection, hold = NullSpaceProjection(ctrl), HoldCommand(4, reward="sum")
    transforms = Compose(projection, Compose(monitor, hold)) if nested else Compose(projection, monitor, hold)
    env = TransformedEnv(KinematicEnv(start_q=(3.0, -0.8, -1.3)), transforms)
    zero = torch.zeros(2, dtype=torch.float64)
    td = env.reset()
    first = env.step(td.set("action", zero))["next"]
    assert first["violation"].item() and first["reward"].item() < 0.0  # penalised in every sub-step
    monitor.penalty_weight = 0.0
    second = env.step(first.set("action", zero))["next"]
    assert second["violation"].item() and second["reward"].item() == 0.0
    monitor.terminate = True
    third = env.step(second.set("action", zero))["next"]
    assert third["terminated"].item()


def test_a_partial_step_leaves_the_skipped_elements_alone_in_every_repeat(robot):
    """TorchRL's "_step" mask of the step itself: the elements it leaves out do not move, not in the
    first control step and not in the repeats."""
    ctrl = table1(robot)
    base = Planar3Env(batch_size=(2,))
    env = TransformedEnv(base, Compose(NullSpaceProjection(ctrl), ConstraintMonitor.from_controllers(ctrl), HoldCommand(10)))
    td = env.reset()
    cmd = torch.tensor([[0.3, 0.0], [0.0, 0.3]], dtype=torch.float64)
    env.step(td.set("action", cmd).set("_step", torch.tensor([False, True])))
    assert base.steps.tolist() == [0, 10]
