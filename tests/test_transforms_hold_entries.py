"""HoldCommand: the entries it reads, writes and carries between sub-steps; the earlier transforms'
registered buffers in every repeat."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv

from nullspace_rl.transforms import HoldCommand, TransformConfigError


class CounterEnv(EnvBase):
    """``x ← x + action``; the state holds a ``goal`` (read at every step, not returned by it) and a
    step ``count`` (returned by every step); reward ``−|x − goal|``. Optional observations:
    ``penalties`` scripted ``constraint_penalty`` values (subtracted from the reward, as a monitor
    does), ``errors`` a ``constraint_errors`` entry without its mask; ``rewards`` the reward entries."""

    def __init__(self, penalties=None, errors=False, rewards=("reward",)):
        super().__init__(batch_size=torch.Size([]))
        self.penalties = penalties
        self.errors = errors
        self.reward_names = list(rewards)
        self.actions = []
        self.action_spec = Unbounded(shape=(1,), dtype=torch.float64)
        obs = dict(x=Unbounded(shape=(1,), dtype=torch.float64))
        if penalties is not None:
            obs["constraint_penalty"] = Unbounded(shape=(1,), dtype=torch.float64)
        if errors:
            obs["constraint_errors"] = Unbounded(shape=(2,), dtype=torch.float64)
        self.observation_spec = Composite(obs)
        self.state_spec = Composite(goal=Unbounded(shape=(1,), dtype=torch.float64),
                                    count=Unbounded(shape=(1,), dtype=torch.float64))
        if len(self.reward_names) == 1 and self.reward_names[0] == "reward":
            self.reward_spec = Unbounded(shape=(1,), dtype=torch.float64)
        else:
            self.reward_spec = Composite({k: Unbounded(shape=(1,), dtype=torch.float64) for k in self.reward_names})

    def _reset(self, td=None, **kwargs):
        out = TensorDict(x=torch.zeros(1, dtype=torch.float64), goal=torch.full((1,), 5.0, dtype=torch.float64),
                         count=torch.zeros(1, dtype=torch.float64), done=torch.tensor([False]),
                         terminated=torch.tensor([False]), batch_size=[])
        if self.penalties is not None:
            out["constraint_penalty"] = torch.zeros(1, dtype=torch.float64)
        if self.errors:
            out["constraint_errors"] = torch.zeros(2, dtype=torch.float64)
        return out

    def _step(self, td):
        self.actions.append(td["action"].clone())
        count = td["count"] + 1
        x = td["x"] + td["action"]
        reward = -(x - td["goal"]).abs()
        out = TensorDict(x=x, count=count, done=torch.tensor([False]), terminated=torch.tensor([False]), batch_size=[])
        if self.penalties is not None:
            p = torch.tensor([self.penalties[int(count.item()) - 1]], dtype=torch.float64)
            out["constraint_penalty"] = p
            reward = reward - p
        if self.errors:
            out["constraint_errors"] = torch.tensor([count.item(), -count.item()], dtype=torch.float64)
        for k in self.reward_names:
            out[k] = reward.clone()
        return out

    def _set_seed(self, seed):
        return seed


class AddBuffers(Transform):
    """Adds every buffer registered on it to the action (inverse pass)."""

    def __init__(self):
        super().__init__(in_keys_inv=["action"], out_keys_inv=["action"])
        self.register_buffer("offset", torch.zeros(1, dtype=torch.float64))

    def _inv_apply_transform(self, action):
        for b in self.buffers():
            action = action + b
        return action


def step(env, action):
    td = env.reset()
    return env.step(td.set("action", torch.tensor([action], dtype=torch.float64)))


def test_the_repeats_carry_the_state_entries():
    """A state entry the inner step does not return (``goal``) is taken from the policy step's
    input for every repeat; one it returns (``count``) is the previous sub-step's."""
    base = CounterEnv()
    out = step(TransformedEnv(base, HoldCommand(3)), 1.0)["next"]
    assert out["count"].item() == 3.0 and out["x"].item() == 3.0
    assert out["reward"].item() == pytest.approx(-2.0)  # the last sub-step's, against goal 5
    assert len(base.actions) == 3


def test_reward_last_subtracts_the_earlier_penalties_of_an_envs_own_penalty_entry():
    """With no monitor writing ``constraint_penalty`` (the env does), ``reward="last"`` subtracts the
    earlier sub-steps' penalties from the env's only reward; the entry is their sum."""
    out = step(TransformedEnv(CounterEnv(penalties=[1.0, 2.0, 4.0]), HoldCommand(3)), 1.0)["next"]
    assert out["constraint_penalty"].item() == pytest.approx(7.0)
    assert out["reward"].item() == pytest.approx(-2.0 - 4.0 - (1.0 + 2.0))


def test_reward_last_with_an_envs_penalty_entry_and_several_rewards_is_refused():
    """Which of several rewards carries an env's own penalty entry is unknown: ``reward="last"`` is
    refused at the step, ``reward="sum"`` sums every reward."""
    env = TransformedEnv(CounterEnv(penalties=[1.0, 2.0, 4.0], rewards=("r1", "r2")), HoldCommand(3))
    with pytest.raises(TransformConfigError, match="which one carries the penalty is unknown"):
        step(env, 1.0)
    env = TransformedEnv(CounterEnv(penalties=[1.0, 2.0, 4.0], rewards=("r1", "r2")), HoldCommand(3, reward="sum"))
    out = step(env, 1.0)["next"]
    assert out["r1"].item() == pytest.approx(-(4 + 1) - (3 + 2) - (2 + 4))
    assert out["r2"].item() == out["r1"].item()


def test_an_error_entry_without_its_mask_is_the_last_sub_steps():
    """A default masked entry (``constraint_errors``) whose mask the env does not have is not
    aggregated: the policy step shows its last sub-step's value."""
    out = step(TransformedEnv(CounterEnv(errors=True), HoldCommand(3)), 1.0)["next"]
    assert out["constraint_errors"].tolist() == [3.0, -3.0]
    assert "constraint_active" not in out.keys()


def _buffered_env():
    base = CounterEnv()
    add = AddBuffers()
    env = TransformedEnv(base, Compose(add, HoldCommand(3)))
    env.step(env.reset().set("action", torch.zeros(1, dtype=torch.float64)))  # builds the repeats' env
    base.actions.clear()
    return base, add, env


def test_a_buffer_replaced_between_steps_reaches_every_repeat():
    """A buffer of an earlier transform assigned a new tensor between policy steps is the new one in
    every control step of the next policy step."""
    base, add, env = _buffered_env()
    add.offset = torch.full((1,), 2.0, dtype=torch.float64)
    step(env, 1.0)
    assert [a.item() for a in base.actions] == [3.0] * 3


def test_a_buffer_removed_between_steps_is_gone_from_every_repeat():
    """A buffer deleted from an earlier transform between policy steps is gone from every control step
    of the next policy step, and one registered is there."""
    base, add, env = _buffered_env()
    add.register_buffer("extra", torch.full((1,), 5.0, dtype=torch.float64))
    step(env, 1.0)
    assert [a.item() for a in base.actions] == [6.0] * 3
    base.actions.clear()
    del add.extra
    step(env, 1.0)
    assert [a.item() for a in base.actions] == [1.0] * 3


def test_the_reward_mode_assigned_later_is_checked_as_at_construction():
    hold = HoldCommand(3)
    with pytest.raises(TransformConfigError, match=r"reward must be one of \('last', 'sum'\), got 'mean'"):
        hold.reward = "mean"  # would step as "last", silently
    hold.reward = "sum"
    assert hold.reward == "sum"
    with pytest.raises(TransformConfigError, match=r"reward must be one of \('last', 'sum'\), got 'mean'"):
        HoldCommand(3, reward="mean")
