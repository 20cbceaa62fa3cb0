"""``policy.pt``: the greedy policy saved by :func:`save_policy` is rebuilt by :func:`load_actor` for an
env of the same observation and action sizes and acts as the saved one did; other files are refused."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from nullspace_rl.training.agents import make_agent
from nullspace_rl.training.checkpoint import CheckpointError, load_actor, save_policy

OBS, ACT = 3, 2
SPEC = Bounded(-torch.ones(ACT), torch.ones(ACT), shape=(ACT,))
SCHEDULE = {"noise_scale": 0.5, "noise_scale_end": 0.1, "exploration_end": 10}
ALGOS = {
    "naf": dict(name="naf", gamma=0.99, tau=0.01, lr=1e-3, hidden=8, num_hidden_layers=2, output_init_scale=0.1,
                diag_offset=1e-3, batch_size=4, buffer_size=100,
                store_violating=True, updates_per_episode=1, grad_clip=0.0, input_norm="none",
                noise=dict(theta=0.15, sigma=0.2, dt=1.0)),
    "ddpg": dict(name="ddpg", gamma=0.99, tau=0.01, actor_lr=1e-3, critic_lr=1e-3, hidden=8, output_init_scale=0.1,
                 batch_size=4,
                 buffer_size=100, store_violating=True, updates_per_episode=1, grad_clip=0.0,
                 noise=dict(theta=0.15, sigma=0.2, dt=1.0)),
    "reinforce": dict(name="reinforce", gamma=0.99, lr=1e-3, hidden=8, min_variance=0.0, entropy_coeff=0.0,
                      grad_clip=0.0),
}


def _env(obs=OBS, act=ACT, bound=1.0):
    return SimpleNamespace(observation_spec=Composite(observation=Unbounded(shape=(obs,))),
                           action_spec=Bounded(-bound * torch.ones(act), bound * torch.ones(act), shape=(act,)))


def _act(policy, obs):
    return policy(TensorDict({"observation": obs.clone()}, [obs.shape[0]]))["action"]


@pytest.mark.parametrize("algo", ["naf", "ddpg", "reinforce"])
def test_a_saved_policy_loads_and_acts_as_the_greedy_policy_did(tmp_path, algo):
    torch.manual_seed(0)
    agent = make_agent(ALGOS[algo], OBS, SPEC, SCHEDULE)
    with torch.no_grad():  # weights that differ from a fresh network's
        for p in agent.greedy.parameters():
            p.add_(0.3 * torch.randn_like(p))
    save_policy(tmp_path / "policy.pt", algo, agent, OBS, SPEC, hidden=8)
    actor = load_actor(tmp_path / "policy.pt", _env())
    obs = torch.randn(4, OBS)
    with torch.no_grad():
        torch.testing.assert_close(_act(actor, obs), _act(agent.greedy, obs))
    state = torch.load(tmp_path / "policy.pt", weights_only=True)
    assert (state["algo"], state["obs_dim"], state["action_dim"], state["hidden"]) == (algo, OBS, ACT, 8)


def test_a_naf_policy_of_another_depth_loads_with_its_own_depth(tmp_path):
    """``algo.num_hidden_layers=3``: the file records the depth and the loaded torso has three layers;
    a file saved before it recorded the depth loads with the two layers every run then had."""
    agent = make_agent({**ALGOS["naf"], "num_hidden_layers": 3}, OBS, SPEC, SCHEDULE)
    save_policy(tmp_path / "policy.pt", "naf", agent, OBS, SPEC, hidden=8, num_hidden_layers=3)
    actor = load_actor(tmp_path / "policy.pt", _env())
    obs = torch.randn(4, OBS)
    with torch.no_grad():
        torch.testing.assert_close(_act(actor, obs), _act(agent.greedy, obs))
    older = make_agent(ALGOS["naf"], OBS, SPEC, SCHEDULE)
    save_policy(tmp_path / "older.pt", "naf", older, OBS, SPEC, hidden=8)
    assert "num_hidden_layers" not in torch.load(tmp_path / "older.pt", weights_only=True)
    with torch.no_grad():
        torch.testing.assert_close(_act(load_actor(tmp_path / "older.pt", _env()), obs), _act(older.greedy, obs))


@pytest.mark.parametrize("obs, act", [(OBS + 1, ACT), (OBS, ACT + 1)])
def test_a_policy_for_other_sizes_is_refused_naming_both(tmp_path, obs, act):
    agent = make_agent(ALGOS["naf"], OBS, SPEC, SCHEDULE)
    save_policy(tmp_path / "policy.pt", "naf", agent, OBS, SPEC, hidden=8)
    with pytest.raises(CheckpointError, match=rf"sizes {OBS}/{ACT}, the env has {obs}/{act}"):
        load_actor(tmp_path / "policy.pt", _env(obs, act))


def test_a_policy_for_other_action_bounds_is_refused_naming_both(tmp_path):
    """Trained with ``safety.command_bound=2``: on an env bounded at 1 its commands would be clipped."""
    wide = Bounded(-2 * torch.ones(ACT), 2 * torch.ones(ACT), shape=(ACT,))
    agent = make_agent(ALGOS["ddpg"], OBS, wide, SCHEDULE)
    save_policy(tmp_path / "policy.pt", "ddpg", agent, OBS, wide, hidden=8)
    with pytest.raises(CheckpointError, match=r"action bounds \[-2.0, -2.0\] .. \[2.0, 2.0\], the env's are "
                                              r"\[-1.0, -1.0\] .. \[1.0, 1.0\] \(safety.command_bound\)"):
        load_actor(tmp_path / "policy.pt", _env())
    assert load_actor(tmp_path / "policy.pt", _env(bound=2.0)) is not None


def test_a_file_that_is_not_a_policy_is_refused(tmp_path):
    torch.save({"format": "nullspace_rl.checkpoint/1"}, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match=r"not a nullspace_rl.policy/1 policy file"):
        load_actor(tmp_path / "x.pt", _env())
    torch.save([1, 2], tmp_path / "y.pt")
    with pytest.raises(CheckpointError, match=r"not a nullspace_rl.policy/1 policy file"):
        load_actor(tmp_path / "y.pt", _env())


def test_a_policy_of_an_unknown_algorithm_is_refused(tmp_path):
    agent = make_agent(ALGOS["naf"], OBS, SPEC, SCHEDULE)
    save_policy(tmp_path / "policy.pt", "sac", agent, OBS, SPEC, hidden=8)
    with pytest.raises(CheckpointError, match=r"unknown algorithm 'sac'"):
        load_actor(tmp_path / "policy.pt", _env())


class _Opaque:
    """An object that is neither a tensor nor a plain container."""


def test_a_policy_file_holding_arbitrary_objects_is_refused_as_unreadable(tmp_path):
    """Policies are loaded with ``weights_only=True``: a pickled object of another class is not
    unpickled but refused, naming the file."""
    torch.save({"format": "nullspace_rl.policy/1", "obs_dim": OBS, "action_dim": ACT, "extra": _Opaque()},
               tmp_path / "policy.pt")
    with pytest.raises(CheckpointError, match=r"policy.pt: unreadable"):
        load_actor(tmp_path / "policy.pt", _env())
