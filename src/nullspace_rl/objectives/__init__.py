"""Learning objectives and networks of the three algorithms (TorchRL losses).

- NAF (Gu et al. 2016): :class:`NAFQValueNetwork` (heads V, μ, L; ``.greedy_actor()`` for the
  policy, ``.state_value_network()`` a :class:`NAFStateValue` for V alone, the TD target's network),
  :class:`NAFLoss`, :func:`make_naf_network`.
- DDPG: TorchRL's own :class:`~torchrl.objectives.DDPGLoss` with the reference networks from
  :func:`make_ddpg_actor_critic`.
- REINFORCE: :class:`EpisodicReinforceLoss` (Monte-Carlo returns, entropy bonus, one update per
  episode; why not TorchRL's ``ReinforceLoss`` is explained in :mod:`.reinforce`),
  :func:`make_reinforce_policy`, :func:`discounted_returns`; :class:`DeterministicActor` acts with
  the policy's mean (the greedy policy evaluated and saved).
- :class:`ObservationBatchNorm`: batch normalization of a network's input over any leading batch
  shape (NAF's ``input_norm="batch"``).
- Helpers: :func:`make_target_updater` (``SoftUpdate`` with a checked ``tau``),
  :func:`check_finite_losses`.

Sketch of one NAF update, as in the reference (Adam 1e-3, gradient-norm clip 1, τ = 0.001)::

    qnet = make_naf_network(obs_dim, action_dim, -1.0, 1.0)
    policy = qnet.greedy_actor()               # add OrnsteinUhlenbeckProcessModule to explore
    loss = NAFLoss(qnet, gamma=0.99)
    updater = make_target_updater(loss, tau=0.001)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    out = check_finite_losses(loss(batch))
    out["loss_value"].backward()
    torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
    optim.step(); optim.zero_grad(); updater.step()

Every hyper-parameter is an argument; defaults equal the reference (documented where it is silent).
"""

from .ddpg import DDPGActorNet, DDPGCriticNet, make_ddpg_actor_critic
from .errors import NonFiniteLossError, ObjectiveConfigError
from .normalization import ObservationBatchNorm
from .naf import NAFHeads, NAFLoss, NAFQValueNetwork, NAFStateValue, make_naf_network, naf_q_value
from .reinforce import DeterministicActor, EpisodicReinforceLoss, GaussianPolicyNet, discounted_returns, make_reinforce_policy
from .utils import check_finite_losses, make_target_updater

__all__ = [
    "DDPGActorNet",
    "DDPGCriticNet",
    "DeterministicActor",
    "EpisodicReinforceLoss",
    "GaussianPolicyNet",
    "NAFHeads",
    "NAFLoss",
    "NAFQValueNetwork",
    "NAFStateValue",
    "NonFiniteLossError",
    "ObjectiveConfigError",
    "ObservationBatchNorm",
    "check_finite_losses",
    "discounted_returns",
    "make_ddpg_actor_critic",
    "make_naf_network",
    "make_reinforce_policy",
    "make_target_updater",
    "naf_q_value",
]
