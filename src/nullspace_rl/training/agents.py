"""The three learners behind one small interface, as the reference set them up.

An agent has ``explore`` (the policy that acts during training), ``greedy`` (the deterministic
policy that is evaluated and saved; REINFORCE's is its Gaussian policy's mean, a
:class:`~nullspace_rl.objectives.DeterministicActor`), ``begin_episode(episode)`` (exploration schedule) and
``update(episode_data) -> dict`` (store the episode, then the learning step at the end of an
episode, Algorithm 1 line 16; it returns the mean losses and raises :class:`NonFiniteLossError`
when a step's loss is not finite, its subclass :class:`NonFiniteUpdateError` when the episode's
steps leave a parameter non-finite). ``modules()`` lists what a checkpoint must hold.

- DDPG: TorchRL's ``DDPGLoss``; Ornstein–Uhlenbeck noise whose scale decays linearly per episode.
  Both losses of a step come from one ``DDPGLoss`` call and one ``backward``, so the actor's
  gradient is taken through the critic as it was before that step's critic update (TorchRL's way;
  the reference steps the critic first and then evaluates the actor's loss with it).
- NAF: :class:`~nullspace_rl.objectives.NAFLoss`; the same noise around the greedy action μ(s).
  With ``algo.input_norm: batch`` the network is in training mode (batch statistics) only inside
  ``update`` and acts in evaluation mode (running statistics).
- REINFORCE: :class:`~nullspace_rl.objectives.EpisodicReinforceLoss` on the episode just played; the
  Gaussian policy explores by sampling.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import OrnsteinUhlenbeckProcessModule
from torchrl.objectives import DDPGLoss

from nullspace_rl.objectives import (
    DeterministicActor,
    EpisodicReinforceLoss,
    NAFLoss,
    NonFiniteLossError,
    check_finite_losses,
    make_ddpg_actor_critic,
    make_naf_network,
    make_reinforce_policy,
    make_target_updater,
)
from nullspace_rl.objectives._common import check_real
from nullspace_rl.objectives.errors import ObjectiveConfigError
from nullspace_rl.objectives.normalization import INPUT_NORMS

ALGOS = ("ddpg", "naf", "reinforce")


class AgentConfigError(ValueError):
    """An ``algo`` (or ``train``) setting is invalid; the message names it."""


class NonFiniteUpdateError(NonFiniteLossError):
    """A gradient step left a network parameter non-finite (its loss was finite)."""


def check_finite_parameters(module: torch.nn.Module, what: str) -> None:
    """Raise :class:`NonFiniteUpdateError` naming the parameters of ``module`` that are not finite."""
    bad = [name for name, p in module.named_parameters() if not torch.isfinite(p).all()]
    if bad:
        raise NonFiniteUpdateError(f"{what}: non-finite parameters after the update: {bad[:5]}"
                                   + (f" and {len(bad) - 5} more" if len(bad) > 5 else ""))


def _number(name: str, value, **interval) -> float:
    """``value`` as a finite float in the interval of :func:`check_real`, else AgentConfigError naming ``name``."""
    try:
        return check_real(value, name, **interval)
    except ObjectiveConfigError as exc:
        raise AgentConfigError(str(exc)) from None


def _rate(name: str, value) -> float:
    """A learning rate: a finite number > 0 (0 would train nothing, silently)."""
    return _number(name, value, low=0.0, low_inclusive=False)


def _gamma(cfg: Mapping) -> float:
    return _number("algo.gamma", cfg["gamma"], low=0.0, high=1.0, low_inclusive=False)


def _tau(cfg: Mapping) -> float:
    return _number("algo.tau", cfg["tau"], low=0.0, high=1.0, low_inclusive=False)


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise AgentConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _output_init_scale(cfg: Mapping) -> float:
    return _number("algo.output_init_scale", cfg["output_init_scale"], low=0.0, low_inclusive=False)


def _scheduled(name: str, cfg: Mapping, schedule: Mapping) -> tuple[str, object]:
    """A setting the env's schedule (``train``) may set instead of ``algo``: its full name and value."""
    return (f"train.{name}", schedule[name]) if name in schedule else (f"algo.{name}", cfg[name])


def noise_scale(episode: int, start: float, end: float, episodes: int) -> float:
    """Linear decay from ``start`` at episode 0 to ``end`` at episode ``episodes`` (then constant)."""
    if episodes <= 0:
        return end
    return start + (end - start) * min(episode, episodes) / episodes


#: ``algo`` settings that a task's schedule (``conf/train/<env>.yaml``) may set in their place.
SCHEDULED_SETTINGS = ("batch_size", "updates_per_episode")
#: The settings of ``algo.noise``, the Ornstein-Uhlenbeck process of DDPG and NAF (its mean is 0).
_NOISE_SETTINGS = ("theta", "sigma", "dt")
#: The env's flag: the physics became unstable during the step (envs without it have none).
PHYSICS_ERROR_KEY = ("next", "physics_error")
#: ``train`` settings an algorithm does not read (REINFORCE: no replay, no exploration noise).
IGNORED_SCHEDULE = {"reinforce": ("batch_size", "updates_per_episode", "noise_scale", "noise_scale_end",
                                  "exploration_end")}


def check_shadowed(algo: Mapping, algo_defaults: Mapping, schedule: Mapping, overridden: Sequence[str] = ()) -> None:
    """Refuse an ``algo.<name>`` of :data:`SCHEDULED_SETTINGS` that differs from the algorithm's own
    default (``algo_defaults``, its ``conf/algo/<algo>.yaml``), set on the command line or in an
    experiment file, or that is among ``overridden`` (the command line's ``algo.<name>`` settings,
    whatever their value), when the task's schedule sets ``train.<name>`` too: the agent would use
    the schedule's value and silently ignore it."""
    for name in SCHEDULED_SETTINGS:
        if schedule.get(name) is None or name not in algo or name not in algo_defaults:
            continue
        if algo[name] != algo_defaults[name] or name in overridden:
            raise AgentConfigError(
                f"algo.{name}={algo[name]}: this task's schedule sets train.{name}={schedule[name]}, which the "
                f"agent uses instead; set train.{name} (conf/train/<env>.yaml)"
            )


class _OUExploration:
    """OU noise around a deterministic actor, its scale set at the start of each episode.

    Per policy step the noise follows x ← x + θ(0 − x)·dt + σ·√dt·N(0, I) (TorchRL's
    ``OrnsteinUhlenbeckProcessModule``), starts at 0 in every episode, and the action is
    clip(actor + scale·x) to the action bounds. With ``dt = 1`` (the reference's discrete process)
    x has the stationary standard deviation σ / √(θ(2 − θ)) and lag-one correlation 1 − θ.
    """

    def __init__(self, actor, action_spec, cfg: Mapping, schedule: Mapping):
        missing = [k for k in _NOISE_SETTINGS if k not in cfg]
        if missing:
            raise AgentConfigError(f"algo.noise: missing {missing} (Ornstein-Uhlenbeck theta, sigma, dt)")
        unknown = sorted(set(cfg) - set(_NOISE_SETTINGS), key=str)
        if unknown:  # e.g. a mean `mu`, which this process does not have: it reverts to 0
            raise AgentConfigError(f"algo.noise has no setting {unknown}; its settings: {list(_NOISE_SETTINGS)}")
        dt = _number("algo.noise.dt", cfg["dt"], low=0.0, low_inclusive=False)
        theta = _number("algo.noise.theta", cfg["theta"], low=0.0, low_inclusive=False)
        if not theta * dt < 2.0:  # x ← (1 − θ dt) x + …: |1 − θ dt| ≥ 1 makes the noise grow
            raise AgentConfigError(f"algo.noise: theta * dt must be below 2 for the noise to stay bounded, "
                                   f"got theta={theta}, dt={dt}")
        _number("algo.noise.sigma", cfg["sigma"], low=0.0)
        start, end = (_number(f"train.{key}", schedule[key], low=0.0) for key in ("noise_scale", "noise_scale_end"))
        if end > start:  # TorchRL's annealing only decreases
            raise AgentConfigError(f"train.noise_scale_end ({end}) must not exceed train.noise_scale ({start}): "
                                   "the exploration scale decays from the one to the other")
        _count("train.exploration_end", schedule["exploration_end"], minimum=0)
        self.ou = OrnsteinUhlenbeckProcessModule(
            spec=action_spec.clone(), theta=cfg["theta"], sigma=cfg["sigma"], mu=0.0, dt=dt,
            eps_init=schedule["noise_scale"], eps_end=schedule["noise_scale_end"], annealing_num_steps=1,
        )
        self.schedule = schedule
        self.explore = TensorDictSequential(actor, self.ou)

    def begin_episode(self, episode: int) -> None:
        s = self.schedule
        self.ou.eps.fill_(noise_scale(episode, s["noise_scale"], s["noise_scale_end"], s["exploration_end"]))


def _per_transition(flag: torch.Tensor) -> torch.Tensor:
    """``(T,)``: a transition's flag, set if any of its entries is (``(T, ...)`` flags)."""
    return flag.flatten(1).any(-1) if flag.ndim > 1 else flag  # flatten: an empty episode has no -1 to infer


class _ReplayAgent:
    """Shared by DDPG and NAF: a replay buffer, ``updates_per_episode`` minibatch steps, soft targets."""

    loss: torch.nn.Module

    def __init__(self, cfg: Mapping, schedule: Mapping):
        batch_name, batch_size = _scheduled("batch_size", cfg, schedule)
        self.batch_size = _count(batch_name, batch_size, minimum=1)
        self.updates_per_episode = _count(*_scheduled("updates_per_episode", cfg, schedule), minimum=1)
        self.grad_clip = _number("algo.grad_clip", cfg["grad_clip"], low=0.0)  # 0: no clipping
        buffer_size = _count("algo.buffer_size", cfg["buffer_size"], minimum=1)
        if buffer_size < self.batch_size:  # the replay would never hold a batch: no update, ever
            raise AgentConfigError(f"algo.buffer_size ({buffer_size}) must hold at least one batch "
                                   f"({batch_name} = {self.batch_size})")
        self.replay = TensorDictReplayBuffer(storage=LazyTensorStorage(buffer_size), batch_size=self.batch_size)
        self.store_violating = cfg["store_violating"]
        if not isinstance(self.store_violating, bool):
            raise AgentConfigError(f"algo.store_violating must be true or false, got {self.store_violating!r}")

    #: The entries of a transition kept in the replay (what the loss modules read).
    replay_keys = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
                   ("next", "terminated"))
    #: The constraint monitor's flag: a constraint's error exceeded its threshold during the step.
    violation_key = ("next", "violation")

    def store(self, episode_data: TensorDictBase) -> None:
        """Put the episode's transitions into the replay; unless ``algo.store_violating``, not those
        that violated a constraint (the reference stores transitions only while no violation has been
        flagged: a violation ends the episode, and stored as a termination it would spare the
        critic the rest of the episode's negative rewards, so that violating would look best).

        A transition that ended in a physics error is never stored: its next observation is the state
        before the step (the env restores it) and its termination is not the task's."""
        transitions = episode_data.reshape(-1)
        dropped = torch.zeros(transitions.batch_size, dtype=torch.bool)
        if not self.store_violating:
            violated = transitions.get(self.violation_key, None)
            if violated is None:
                raise KeyError(f"algo.store_violating=false: the episode has no {self.violation_key} entry "
                               "(the constraint monitor's flag); set algo.store_violating=true to store every transition")
            dropped |= _per_transition(violated)
        physics_error = transitions.get(PHYSICS_ERROR_KEY, None)
        if physics_error is not None:
            dropped |= _per_transition(physics_error)
        kept = transitions.select(*self.replay_keys)[~dropped].detach()
        if kept.shape[0]:  # the storage takes its layout from the first transition it is given
            self.replay.extend(kept)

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
        check_finite_parameters(self.loss, f"{self.updates_per_episode} gradient steps")
        return totals


class NAFAgent(_ReplayAgent):
    loss_names = ("loss_value",)

    def __init__(self, obs_dim: int, action_spec, cfg: Mapping, schedule: Mapping):
        super().__init__(cfg, schedule)
        low, high = action_spec.space.low, action_spec.space.high
        if cfg.get("input_norm") not in INPUT_NORMS:
            raise AgentConfigError(f"algo.input_norm must be one of {list(INPUT_NORMS)}, got {cfg.get('input_norm')!r}")
        if cfg["input_norm"] == "batch" and self.batch_size < 2:
            raise AgentConfigError(f"algo.input_norm=batch normalizes over the minibatch: the batch size must be "
                                   f"at least 2, got {self.batch_size}")
        self.qnet = make_naf_network(
            obs_dim, action_spec.shape[-1], low, high, hidden=_count("algo.hidden", cfg["hidden"], minimum=1),
            num_hidden_layers=_count("algo.num_hidden_layers", cfg["num_hidden_layers"], minimum=1),
            output_init_scale=_output_init_scale(cfg),
            diag_offset=_number("algo.diag_offset", cfg["diag_offset"], low=0.0),
            input_norm=cfg["input_norm"],
        )
        self.qnet.eval()  # acting normalizes with running statistics; update() trains on batch ones
        self.greedy = self.qnet.greedy_actor()
        self.exploration = _OUExploration(self.greedy, action_spec, cfg["noise"], schedule)
        self.explore = self.exploration.explore
        self.loss = NAFLoss(self.qnet, gamma=_gamma(cfg))
        self.target_updater = make_target_updater(self.loss, tau=_tau(cfg))
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=_rate("algo.lr", cfg["lr"]))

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
        self.actor, self.critic = make_ddpg_actor_critic(obs_dim, action_spec.shape[-1], low, high,
                                                         hidden=_count("algo.hidden", cfg["hidden"], minimum=1),
                                                         output_init_scale=_output_init_scale(cfg))
        self.greedy = self.actor
        self.exploration = _OUExploration(self.actor, action_spec, cfg["noise"], schedule)
        self.explore = self.exploration.explore
        self.loss = DDPGLoss(self.actor, self.critic, delay_actor=True, delay_value=True)
        self.loss.make_value_estimator(gamma=_gamma(cfg))
        self.target_updater = make_target_updater(self.loss, tau=_tau(cfg))
        self.actor_params = list(self.loss.actor_network_params.values(True, True))
        self.critic_params = list(self.loss.value_network_params.values(True, True))
        self.actor_optimizer = torch.optim.Adam(self.actor_params, lr=_rate("algo.actor_lr", cfg["actor_lr"]))
        self.critic_optimizer = torch.optim.Adam(self.critic_params, lr=_rate("algo.critic_lr", cfg["critic_lr"]))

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
        self.policy = make_reinforce_policy(obs_dim, action_spec.shape[-1], low, high,
                                            hidden=_count("algo.hidden", cfg["hidden"], minimum=1),
                                            min_variance=_number("algo.min_variance", cfg["min_variance"], low=0.0))
        self.explore = self.policy  # samples (ExplorationType.RANDOM) during rollouts
        self.greedy = DeterministicActor(self.policy)  # its mean, whatever the caller's exploration type
        self.loss = EpisodicReinforceLoss(self.policy, gamma=_gamma(cfg),
                                          entropy_coeff=_number("algo.entropy_coeff", cfg["entropy_coeff"], low=0.0))
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=_rate("algo.lr", cfg["lr"]))
        self.grad_clip = _number("algo.grad_clip", cfg["grad_clip"], low=0.0)  # 0: no clipping

    def begin_episode(self, episode: int) -> None:
        pass

    def update(self, episode_data: TensorDictBase) -> dict:
        """One gradient step on the episode's returns; a transition that ended in a physics error is
        left out, as the replay learners never store one (its next state and termination are not the
        task's), and an episode with no other transition makes no step."""
        physics_error = episode_data.get(PHYSICS_ERROR_KEY, None)
        if physics_error is not None and bool(physics_error.any()):
            episode_data = episode_data[~_per_transition(physics_error)]
            if episode_data.shape[0] == 0:
                return {}
        losses = check_finite_losses(self.loss(episode_data.detach()))
        total = losses["loss_actor"] + losses["loss_entropy"]
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        if self.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.grad_clip)
        self.optimizer.step()
        check_finite_parameters(self.loss, "the REINFORCE step")
        return {k: float(losses[k].detach()) for k in self.loss_names}

    def modules(self) -> dict:
        return {"loss": self.loss, "optimizer": self.optimizer}


_AGENTS = {"ddpg": DDPGAgent, "naf": NAFAgent, "reinforce": ReinforceAgent}

#: The ``algo`` settings each algorithm needs (``conf/algo/<name>.yaml``). REINFORCE also takes the
#: replay learners' settings (:data:`IGNORED_ALGO_SETTINGS`) and ignores them (it keeps no replay), so
#: that one override (``++algo.<name>=...``) can serve a sweep over the three algorithms.
ALGO_SETTINGS = {
    "ddpg": ("name", "gamma", "tau", "actor_lr", "critic_lr", "hidden", "output_init_scale", "batch_size",
             "buffer_size", "store_violating", "updates_per_episode", "grad_clip", "noise"),
    "naf": ("name", "gamma", "tau", "lr", "hidden", "num_hidden_layers", "output_init_scale", "diag_offset",
            "batch_size", "buffer_size", "store_violating", "updates_per_episode", "grad_clip", "input_norm", "noise"),
    "reinforce": ("name", "gamma", "lr", "hidden", "min_variance", "entropy_coeff", "grad_clip"),
}
IGNORED_ALGO_SETTINGS = {"reinforce": ("batch_size", "buffer_size", "updates_per_episode", "store_violating")}


def make_agent(algo: Mapping, obs_dim: int, action_spec, schedule: Mapping):
    """The agent named ``algo["name"]`` with its hyper-parameters; ``schedule`` holds the env's
    exploration schedule and per-env overrides (``conf/train/<env>.yaml``)."""
    name = algo.get("name")
    if name not in _AGENTS:
        raise AgentConfigError(f"algo.name: unknown algorithm {name!r}; known: {list(ALGOS)}")
    known = (*ALGO_SETTINGS[name], *IGNORED_ALGO_SETTINGS.get(name, ()))
    unknown = sorted(set(algo) - set(known), key=str)
    if unknown:  # a mistyped setting would otherwise leave the default in force, silently
        raise AgentConfigError(f"algo: {name} has no setting {unknown}; its settings: {list(known)}")
    missing = [k for k in ALGO_SETTINGS[name] if k not in algo]
    if missing:
        raise AgentConfigError(f"algo: {name} needs the settings {missing} (conf/algo/{name}.yaml has them all)")
    return _AGENTS[name](obs_dim, action_spec, algo, schedule)
