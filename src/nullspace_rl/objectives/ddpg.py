r"""Actor and critic of the reference DDPG, for :class:`torchrl.objectives.DDPGLoss`.

- Actor: ``obs → Linear(hidden) → LayerNorm → ReLU → Linear(hidden) → LayerNorm → ReLU → Linear(d)
  → tanh``, mapped onto the action box.
- Critic: ``obs → Linear(hidden) → LayerNorm → ReLU``, concatenated with the action, ``→
  Linear(hidden) → LayerNorm → ReLU → Linear(1)``.

The output layers of both are scaled by ``output_init_scale`` at initialisation. The reference lists
this 0.1 scaling for NAF only; the LayerNorm DDPG above is commonly initialised the same way, and we
default to 0.1 for both. Pass 1.0 for PyTorch's default initialisation.

Use with TorchRL's loss and target updater::

    actor, critic = make_ddpg_actor_critic(obs_dim, action_dim, -1.0, 1.0)
    loss = DDPGLoss(actor, critic, delay_actor=True, delay_value=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    updater = make_target_updater(loss, tau=0.001)

Reference training (the trainer's job): Adam with lr 1e-4 for the actor and 1e-3 for the critic.
``DDPGLoss`` bootstraps on ``terminated``, not ``done``, like :class:`~nullspace_rl.objectives.NAFLoss`.
"""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import Actor, ValueOperator

from ._common import (
    Bound,
    ScaleToBounds,
    as_bounds,
    bounded_spec,
    check_positive_int,
    check_real,
    check_trailing_size,
    scale_output_layer_,
)

__all__ = ["DDPGActorNet", "DDPGCriticNet", "make_ddpg_actor_critic"]


def _linear_norm_relu(n_in: int, n_out: int) -> list[nn.Module]:
    return [nn.Linear(n_in, n_out), nn.LayerNorm(n_out), nn.ReLU()]


class DDPGActorNet(nn.Module):
    """``observation [..., obs_dim] -> action [..., action_dim]`` inside ``[action_low, action_high]``."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        action_low: Bound = -1.0,
        action_high: Bound = 1.0,
        *,
        hidden: int = 128,
        output_init_scale: float = 0.1,
    ):
        super().__init__()
        self.obs_dim = check_positive_int(obs_dim, "obs_dim")
        self.action_dim = check_positive_int(action_dim, "action_dim")
        hidden = check_positive_int(hidden, "hidden")
        scale = check_real(output_init_scale, "output_init_scale", low=0.0, low_inclusive=False)
        low, high = as_bounds(action_low, action_high, action_dim)
        self.body = nn.Sequential(*_linear_norm_relu(obs_dim, hidden), *_linear_norm_relu(hidden, hidden))
        self.out = scale_output_layer_(nn.Linear(hidden, action_dim), scale)
        self.to_bounds = ScaleToBounds(low, high)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        check_trailing_size(observation, self.obs_dim, "observation")
        return self.to_bounds(torch.tanh(self.out(self.body(observation))))


class DDPGCriticNet(nn.Module):
    """``(observation, action) -> Q [..., 1]``; the action joins after the first hidden layer."""

    def __init__(self, obs_dim: int, action_dim: int, *, hidden: int = 128, output_init_scale: float = 0.1):
        super().__init__()
        self.obs_dim = check_positive_int(obs_dim, "obs_dim")
        self.action_dim = check_positive_int(action_dim, "action_dim")
        hidden = check_positive_int(hidden, "hidden")
        scale = check_real(output_init_scale, "output_init_scale", low=0.0, low_inclusive=False)
        self.obs_layer = nn.Sequential(*_linear_norm_relu(obs_dim, hidden))
        self.joint_layer = nn.Sequential(*_linear_norm_relu(hidden + action_dim, hidden))
        self.out = scale_output_layer_(nn.Linear(hidden, 1), scale)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        check_trailing_size(observation, self.obs_dim, "observation")
        check_trailing_size(action, self.action_dim, "action")
        h = self.obs_layer(observation)
        return self.out(self.joint_layer(torch.cat([h, action], dim=-1)))


def make_ddpg_actor_critic(
    obs_dim: int,
    action_dim: int,
    action_low: Bound = -1.0,
    action_high: Bound = 1.0,
    hidden: int = 128,
    *,
    output_init_scale: float = 0.1,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    state_action_value_key: NestedKey = "state_action_value",
) -> tuple[Actor, ValueOperator]:
    """The reference DDPG actor and critic as TorchRL modules, ready for ``DDPGLoss(actor, critic)``.

    Returns ``(actor, critic)``: an :class:`~torchrl.modules.Actor` writing ``action_key`` (its spec
    is the action box) and a :class:`~torchrl.modules.ValueOperator` reading ``observation_key`` and
    ``action_key`` and writing ``state_action_value_key`` (rename the loss's key with
    ``loss.set_keys(state_action_value=...)`` if you change it).
    """
    actor_net = DDPGActorNet(
        obs_dim, action_dim, action_low, action_high, hidden=hidden, output_init_scale=output_init_scale
    )
    critic_net = DDPGCriticNet(obs_dim, action_dim, hidden=hidden, output_init_scale=output_init_scale)
    low, high = actor_net.to_bounds.low, actor_net.to_bounds.high
    actor = Actor(actor_net, in_keys=[observation_key], out_keys=[action_key], spec=bounded_spec(low, high))
    critic = ValueOperator(critic_net, in_keys=[observation_key, action_key], out_keys=[state_action_value_key])
    return actor, critic
