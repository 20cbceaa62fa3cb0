"""Exceptions of :mod:`nullspace_rl.robot`.

- :class:`RobotModelError` (a ``ValueError``): the model, or a name referring to it, is unusable:
  unknown link/site/body/joint, unsupported joint type in the chain, missing limit entries.
- Malformed kinematic input (shapes, batch mismatch, NaN/inf) raises ``ValueError``; a non-float64
  ``q``/``q̇``/offset raises ``TypeError``. Both name the offending argument.
"""


class RobotModelError(ValueError):
    """The robot model, or a name referring to it, is unusable; the message names the problem and,
    for unknown names, lists the available ones."""
