r"""Normalized Advantage Functions (Gu et al. 2016, "Continuous Deep Q-Learning with Model-based Acceleration").

The Q-function is quadratic in the action, so its maximiser is known in closed form:

.. math::

    Q(s, a) = V(s) - \tfrac12 (a - \mu(s))^\top P(s) (a - \mu(s)), \qquad P(s) = L(s) L(s)^\top,

with :math:`L(s)` lower triangular, :math:`L_{ii} = \exp(\ell_{ii}(s)) + \lambda` (so
:math:`\det P \ge \lambda^{2d} > 0`) and :math:`\mu(s)` the greedy action (a tanh output mapped
onto the action box). The quadratic term is computed as :math:`\lVert L^\top (a - \mu)\rVert^2`,
a sum of squares, so :math:`Q(s, a) \le V(s)` holds in floating point as well, and ``P`` never
needs to be formed or inverted.

Pieces:

- :class:`NAFHeads` -- plain ``nn.Module``: shared torso (reference: 2 × 128 tanh) and the
  heads ``V``, ``μ``, ``L`` (output layers scaled by 0.1 at initialisation); optionally a batch
  normalization of the observation in front of the torso (``input_norm="batch"``).
- :class:`NAFQValueNetwork` -- the TensorDict module around the heads. It reads ``observation``
  and, when present, ``action``; it writes ``state_value``, ``loc`` (μ), ``precision_tril`` (L)
  and, when the action is present, ``state_action_value``. Without an action only ``V``, ``μ``,
  ``L`` are written.
- :meth:`NAFQValueNetwork.greedy_actor` -- a TorchRL :class:`~torchrl.modules.Actor` that
  writes ``μ(s)`` to ``action``, sharing the parameters, for exploration (e.g. followed by
  :class:`~torchrl.modules.OrnsteinUhlenbeckProcessModule`) and evaluation.
- :meth:`NAFQValueNetwork.state_value_network` -- the module writing ``V(s)`` alone, sharing the
  parameters: the network of the loss's TD target, which needs neither ``μ`` nor ``L``.
- :class:`NAFLoss` -- TD regression of ``Q(s, a)`` on ``r + γ (1 - terminated) V_target(s')``.
- :func:`make_naf_network` -- the reference network from plain numbers.

Training as in the reference (the trainer's job, not the loss's): Adam, lr 1e-3, gradient-norm
clip 1, ``SoftUpdate(loss, tau=0.001)`` (see :func:`~nullspace_rl.objectives.make_target_updater`)
after each gradient step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.modules import Actor
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators, dispatch_value_estimator, distance_loss

from ._common import (
    LazyInKeys,
    Bound,
    ScaleToBounds,
    as_bounds,
    bounded_spec,
    check_gamma,
    check_positive_int,
    check_real,
    check_trailing_size,
    require_entries,
    require_finite,
    scale_output_layer_,
)
from .errors import ObjectiveConfigError
from .normalization import make_input_norm

__all__ = ["NAFHeads", "NAFLoss", "NAFQValueNetwork", "NAFStateValue", "make_naf_network", "naf_q_value"]


def naf_q_value(
    state_value: torch.Tensor, loc: torch.Tensor, precision_tril: torch.Tensor, action: torch.Tensor
) -> torch.Tensor:
    r""":math:`Q = V - \tfrac12 \lVert L^\top (a - \mu)\rVert^2 = V - \tfrac12 (a-\mu)^\top L L^\top (a-\mu)`.

    Shapes: ``state_value`` ``[..., 1]``, ``loc`` and ``action`` ``[..., d]``, ``precision_tril``
    ``[..., d, d]``; returns ``[..., 1]``.
    """
    delta = action - loc
    projected = (precision_tril * delta.unsqueeze(-1)).sum(-2)  # (L^T delta)_j = sum_i L_ij delta_i
    return state_value - 0.5 * projected.pow(2).sum(-1, keepdim=True)


class NAFHeads(nn.Module):
    r"""Shared torso and the three NAF heads; ``forward(observation) -> (V, μ, L)``.

    Args:
        obs_dim, action_dim: sizes of the observation and of the action.
        action_low, action_high: the action box; ``μ = c + h·tanh(·)`` maps onto it.
        hidden: width of every hidden layer (reference: 128).
        num_hidden_layers: number of hidden layers (reference: 2).
        activation: hidden activation class (reference: :class:`torch.nn.Tanh`).
        output_init_scale: factor applied to the default initialisation of the three output
            layers (reference: 0.1), which starts μ near the box centre and ``P`` near ``I``.
        diag_offset: :math:`\lambda` added to the exponentiated diagonal of ``L``, keeping ``P``
            positive definite when :math:`\exp(\ell_{ii})` underflows. The reference adds "a small
            λI" without recording the value; 1e-3 is our default. 0 is accepted and gives the plain
            exponential, with which an underflowing diagonal leaves ``P`` singular.
        input_norm: ``"none"`` (default: the plain network) or ``"batch"``: an
            :class:`~nullspace_rl.objectives.normalization.ObservationBatchNorm` on the observation
            before the torso, as in the NAF network of the implementation linked from the paper
            (and in the experiments, ``conf/algo/naf.yaml``). With it the module's mode matters:
            ``train()`` normalizes with each batch's statistics (for the loss; batches of at least
            2), ``eval()`` with the running ones (for acting).

    Output shapes for an observation ``[..., obs_dim]``: ``V`` ``[..., 1]``, ``μ``
    ``[..., action_dim]``, ``L`` ``[..., action_dim, action_dim]``. The ``L`` head has
    ``d(d+1)/2`` outputs, one per lower-triangular entry (the same map as ``d²`` outputs with the
    upper triangle masked away).
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        action_low: Bound = -1.0,
        action_high: Bound = 1.0,
        *,
        hidden: int = 128,
        num_hidden_layers: int = 2,
        activation: type[nn.Module] = nn.Tanh,
        output_init_scale: float = 0.1,
        diag_offset: float = 1e-3,
        input_norm: str = "none",
    ):
        super().__init__()
        self.obs_dim = check_positive_int(obs_dim, "obs_dim")
        self.action_dim = check_positive_int(action_dim, "action_dim")
        hidden = check_positive_int(hidden, "hidden")
        check_positive_int(num_hidden_layers, "num_hidden_layers")
        output_init_scale = check_real(output_init_scale, "output_init_scale", low=0.0, low_inclusive=False)
        self.diag_offset = check_real(diag_offset, "diag_offset", low=0.0)
        low, high = as_bounds(action_low, action_high, action_dim)

        self.input_norm = make_input_norm(input_norm, self.obs_dim)
        layers: list[nn.Module] = []
        width = obs_dim
        for _ in range(num_hidden_layers):
            layers += [nn.Linear(width, hidden), activation()]
            width = hidden
        self.torso = nn.Sequential(*layers)
        self.value_head = scale_output_layer_(nn.Linear(hidden, 1), output_init_scale)
        self.loc_head = scale_output_layer_(nn.Linear(hidden, action_dim), output_init_scale)
        n_tril = action_dim * (action_dim + 1) // 2
        self.tril_head = scale_output_layer_(nn.Linear(hidden, n_tril), output_init_scale)
        self.to_bounds = ScaleToBounds(low, high)
        rows, cols = torch.tril_indices(action_dim, action_dim)
        self.register_buffer("_tril_rows", rows, persistent=False)
        self.register_buffer("_tril_cols", cols, persistent=False)

    @property
    def action_low(self) -> torch.Tensor:
        return self.to_bounds.low

    @property
    def action_high(self) -> torch.Tensor:
        return self.to_bounds.high

    def _features(self, observation: torch.Tensor) -> torch.Tensor:
        check_trailing_size(observation, self.obs_dim, "observation")
        return self.torso(self.input_norm(observation))

    def greedy_action(self, observation: torch.Tensor) -> torch.Tensor:
        """``μ(s)``, the maximiser of ``Q(s, ·)``, inside the action box."""
        return self.to_bounds(torch.tanh(self.loc_head(self._features(observation))))

    def state_value(self, observation: torch.Tensor) -> torch.Tensor:
        """``V(s) = max_a Q(s, a)``, ``[..., 1]``: the ``V`` of :meth:`forward`, without ``μ`` and ``L``."""
        return self.value_head(self._features(observation))

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        h = self._features(observation)
        value = self.value_head(h)
        loc = self.to_bounds(torch.tanh(self.loc_head(h)))
        entries = self.tril_head(h)
        d = self.action_dim
        raw = entries.new_zeros(*entries.shape[:-1], d, d)
        raw[..., self._tril_rows, self._tril_cols] = entries
        diagonal = raw.diagonal(dim1=-2, dim2=-1).exp() + self.diag_offset
        tril = torch.tril(raw, diagonal=-1) + torch.diag_embed(diagonal)
        return value, loc, tril


class _GreedyAction(nn.Module):
    """``observation -> μ(observation)`` of the wrapped heads (parameters shared, not copied)."""

    def __init__(self, heads: NAFHeads):
        super().__init__()
        self.heads = heads

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.heads.greedy_action(observation)


def _observation(tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
    """The entry ``key`` of ``tensordict``; a KeyError naming it when it is missing."""
    observation = tensordict.get(key, None)
    if observation is None:
        raise KeyError(f"the NAF network reads the observation from {key!r}, which the tensordict does not hold")
    return observation


class NAFStateValue(TensorDictModuleBase):
    """TensorDict module writing ``V(observation)`` of the wrapped heads to ``state_value_key``
    (parameters shared, not copied, under the same names as in :class:`NAFQValueNetwork`, so that
    the loss's target parameters apply to it). Built by :meth:`NAFQValueNetwork.state_value_network`."""

    def __init__(self, heads: NAFHeads, observation_key: NestedKey, state_value_key: NestedKey):
        if not isinstance(heads, NAFHeads):
            raise ObjectiveConfigError(f"heads must be a NAFHeads module, got {type(heads).__name__}")
        super().__init__()
        self.heads = heads
        self.in_keys = [unravel_key(observation_key)]
        self.out_keys = [unravel_key(state_value_key)]

    @dispatch(auto_batch_size=False)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.heads.state_value(_observation(tensordict, self.in_keys[0])))
        return tensordict


class NAFQValueNetwork(TensorDictModuleBase):
    """TensorDict module around :class:`NAFHeads`.

    Reads ``observation_key`` and, if present, ``action_key``. Writes ``state_value_key`` (V,
    ``[..., 1]``), ``loc_key`` (μ), ``precision_tril_key`` (L) and, only when the action is present,
    ``state_action_value_key`` (Q, ``[..., 1]``). TD targets need ``V`` alone:
    :meth:`state_value_network` computes it on the same parameters without ``μ`` and ``L``.

    Args:
        heads: the torch module computing ``(V, μ, L)``.
        observation_key, action_key, state_value_key, loc_key, precision_tril_key,
        state_action_value_key: tensordict keys (defaults: ``"observation"``, ``"action"``,
            ``"state_value"``, ``"loc"``, ``"precision_tril"``, ``"state_action_value"``).
    """

    def __init__(
        self,
        heads: NAFHeads,
        *,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        state_value_key: NestedKey = "state_value",
        loc_key: NestedKey = "loc",
        precision_tril_key: NestedKey = "precision_tril",
        state_action_value_key: NestedKey = "state_action_value",
    ):
        if not isinstance(heads, NAFHeads):
            raise ObjectiveConfigError(f"heads must be a NAFHeads module, got {type(heads).__name__}")
        super().__init__()
        self.heads = heads
        self.observation_key = unravel_key(observation_key)
        self.action_key = unravel_key(action_key)
        self.state_value_key = unravel_key(state_value_key)
        self.loc_key = unravel_key(loc_key)
        self.precision_tril_key = unravel_key(precision_tril_key)
        self.state_action_value_key = unravel_key(state_action_value_key)
        keys = [self.state_value_key, self.loc_key, self.precision_tril_key, self.state_action_value_key]
        inputs = {self.observation_key, self.action_key}
        if len(set(keys)) != len(keys) or len(inputs) != 2 or set(keys) & inputs:
            raise ObjectiveConfigError(f"the network's keys must be distinct, got inputs "
                                       f"{[self.observation_key, self.action_key]} and outputs {keys}")
        self.in_keys = [self.observation_key, self.action_key]
        self.out_keys = keys

    @property
    def obs_dim(self) -> int:
        return self.heads.obs_dim

    @property
    def action_dim(self) -> int:
        return self.heads.action_dim

    @dispatch(auto_batch_size=False)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        value, loc, tril = self.heads(_observation(tensordict, self.observation_key))
        tensordict.set(self.state_value_key, value)
        tensordict.set(self.loc_key, loc)
        tensordict.set(self.precision_tril_key, tril)
        action = tensordict.get(self.action_key, None)
        if action is not None:
            check_trailing_size(action, self.action_dim, f"action {self.action_key!r}")
            tensordict.set(self.state_action_value_key, naf_q_value(value, loc, tril, action))
        return tensordict

    def greedy_actor(self) -> Actor:
        """A TorchRL :class:`~torchrl.modules.Actor` writing ``μ(observation)`` to ``action_key``.

        It shares the parameters of this network (an optimiser stepping the loss moves the actor
        too) and carries the action box as its spec, so it can be followed by an exploration
        module, e.g. ``TensorDictSequential(actor, OrnsteinUhlenbeckProcessModule(spec=actor.spec,
        theta=0.15, sigma=0.2, dt=1.0))`` as in the reference (TorchRL's default ``dt=0.01`` would
        scale the noise's steps down by 10).
        """
        return Actor(
            _GreedyAction(self.heads),
            in_keys=[self.observation_key],
            out_keys=[self.action_key],
            spec=bounded_spec(self.heads.action_low, self.heads.action_high),
        )

    def state_value_network(self) -> NAFStateValue:
        """A module writing ``V(observation)`` alone to ``state_value_key``, sharing the parameters:
        bit for bit the ``state_value`` this network writes, without computing ``μ`` and ``L``."""
        return NAFStateValue(self.heads, self.observation_key, self.state_value_key)


def make_naf_network(
    obs_dim: int,
    action_dim: int,
    action_low: Bound = -1.0,
    action_high: Bound = 1.0,
    hidden: int = 128,
    *,
    num_hidden_layers: int = 2,
    output_init_scale: float = 0.1,
    diag_offset: float = 1e-3,
    input_norm: str = "none",
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
) -> NAFQValueNetwork:
    """The reference NAF Q-network: 2 × ``hidden`` tanh torso, heads V, μ (tanh, scaled to the box), L.

    Defaults equal the recorded reference except ``diag_offset`` (value not recorded there); the
    linked implementation also batch-normalizes the observation (``input_norm="batch"``), see
    :class:`NAFHeads`. Use ``.greedy_actor()`` on the result for the policy.
    """
    heads = NAFHeads(
        obs_dim,
        action_dim,
        action_low,
        action_high,
        hidden=hidden,
        num_hidden_layers=num_hidden_layers,
        output_init_scale=output_init_scale,
        diag_offset=diag_offset,
        input_norm=input_norm,
    )
    return NAFQValueNetwork(heads, observation_key=observation_key, action_key=action_key)


class NAFLoss(LazyInKeys, LossModule):
    r"""NAF loss: regression of :math:`Q(s, a)` on the one-step target
    :math:`y = r + \gamma (1 - \text{terminated}) V_{target}(s')`.

    ``terminated`` (not ``done``) decides whether to bootstrap: an episode cut by a time limit
    (``done`` and not ``terminated``) still bootstraps from :math:`V_{target}(s')`. The target uses
    a separate copy of the parameters (``target_value_network_params``) when ``delay_value=True``,
    to be moved by :class:`torchrl.objectives.SoftUpdate` (reference: ``tau=0.001``).

    Args:
        value_network: a :class:`NAFQValueNetwork`.

    Keyword Args:
        gamma: discount factor in ``(0, 1]`` (reference: 0.99); ``make_value_estimator(gamma=...)``
            replaces it.
        loss_function: ``"l2"`` (reference: MSE), ``"smooth_l1"`` or ``"l1"``.
        delay_value: keep target parameters for ``V_target`` (reference: ``True``). With ``False``
            the target uses the current parameters, detached.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        use_prioritized_weights: as in TorchRL losses: weight the per-sample loss with the
            ``priority_weight`` entry when it is present (``"auto"``, default, or ``True``), or
            ignore it (``False``); anything else is refused.

    Input entries (keys settable with :meth:`set_keys`): the network's observation and the
    ``action``; ``("next", reward)``, ``("next", done)``, ``("next", terminated)`` and the next
    observation, all required: a missing one is a ``KeyError`` naming it, a NaN or an infinity in
    either observation, the action or the reward a
    :class:`~nullspace_rl.objectives.NonFiniteLossError` naming it, raised before the network runs
    (so a batch-normalizing network's statistics are left as they were).
    Writes ``td_error`` (squared TD error, for prioritised replay) into the input.

    Output: ``loss_value`` and detached diagnostics ``td_error`` (per sample), ``pred_value``
    (``Q(s, a)`` per sample), ``target_value`` (``y`` per sample), ``pred_value_max``,
    ``target_value_max``.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            action: the action ``a`` scored by ``Q(s, a)``. Defaults to the network's action key.
            state_value: ``V`` written by the network, read on the next state for the target.
                Must be the network's own ``state_value_key`` (the default).
            state_action_value: ``Q`` written by the network. Must be the network's own
                ``state_action_value_key`` (the default); to rename it, build the
                :class:`NAFQValueNetwork` with another one.
            priority: where the squared TD error is written. Defaults to ``"td_error"``.
            reward, done, terminated: read under ``"next"``. Default to their own names.
            priority_weight: per-sample weights of prioritised replay. Defaults to ``"priority_weight"``.
        """

        action: NestedKey = "action"
        state_value: NestedKey = "state_value"
        state_action_value: NestedKey = "state_action_value"
        priority: NestedKey = "td_error"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator: ValueEstimators = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0,)
    LOSS_FUNCTIONS = ("l2", "smooth_l1", "l1")
    out_keys = ["loss_value", "td_error", "pred_value", "target_value", "pred_value_max", "target_value_max"]

    value_network: NAFQValueNetwork
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        value_network: NAFQValueNetwork,
        *,
        gamma: float = 0.99,
        loss_function: str = "l2",
        delay_value: bool = True,
        reduction: str = "mean",
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        if not isinstance(value_network, NAFQValueNetwork):
            raise ObjectiveConfigError(
                f"value_network must be a NAFQValueNetwork, got {type(value_network).__name__}"
            )
        if loss_function not in self.LOSS_FUNCTIONS:
            raise ObjectiveConfigError(
                f"loss_function must be one of {self.LOSS_FUNCTIONS}, got {loss_function!r}"
            )
        if reduction not in ("mean", "sum", "none"):
            raise ObjectiveConfigError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        self._in_keys = None
        super().__init__()
        self.gamma = check_gamma(gamma)
        self.loss_function = loss_function
        self.reduction = reduction
        self.delay_value = bool(delay_value)
        if not (isinstance(use_prioritized_weights, bool) or use_prioritized_weights == "auto"):
            raise ObjectiveConfigError(
                f"use_prioritized_weights must be True, False or 'auto', got {use_prioritized_weights!r}"
            )
        self.use_prioritized_weights = use_prioritized_weights
        self.convert_to_functional(value_network, "value_network", create_target_params=self.delay_value)
        # Start from the network's own key names (set_keys may rename the action and the next-state entries).
        self.tensor_keys.action = value_network.action_key
        self.tensor_keys.state_value = value_network.state_value_key
        self.tensor_keys.state_action_value = value_network.state_action_value_key

    # -- keys -----------------------------------------------------------------------------
    def set_keys(self, **kwargs) -> None:
        """TorchRL's ``set_keys``; a refused key leaves every key as it was."""
        before = {name: getattr(self.tensor_keys, name) for name in self._AcceptedKeys.__dataclass_fields__}
        try:
            super().set_keys(**kwargs)
        except Exception:
            for name, value in before.items():
                setattr(self.tensor_keys, name, value)
            raise

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        value_key = unravel_key(self.tensor_keys.state_value)
        if value_key != self.value_network.state_value_key:  # the target's network writes V alone
            raise ObjectiveConfigError(
                f"state_value key {value_key!r} is not written by the NAF network's state-value "
                f"module (it writes V to {self.value_network.state_value_key!r})"
            )
        key = unravel_key(self.tensor_keys.state_action_value)
        if key != self.value_network.state_action_value_key:  # its other outputs are V, μ and L, not Q
            raise ObjectiveConfigError(
                f"state_action_value key {key!r} is not where the NAF network writes Q "
                f"({self.value_network.state_action_value_key!r}); to rename it, build the NAFQValueNetwork "
                "with another state_action_value_key"
            )
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                value=self.tensor_keys.state_value,
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
        self._set_in_keys()

    def _set_in_keys(self):
        obs = self.value_network.observation_key
        keys = {
            unravel_key(obs),
            unravel_key(("next", obs)),
            unravel_key(self.tensor_keys.action),
            unravel_key(("next", self.tensor_keys.reward)),
            unravel_key(("next", self.tensor_keys.done)),
            unravel_key(("next", self.tensor_keys.terminated)),
        }
        if self.use_prioritized_weights:
            keys.add(unravel_key(self.tensor_keys.priority_weight))
        self._in_keys = sorted(keys, key=str)

    # -- value estimator ------------------------------------------------------------------
    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """Builds the target estimator; only TD(0) is supported (the NAF target is one-step).

        ``gamma`` defaults to the loss's ``gamma`` and must lie in ``(0, 1]``.
        """
        value_type, hp = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return self
        hp["gamma"] = self.gamma = check_gamma(hp["gamma"])
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={
                "value": self.tensor_keys.state_value,
                "reward": self.tensor_keys.reward,
                "done": self.tensor_keys.done,
                "terminated": self.tensor_keys.terminated,
            },
            value_network=self.value_network.state_value_network(),
            **hp,
        )
        return self

    # -- loss -----------------------------------------------------------------------------
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes ``loss_value`` (and diagnostics) from a batch of transitions."""
        net = self.value_network
        keys = self.tensor_keys
        if tensordict.batch_size.numel() == 0:  # (TensorDict.numel() is at least 1)
            raise ObjectiveConfigError(f"NAFLoss got an empty batch, batch size {tuple(tensordict.batch_size)}")
        observations = (net.observation_key, ("next", net.observation_key))
        require_entries(tensordict, (*observations, keys.action, ("next", keys.reward), ("next", keys.done),
                                     ("next", keys.terminated)), "NAFLoss")
        # before any forward pass: a batch-normalizing network would already have updated its statistics
        require_finite(tensordict, (*observations, keys.action, ("next", keys.reward)), "NAFLoss")
        weights = self._maybe_get_priority_weight(tensordict)
        action = tensordict.get(keys.action)
        td_in = tensordict.select(net.observation_key, strict=True).detach()
        td_in.set(net.action_key, action.detach())
        with self.value_network_params.to_module(net, preserve_module_state=False):
            net(td_in)
        pred = td_in.get(self.tensor_keys.state_action_value).squeeze(-1)

        target = self.value_estimator.value_estimate(
            tensordict, target_params=self.target_value_network_params
        ).squeeze(-1).detach()

        loss = distance_loss(pred, target, loss_function=self.loss_function)
        td_error = (pred - target).pow(2).detach()
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=weights)
        pred = pred.detach()
        out = TensorDict(
            {
                "loss_value": loss,
                "td_error": td_error,
                "pred_value": pred,
                "target_value": target,
                "pred_value_max": pred.max(),
                "target_value_max": target.max(),
            },
            batch_size=[],
        )
        self._clear_weakrefs(tensordict, out, "value_network_params", "target_value_network_params")
        return out
