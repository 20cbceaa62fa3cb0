"""Exceptions of :mod:`nullspace_rl.envs`."""

from __future__ import annotations


class EnvConfigError(ValueError):
    """An environment's name or configuration is invalid.

    Raised at construction; the message names the offending config key (dotted path, e.g.
    ``reward.success_distance`` or ``safety.phases.C0.levels[1][2]``) or value.
    """
