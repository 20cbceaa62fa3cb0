"""Exceptions of the learning objectives."""


class ObjectiveConfigError(ValueError):
    """A network builder or loss was given an invalid argument (the message names it).

    Raised at construction (builders, :class:`~nullspace_rl.objectives.NAFLoss`,
    :class:`~nullspace_rl.objectives.EpisodicReinforceLoss`, ``make_value_estimator``,
    :func:`~nullspace_rl.objectives.make_target_updater`) or when a tensordict entry has the wrong
    trailing size, never after an optimiser step.
    """


class NonFiniteLossError(FloatingPointError):
    """A loss tensordict holds NaN or infinite entries (see :func:`check_finite_losses`)."""
