"""REINFORCE's reference defaults and min_variance; the toward_goal policy's bound."""

import math
from types import SimpleNamespace

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from nullspace_rl.objectives import EpisodicReinforceLoss, make_reinforce_policy
from nullspace_rl.policies import load_policy


def test_reinforce_loss_defaults_are_the_reference_gamma_and_entropy_coefficient():
    """Defaults γ = 0.99, c_H = 1e-4: loss_entropy = −1e-4 · mean entropy of a one-episode batch and
    G_0 = Σ 0.99^t r_t, written out by hand."""
    torch.manual_seed(0)
    policy = make_reinforce_policy(2, 2, hidden=8)
    loss = EpisodicReinforceLoss(policy)
    rewards = [1.0, -2.0, 0.5, 3.0]
    n = len(rewards)
    with torch.no_grad():
        td = policy(TensorDict({"observation": torch.randn(n, 2)}, [n]))
    variance = td["scale"] ** 2
    td = td.exclude("loc", "scale")
    td["next"] = TensorDict({"reward": torch.tensor(rewards).unsqueeze(-1),
                             "done": torch.tensor([False, False, False, True]).unsqueeze(-1)}, [n])
    out = loss(td)
    entropy = (0.5 * torch.log(2 * math.pi * math.e * variance)).sum(-1)  # Normal entropy, summed over dims
    torch.testing.assert_close(out["loss_entropy"], -1e-4 * entropy.mean())
    g0 = sum(0.99 ** t * r for t, r in enumerate(rewards))
    torch.testing.assert_close(out["return_mean"], torch.tensor(g0))


def test_min_variance_is_added_to_the_softplus_variance():
    torch.manual_seed(0)
    policy = make_reinforce_policy(3, 2, hidden=16, min_variance=0.25)
    net = policy.module[0].module
    obs = torch.randn(32, 3)
    td = policy(TensorDict({"observation": obs}, [32]))
    with torch.no_grad():
        expected = F.softplus(net.variance_head(net.hidden(obs))) + 0.25
    torch.testing.assert_close(td["scale"] ** 2, expected)
    assert (td["scale"] >= 0.5).all()


def test_toward_goal_commands_the_action_bound_toward_the_goal():
    """An env whose action box is [−0.4, 0.4]²: the command is 0.4 · (g − p)/‖g − p‖."""
    env = SimpleNamespace(
        action_spec=Bounded(low=-0.4, high=0.4, shape=(2,), dtype=torch.float32),
        observation_spec=Composite(goal_error=Unbounded(shape=(2,), dtype=torch.float64)),
    )
    policy = load_policy("toward_goal", env)
    goal_error = torch.tensor([[3.0, -4.0], [0.0, 0.2]], dtype=torch.float64)  # p − g
    a = policy(TensorDict({"goal_error": goal_error}, [2]))["action"]
    assert a.dtype == torch.float32
    torch.testing.assert_close(a, torch.tensor([[-0.24, 0.32], [0.0, -0.4]]))
