"""Exceptions of the hierarchical QP."""


class HQPConfigError(ValueError):
    """A level or solver parameter is malformed (shape, dtype, non-finite value, sign).

    Raised at construction (:class:`~nullspace_rl.hqp.Level`,
    :class:`~nullspace_rl.hqp.HierarchicalQP`), at an assignment of a checked attribute of a
    HierarchicalQP (``regularization``, the bands, ``shortcut``, ``log_failures``) or at the start of
    :meth:`~nullspace_rl.hqp.HierarchicalQP.solve` (including rows whose squares overflow float64),
    never after a solver has run.
    """
