"""Exceptions of the learning objectives."""


class ObjectiveConfigError(ValueError):
    """A network builder or loss was given an invalid argument (the message names it).

    Raised at construction (builders, :class:`~nullspace_rl.objectives.NAFLoss`,
    :class:`~nullspace_rl.objectives.EpisodicReinforceLoss`, ``make_value_estimator``,
    :func:`~nullspace_rl.objectives.make_target_updater`), or by a forward pass given a tensordict
    it cannot use (an empty batch, an entry with the wrong trailing size; ``discounted_returns``: a
    ``time_dim`` the reward does not have), never after an optimiser step.
    """


class NonFiniteLossError(FloatingPointError):
    """NaN or infinite values: in a loss tensordict (see :func:`check_finite_losses`), or in an input
    a loss refuses before computing anything (``NAFLoss``: the observations, action and reward)."""
