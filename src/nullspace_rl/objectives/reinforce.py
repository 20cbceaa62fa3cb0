r"""REINFORCE with Monte-Carlo returns, as in the reference: one update per episode.

.. math::

    \mathcal{L} = \frac1T \Big( -\sum_{t=0}^{T-1} \log \pi(a_t \mid s_t)\, G_t
                 \;-\; c_H \sum_{t=0}^{T-1} \mathcal{H}[\pi(\cdot \mid s_t)] \Big),
    \qquad G_t = \sum_{k \ge t} \gamma^{k-t} r_k \ \text{(within the episode)},

with :math:`\gamma = 0.99` and :math:`c_H = 10^{-4}` in the reference. The reference clips the
gradient norm at 40; that is the trainer's job (``torch.nn.utils.clip_grad_norm_(loss.parameters(),
40)`` between ``backward`` and ``step``), not the loss's.

Why not :class:`torchrl.objectives.ReinforceLoss`: its constructor requires a critic network
(``critic_network=None`` raises ``TypeError``) and every call also computes a critic loss from a
``value_target`` entry, so a critic-free REINFORCE would need a dummy critic and a dummy target;
it has no entropy term; and it averages over all steps of the batch rather than per episode. A
precomputed ``advantage = G_t`` would give the policy-gradient term, but not the rest. So this
module provides :class:`EpisodicReinforceLoss`, which computes :math:`G_t` itself from the
rewards, cutting returns at ``done`` flags (a batch may hold several concatenated episodes), and
normalises each episode's sum by that episode's length, then averages over episodes. For a batch
holding one episode this is exactly the reference's per-episode loss.

Policy (:func:`make_reinforce_policy`): one hidden ReLU layer (reference: 128) giving the mean
:math:`\mu` and the variance :math:`\sigma^2 = \operatorname{softplus}(\cdot)`, a diagonal
**Normal** distribution (:class:`torchrl.modules.IndependentNormal`, log-probabilities summed over
action dimensions). Normal rather than TanhNormal because: it is the reference's distribution; its
entropy is exact (TanhNormal has none in closed form, and the loss has an entropy term); and the
log-probability of a stored action does not go through ``atanh``, which is unstable at the bounds.

The samples are **not** clipped by the policy: the environment clips them (e.g. the null-space
projection transform, which clips its command to the action box by default), and
the loss scores the raw sample, which keeps the gradient estimate unbiased for the clipped-action
objective. Clamping inside the policy would store and score the clamped action; that biases the
estimator, and with the reference's all-negative rewards it pushes μ out of the box and collapses
σ (seen on a one-step test problem: |μ| > 20 and NaN within 100 updates).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
    dispatch,
    set_interaction_type,
)
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor
from torchrl.objectives import LossModule

from ._common import (
    LazyInKeys,
    Bound,
    as_bounds,
    bounded_spec,
    check_gamma,
    check_positive_int,
    check_real,
    check_trailing_size,
    require_entries,
)
from .errors import ObjectiveConfigError

__all__ = [
    "DeterministicActor",
    "EpisodicReinforceLoss",
    "GaussianPolicyNet",
    "discounted_returns",
    "make_reinforce_policy",
]


def discounted_returns(
    reward: torch.Tensor, done: torch.Tensor, gamma: float, *, time_dim: int = -2
) -> torch.Tensor:
    r"""Reward-to-go :math:`G_t = r_t + \gamma (1 - \text{done}_t) G_{t+1}` along ``time_dim``.

    ``reward`` and ``done`` share a shape, TorchRL-style ``[..., T, 1]`` by default (``time_dim=-2``).
    ``done[t]`` marks the last step of an episode, so returns never cross episode boundaries. The
    steps after the last ``done`` of the batch (an unfinished episode) get the discounted sum of the
    rewards available. Returns a tensor of the shape and dtype of ``reward``.
    """
    gamma = check_gamma(gamma)
    if reward.shape != done.shape:
        raise ObjectiveConfigError(
            f"reward and done must have the same shape, got {tuple(reward.shape)} and {tuple(done.shape)}"
        )
    if reward.ndim == 0:
        raise ObjectiveConfigError("reward must have a time dimension")
    if not -reward.ndim <= time_dim < reward.ndim:  # e.g. the default -2 on rewards of shape [T]
        raise ObjectiveConfigError(f"time_dim {time_dim} is not a dimension of reward, shape {tuple(reward.shape)}; "
                                   "rewards are [..., T, 1] by default, pass time_dim=-1 for [..., T]")
    if not reward.is_floating_point():  # the returns would be truncated to integers
        raise ObjectiveConfigError(f"reward must have a floating dtype, got {reward.dtype}")
    r = reward.movedim(time_dim, 0)
    keep = (~done.to(torch.bool)).movedim(time_dim, 0)
    out = torch.empty_like(r)
    if r.shape[0] == 0:  # no step: no return
        return out.movedim(0, time_dim)
    running = torch.zeros_like(r[0])
    for t in range(r.shape[0] - 1, -1, -1):
        # where, not a product with keep: 0 · inf would carry a non-finite return into the episode before
        running = r[t] + gamma * torch.where(keep[t], running, 0.0)
        out[t] = running
    return out.movedim(0, time_dim)


class GaussianPolicyNet(nn.Module):
    r"""``observation -> (loc, scale)``: one hidden ReLU layer, then ``μ`` and ``σ² = softplus(·)``.

    ``scale`` is :math:`\sqrt{\sigma^2 + \text{min\_variance}}`; ``min_variance`` defaults to 0 as in
    the reference and can be raised to keep the scale away from zero.
    """

    def __init__(self, obs_dim: int, action_dim: int, *, hidden: int = 128, min_variance: float = 0.0):
        super().__init__()
        self.obs_dim = check_positive_int(obs_dim, "obs_dim")
        self.action_dim = check_positive_int(action_dim, "action_dim")
        hidden = check_positive_int(hidden, "hidden")
        self.min_variance = check_real(min_variance, "min_variance", low=0.0)
        self.hidden = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.loc_head = nn.Linear(hidden, action_dim)
        self.variance_head = nn.Linear(hidden, action_dim)

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_trailing_size(observation, self.obs_dim, "observation")
        h = self.hidden(observation)
        variance = F.softplus(self.variance_head(h)) + self.min_variance
        return self.loc_head(h), variance.sqrt()


def make_reinforce_policy(
    obs_dim: int,
    action_dim: int,
    action_low: Bound = -1.0,
    action_high: Bound = 1.0,
    hidden: int = 128,
    *,
    min_variance: float = 0.0,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    return_log_prob: bool = False,
) -> ProbabilisticActor:
    """The reference REINFORCE policy as a TorchRL :class:`~torchrl.modules.ProbabilisticActor`.

    Writes ``loc``, ``scale`` and ``action_key``: a sample under ``ExplorationType.RANDOM`` (the
    default), the mean under ``DETERMINISTIC``/``MEAN``. The actor's spec is the action box, but
    actions are not clipped to it: clip in the environment (see the module docstring for why, and
    for the choice of a Normal distribution).
    """
    low, high = as_bounds(action_low, action_high, action_dim)
    net = GaussianPolicyNet(obs_dim, action_dim, hidden=hidden, min_variance=min_variance)
    params = TensorDictModule(net, in_keys=[observation_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        params,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=bounded_spec(low, high),
        safe=False,
        distribution_class=IndependentNormal,
        distribution_kwargs={"tanh_loc": False},
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=return_log_prob,
    )


class DeterministicActor(TensorDictModuleBase):
    """A probabilistic actor that always takes its deterministic action, whatever exploration
    type the caller sets: the mean for :func:`make_reinforce_policy`'s Normal.

    ``actor`` is run under ``set_interaction_type(DETERMINISTIC)``; its parameters are shared, not
    copied, so the wrapper follows the actor's training. ``in_keys``/``out_keys`` are the actor's.
    """

    def __init__(self, actor: ProbabilisticTensorDictSequential):
        if not isinstance(actor, ProbabilisticTensorDictSequential):
            raise ObjectiveConfigError(
                f"actor must be a probabilistic TensorDict actor (e.g. make_reinforce_policy), got {type(actor).__name__}"
            )
        super().__init__()
        self.actor = actor
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with set_interaction_type(InteractionType.DETERMINISTIC):
            return self.actor(tensordict)


class EpisodicReinforceLoss(LazyInKeys, LossModule):
    r"""REINFORCE on whole episodes with Monte-Carlo returns and an entropy bonus (see module docstring).

    Args:
        actor_network: a probabilistic actor (e.g. :func:`make_reinforce_policy`) whose ``get_dist``
            gives a distribution with ``log_prob`` summed over the action dimensions and ``entropy``.

    Keyword Args:
        gamma: discount factor in ``(0, 1]`` (reference: 0.99).
        entropy_coeff: weight :math:`c_H \ge 0` of the entropy bonus (reference: 1e-4).

    Input: a tensordict of shape ``[T]`` (one or more episodes concatenated in time order) or
    ``[B, T]`` (``B`` independent rows, time last), holding the actor's inputs, the ``action``,
    ``("next", reward)`` and ``("next", done)``. If a ``returns`` entry (shape of the reward) is
    present it is used as :math:`G_t`; otherwise :math:`G_t` is computed with
    :func:`discounted_returns` and written there. Padding masks are not supported: every step counts.

    Output: ``loss_actor`` (the policy-gradient term), ``loss_entropy`` (``-c_H`` times the
    normalised entropy sum; their sum is the reference loss), and detached ``entropy`` (mean per
    step), ``return_mean`` (mean :math:`G_0` of the episodes starting in the batch) and
    ``num_episodes``.

    The loss has no value estimator and no target parameters; ``make_value_estimator`` raises.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            action: the action taken. Defaults to the actor's sample key (``"action"`` if it has several).
            reward: read under ``"next"``. Defaults to ``"reward"``.
            done: end of an episode (terminated or truncated), read under ``"next"``. Defaults to ``"done"``.
            returns: where :math:`G_t` is read from, or written to. Defaults to ``"returns"``.
        """

        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        returns: NestedKey = "returns"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = None
    out_keys = ["loss_actor", "loss_entropy", "entropy", "return_mean", "num_episodes"]

    actor_network: ProbabilisticTensorDictSequential
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        *,
        gamma: float = 0.99,
        entropy_coeff: float = 1e-4,
    ) -> None:
        if not hasattr(actor_network, "get_dist"):
            raise ObjectiveConfigError(
                f"actor_network must be a probabilistic actor with get_dist, got {type(actor_network).__name__}"
            )
        self._in_keys = None
        super().__init__()
        self.gamma = check_gamma(gamma)
        self.entropy_coeff = check_real(entropy_coeff, "entropy_coeff", low=0.0)
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        sample_keys = list(getattr(actor_network, "dist_sample_keys", None) or [])
        if len(sample_keys) == 1:  # start from the actor's own action key; set_keys may rename it
            self.tensor_keys.action = sample_keys[0]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def _set_in_keys(self):
        keys = {
            *(unravel_key(k) for k in self.actor_network.in_keys),
            unravel_key(self.tensor_keys.action),
            unravel_key(("next", self.tensor_keys.reward)),
            unravel_key(("next", self.tensor_keys.done)),
        }
        self._in_keys = sorted(keys, key=str)

    def make_value_estimator(self, value_type=None, **hyperparams):
        raise NotImplementedError(
            "EpisodicReinforceLoss uses Monte-Carlo returns (discounted_returns) and has no value estimator"
        )

    @staticmethod
    def _step_weights(done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        """Per-step weights ``1 / (N · T_episode)``, a mask of episode starts, and ``N``.

        ``done`` has the batch shape, time last; every row starts a new episode.
        """
        start = torch.ones_like(done)
        start[..., 1:] = done[..., :-1]
        episode = torch.cumsum(start.flatten().long(), 0) - 1
        counts = torch.bincount(episode)
        n_episodes = counts.numel()
        weights = 1.0 / (counts[episode].to(torch.get_default_dtype()) * n_episodes)
        return weights.view(done.shape), start, n_episodes

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes the REINFORCE loss terms from one or more whole episodes."""
        if tensordict.ndim not in (1, 2):
            raise ObjectiveConfigError(
                "EpisodicReinforceLoss expects a tensordict of shape [T] or [B, T], "
                f"got {tuple(tensordict.batch_size)}"
            )
        if tensordict.batch_size.numel() == 0:  # (TensorDict.numel() is at least 1)
            raise ObjectiveConfigError(f"EpisodicReinforceLoss got an empty tensordict, "
                                       f"batch size {tuple(tensordict.batch_size)}")
        keys = self.tensor_keys
        require_entries(tensordict, self.in_keys, "EpisodicReinforceLoss")
        reward = tensordict.get(("next", keys.reward))
        done = tensordict.get(("next", keys.done))
        returns = tensordict.get(keys.returns, None)
        if returns is None:
            returns = discounted_returns(reward, done, self.gamma, time_dim=tensordict.ndim - 1)
            tensordict.set(keys.returns, returns)
        elif returns.shape != reward.shape:
            raise ObjectiveConfigError(
                f"returns entry {keys.returns!r} has shape {tuple(returns.shape)}, "
                f"the reward {tuple(reward.shape)}"
            )

        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self.actor_network.get_dist(tensordict)
        action = tensordict.get(keys.action)
        log_prob = dist.log_prob(action)
        entropy = dist.entropy()
        batch = tensordict.batch_size
        if log_prob.shape != batch or entropy.shape != batch:
            raise ObjectiveConfigError(
                f"the actor's distribution must give one log-probability and entropy per step (shape "
                f"{tuple(batch)}), got {tuple(log_prob.shape)} and {tuple(entropy.shape)}; use a distribution "
                f"that sums over action dimensions, e.g. IndependentNormal"
            )
        g = returns.reshape(batch).to(log_prob.dtype).detach()
        weights, start, n_episodes = self._step_weights(done.reshape(batch).to(torch.bool))
        weights = weights.to(log_prob.dtype)
        loss_actor = -(weights * log_prob * g).sum()
        loss_entropy = -self.entropy_coeff * (weights * entropy).sum()
        out = TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_entropy": loss_entropy,
                "entropy": entropy.detach().mean(),
                "return_mean": g[start].mean(),
                "num_episodes": torch.tensor(n_episodes),
            },
            batch_size=[],
        )
        self._clear_weakrefs(tensordict, out, "actor_network_params")
        return out
