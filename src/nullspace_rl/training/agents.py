"""The three learners behind one small interface, as the reference set them up.

An agent has ``explore`` (the policy that acts during training), ``greedy`` (the deterministic
policy that is evaluated and saved), ``begin_episode(episode)`` (exploration schedule) and
``update(replay, episode_data) -> dict`` (the learning step at the end of an episode, Algorithm 1
line 16). ``modules()`` lists what a checkpoint must hold.

- DDPG: TorchRL's ``DDPGLoss``; Ornstein–Uhlenbeck noise whose scale decays linearly per episode.
- NAF: :class:`~nullspace_rl.objectives.NAFLoss`; the same noise around the greedy action μ(s).
  With ``algo.input_norm: batch`` the network is in training mode (batch statistics) only inside
  ``update`` and acts in evaluation mode (running statistics).
- REINFORCE: :class:`~nullspace_rl.objectives.EpisodicReinforceLoss` on the episode just played; the
  Gaussian policy explores by sampling.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import OrnsteinUhlenbeckProcessModule
from torchrl.objectives import DDPGLoss

from nullspace_rl.objectives import (
    EpisodicReinforceLoss,
    NAFLoss,
    check_finite_losses,
    make_ddpg_actor_critic,
    make_naf_network,
    make_reinforce_policy,
    make_target_updater,
)
from nullspace_rl.objectives.normalization import INPUT_NORMS

ALGOS = ("ddpg", "naf", "reinforce")


class AgentConfigError(ValueError):
    """An ``algo`` setting is invalid; the message names it."""


def noise_scale(episode: int, start: float, end: float, episodes: int) -> float:
    """Linear decay from ``start`` at episode 0 to ``end`` at episode ``episodes`` (then constant)."""
    if episodes <= 0:
        return end
    return start + (end - start) * min(episode, episodes) / episodes


class _OUExploration:
    """OU noise around a deterministic actor, its scale set at the start of each episode.

    Per policy step the noise follows x ← x + θ(0 − x)·dt + σ·√dt·N(0, I) (TorchRL's
    ``OrnsteinUhlenbeckProcessModule``), starts at 0 in every episode, and the action is
    clip(actor + scale·x) to the action bounds. With ``dt = 1`` (the reference's discrete process)
    x has the stationary standard deviation σ / √(θ(2 − θ)) and lag-one correlation 1 − θ.
    """

    def __init__(self, actor, action_spec, cfg: Mapping, schedule: Mapping):
        missing = [k for k in ("theta", "sigma", "dt") if k not in cfg]
        if missing:
            raise AgentConfigError(f"algo.noise: missing {missing} (Ornstein-Uhlenbeck theta, sigma, dt)")
        if not float(cfg["dt"]) > 0:
            raise AgentConfigError(f"algo.noise.dt must be positive, got {cfg['dt']!r}")
        self.ou = OrnsteinUhlenbeckProcessModule(
            spec=action_spec.clone(), theta=cfg["theta"], sigma=cfg["sigma"], mu=0.0, dt=float(cfg["dt"]),
            eps_init=schedule["noise_scale"], eps_end=schedule["noise_scale_end"], annealing_num_steps=1,
        )
        self.schedule = schedule
        self.explore = TensorDictSequential(actor, self.ou)

    def begin_episode(self, episode: int) -> None:
        s = self.schedule
        self.ou.eps.fill_(noise_scale(episode, s["noise_scale"], s["noise_scale_end"], s["exploration_end"]))


class _ReplayAgent:
    """Shared by DDPG and NAF: a replay buffer, ``updates_per_episode`` minibatch steps, soft targets."""

    loss: torch.nn.Module

    def __init__(self, cfg: Mapping, schedule: Mapping):
        self.batch_size = int(schedule.get("batch_size", cfg["batch_size"]))
        self.updates_per_episode = int(schedule.get("updates_per_episode", cfg["updates_per_episode"]))
        self.grad_clip = float(cfg["grad_clip"])
        self.replay = TensorDictReplayBuffer(storage=LazyTensorStorage(int(cfg["buffer_size"])), batch_size=self.batch_size)

    #: The entries of a transition kept in the replay (what the loss modules read).
    replay_keys = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
                   ("next", "terminated"))

    def store(self, episode_data: TensorDictBase) -> None:
        self.replay.extend(episode_data.select(*self.replay_keys).reshape(-1).detach())

    def _step(self, losses: TensorDictBase, names, optimizers, params) -> None:
        """One gradient step on the sum of the named losses (each optimizer owns its own parameters;
        DDPG's actor loss sees the critic's parameters detached), gradient norms clipped per group."""
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        sum(losses[name] for name in names).backward()
        for opt, ps in zip(optimizers, params):
            if self.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(ps, self.grad_clip)
            opt.step()

    def update(self, episode_data: TensorDictBase) -> dict:
        self.store(episode_data)
        if len(self.replay) < self.batch_size:
            return {}
        totals: dict[str, float] = {}
        for _ in range(self.updates_per_episode):
            losses = check_finite_losses(self.loss(self.replay.sample()))
            self.optimize(losses)
            self.target_updater.step()
            for k in self.loss_names:
                totals[k] = totals.get(k, 0.0) + float(losses[k].detach()) / self.updates_per_episode
        return totals


class NAFAgent(_ReplayAgent):
    loss_names = ("loss_value",)

    def __init__(self, obs_dim: int, action_spec, cfg: Mapping, schedule: Mapping):
        super().__init__(cfg, schedule)
        low, high = action_spec.space.low, action_spec.space.high
        if cfg.get("input_norm") not in INPUT_NORMS:
            raise AgentConfigError(f"algo.input_norm must be one of {list(INPUT_NORMS)}, got {cfg.get('input_norm')!r}")
        self.qnet = make_naf_network(obs_dim, action_spec.shape[-1], low, high, hidden=cfg["hidden"],
                                     input_norm=cfg["input_norm"])
        self.qnet.eval()  # acting normalizes with running statistics; update() trains on batch ones
        self.greedy = self.qnet.greedy_actor()
        self.exploration = _OUExploration(self.greedy, action_spec, cfg["noise"], schedule)
        self.explore = self.exploration.explore
        self.loss = NAFLoss(self.qnet, gamma=cfg["gamma"])
        self.target_updater = make_target_updater(self.loss, tau=cfg["tau"])
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=cfg["lr"])

    def begin_episode(self, episode: int) -> None:
        self.exploration.begin_episode(episode)

    def update(self, episode_data: TensorDictBase) -> dict:
        self.qnet.train()
        try:
            return super().update(episode_data)
        finally:
            self.qnet.eval()

    def optimize(self, losses) -> None:
        self._step(losses, ["loss_value"], [self.optimizer], [list(self.loss.parameters())])

    def modules(self) -> dict:
        return {"loss": self.loss, "optimizer": self.optimizer, "ou": self.exploration.ou}


class DDPGAgent(_ReplayAgent):
    loss_names = ("loss_actor", "loss_value")

    def __init__(self, obs_dim: int, action_spec, cfg: Mapping, schedule: Mapping):
        super().__init__(cfg, schedule)
        low, high = action_spec.space.low, action_spec.space.high
        self.actor, self.critic = make_ddpg_actor_critic(obs_dim, action_spec.shape[-1], low, high, hidden=cfg["hidden"])
        self.greedy = self.actor
        self.exploration = _OUExploration(self.actor, action_spec, cfg["noise"], schedule)
        self.explore = self.exploration.explore
        self.loss = DDPGLoss(self.actor, self.critic, delay_actor=True, delay_value=True)
        self.loss.make_value_estimator(gamma=cfg["gamma"])
        self.target_updater = make_target_updater(self.loss, tau=cfg["tau"])
        self.actor_params = list(self.loss.actor_network_params.values(True, True))
        self.critic_params = list(self.loss.value_network_params.values(True, True))
        self.actor_optimizer = torch.optim.Adam(self.actor_params, lr=cfg["actor_lr"])
        self.critic_optimizer = torch.optim.Adam(self.critic_params, lr=cfg["critic_lr"])

    def begin_episode(self, episode: int) -> None:
        self.exploration.begin_episode(episode)

    def optimize(self, losses) -> None:
        self._step(losses, ["loss_value", "loss_actor"], [self.critic_optimizer, self.actor_optimizer],
                   [self.critic_params, self.actor_params])

    def modules(self) -> dict:
        return {"loss": self.loss, "actor_optimizer": self.actor_optimizer,
                "critic_optimizer": self.critic_optimizer, "ou": self.exploration.ou}


class ReinforceAgent:
    loss_names = ("loss_actor", "loss_entropy")

    def __init__(self, obs_dim: int, action_spec, cfg: Mapping, schedule: Mapping):
        low, high = action_spec.space.low, action_spec.space.high
        self.policy = make_reinforce_policy(obs_dim, action_spec.shape[-1], low, high, hidden=cfg["hidden"])
        self.explore = self.policy  # samples (ExplorationType.RANDOM) during rollouts
        self.greedy = self.policy  # its mean under ExplorationType.DETERMINISTIC
        self.loss = EpisodicReinforceLoss(self.policy, gamma=cfg["gamma"], entropy_coeff=cfg["entropy_coeff"])
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=cfg["lr"])
        self.grad_clip = float(cfg["grad_clip"])

    def begin_episode(self, episode: int) -> None:
        pass

    def update(self, episode_data: TensorDictBase) -> dict:
        losses = check_finite_losses(self.loss(episode_data.detach()))
        total = losses["loss_actor"] + losses["loss_entropy"]
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        if self.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.grad_clip)
        self.optimizer.step()
        return {k: float(losses[k].detach()) for k in self.loss_names}

    def modules(self) -> dict:
        return {"loss": self.loss, "optimizer": self.optimizer}


_AGENTS = {"ddpg": DDPGAgent, "naf": NAFAgent, "reinforce": ReinforceAgent}


def make_agent(algo: Mapping, obs_dim: int, action_spec, schedule: Mapping):
    """The agent named ``algo["name"]`` with its hyper-parameters; ``schedule`` holds the env's
    exploration schedule and per-env overrides (``conf/train/<env>.yaml``)."""
    name = algo.get("name")
    if name not in _AGENTS:
        raise AgentConfigError(f"algo.name: unknown algorithm {name!r}; known: {list(ALGOS)}")
    return _AGENTS[name](obs_dim, action_spec, algo, schedule)
