"""DDPG: the reference actor and critic, consumed by TorchRL's DDPGLoss, learn a one-step problem."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import DDPGLoss, ValueEstimators

from nullspace_rl.objectives import (
    DDPGActorNet,
    DDPGCriticNet,
    ObjectiveConfigError,
    check_finite_losses,
    make_ddpg_actor_critic,
    make_target_updater,
)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def one_step_batch(g, n=128):
    """Reward -(a + s)^2 for random s in [-0.8, 0.8] and random a in [-1, 1]; every step terminates."""
    s = torch.rand(n, 1, generator=g) * 1.6 - 0.8
    a = torch.rand(n, 1, generator=g) * 2 - 1
    flag = torch.ones(n, 1, dtype=torch.bool)
    return TensorDict(
        {"observation": s, "action": a,
         "next": {"observation": s, "reward": -(a + s) ** 2, "done": flag, "terminated": flag.clone()}},
        [n],
    )


def test_architecture_matches_the_reference():
    actor, critic = make_ddpg_actor_critic(5, 2, [-1.0, 0.0], [1.0, 2.0], hidden=128)
    a_net, c_net = actor.module, critic.module
    assert isinstance(a_net, DDPGActorNet) and isinstance(c_net, DDPGCriticNet)
    kinds = [type(m).__name__ for m in a_net.body]
    assert kinds == ["Linear", "LayerNorm", "ReLU"] * 2
    assert [m.out_features for m in a_net.body if isinstance(m, torch.nn.Linear)] == [128, 128]
    assert c_net.obs_layer[0].in_features == 5 and c_net.joint_layer[0].in_features == 128 + 2
    assert isinstance(c_net.joint_layer[1], torch.nn.LayerNorm) and c_net.out.out_features == 1
    td = actor(TensorDict({"observation": torch.randn(64, 5) * 100}, [64]))
    low, high = torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 2.0])
    assert ((td["action"] >= low) & (td["action"] <= high)).all()
    assert critic(td)["state_action_value"].shape == (64, 1)
    assert torch.equal(actor.spec["action"].space.low, low)


def test_output_layers_are_scaled_at_initialisation():
    torch.manual_seed(0)
    scaled, _ = make_ddpg_actor_critic(3, 2, output_init_scale=0.1)
    torch.manual_seed(0)
    default, _ = make_ddpg_actor_critic(3, 2, output_init_scale=1.0)
    torch.testing.assert_close(scaled.module.out.weight, 0.1 * default.module.out.weight)


def test_ddpg_loss_accepts_the_modules_and_bootstraps_on_terminated():
    torch.manual_seed(0)
    actor, critic = make_ddpg_actor_critic(3, 2)
    loss = DDPGLoss(actor, critic, delay_actor=True, delay_value=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    updater = make_target_updater(loss, tau=0.001)
    td = TensorDict(
        {"observation": torch.randn(4, 3), "action": torch.rand(4, 2) * 2 - 1,
         "next": {"observation": torch.randn(4, 3), "reward": torch.randn(4, 1),
                  "done": torch.tensor([[False], [True], [True], [False]]),
                  "terminated": torch.tensor([[False], [False], [True], [False]])}},
        [4],
    )
    out = check_finite_losses(loss(td))
    (out["loss_actor"] + out["loss_value"]).backward()
    assert all(p.grad is not None for p in actor.parameters())
    assert all(p.grad is not None for p in critic.parameters())
    with torch.no_grad():
        nxt = td["next"].clone()
        q_next = critic(actor(nxt))["state_action_value"].squeeze(-1)
    keep = torch.tensor([1.0, 1.0, 0.0, 1.0])
    torch.testing.assert_close(out["target_value"], td["next", "reward"].squeeze(-1) + 0.9 * keep * q_next)
    updater.step()


def test_ddpg_learns_a_one_step_contextual_problem():
    """The actor moves from a(s) ≈ 0 (mean error 0.4) to a*(s) = -s, learning from random off-policy transitions.

    DDPG's greedy action is only as good as the critic's argmax; with this budget (300 steps) the
    worst state is typically 0.07-0.09 off (up to 0.15 over other seeds), so the bound is on the mean
    error (< 0.1) with a looser bound on the worst state.
    """
    torch.manual_seed(0)
    actor, critic = make_ddpg_actor_critic(1, 1, -1.0, 1.0, hidden=64)
    loss = DDPGLoss(actor, critic, delay_actor=True, delay_value=True)
    updater = make_target_updater(loss, tau=0.001)
    actor_optim = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=3e-3)
    critic_optim = torch.optim.Adam(loss.value_network_params.values(True, True), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    s = torch.linspace(-0.8, 0.8, 17).unsqueeze(-1)
    probe = TensorDict({"observation": s}, [17])
    with torch.no_grad():
        initial_error = (actor(probe.clone())["action"] + s).abs().mean()
    for _ in range(300):
        out = check_finite_losses(loss(one_step_batch(g, 256)))
        actor_optim.zero_grad()
        critic_optim.zero_grad()
        (out["loss_actor"] + out["loss_value"]).backward()
        actor_optim.step()
        critic_optim.step()
        updater.step()
    with torch.no_grad():
        error = (actor(probe.clone())["action"] + s).abs()
    assert initial_error > 0.3
    assert error.mean() < 0.1 and error.max() < 0.2


def test_bad_dimensions():
    with pytest.raises(ObjectiveConfigError, match="obs_dim"):
        make_ddpg_actor_critic(0, 2)
    with pytest.raises(ObjectiveConfigError, match="action_dim"):
        make_ddpg_actor_critic(3, -1)
    with pytest.raises(ObjectiveConfigError, match="action_low"):
        make_ddpg_actor_critic(3, 2, [-1.0, -1.0, -1.0], 1.0)
    with pytest.raises(ObjectiveConfigError, match="below"):
        make_ddpg_actor_critic(3, 2, 1.0, 1.0)
    actor, critic = make_ddpg_actor_critic(3, 2)
    with pytest.raises(ObjectiveConfigError, match="observation"):
        actor(TensorDict({"observation": torch.randn(4, 5)}, [4]))
    with pytest.raises(ObjectiveConfigError, match="action"):
        critic(TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 3)}, [4]))
