"""TorchRL transforms of the safety layer: any env whose action is a joint command becomes safe.

- :class:`NullSpaceProjection` (action transform): the policy's task-space command → the hierarchical
  QP → the base env's joint command; records ``q̈``, slacks and QP failures.
- :class:`ConstraintMonitor`: constraint errors, violation flag, penalty −α1·e and termination at
  every new state.
- :class:`ConstraintPhases`: the active constraint phase, switched by conditions on the state.
- :class:`HoldCommand`: one policy step = several controller steps, each projected on fresh ``q, q̇``.
- :func:`baseline_controller`: the RL task alone (the paper's baseline); :func:`make_safe_env`: all of
  the above in order.

Order in a ``Compose``: projection, monitor, phases, hold (then e.g. ``DoubleToFloat``). See
``docs/transforms.md``.
"""

from nullspace_rl.transforms._common import MissingEntryError, TransformConfigError
from nullspace_rl.transforms.baseline import baseline_controller
from nullspace_rl.transforms.factory import SAFETY_MODES, make_safe_env
from nullspace_rl.transforms.hold import HoldCommand
from nullspace_rl.transforms.monitor import ConstraintMonitor, monitored_error
from nullspace_rl.transforms.phases import (
    CONDITION_TYPES,
    ConstraintPhases,
    PhaseSpecError,
    Switch,
    build_condition,
    register_condition,
    unsafe_entry_rows,
)
from nullspace_rl.transforms.projection import JOINT_COMMANDS, NullSpaceProjection

__all__ = [
    "CONDITION_TYPES",
    "ConstraintMonitor",
    "ConstraintPhases",
    "HoldCommand",
    "JOINT_COMMANDS",
    "MissingEntryError",
    "NullSpaceProjection",
    "PhaseSpecError",
    "SAFETY_MODES",
    "Switch",
    "TransformConfigError",
    "baseline_controller",
    "build_condition",
    "make_safe_env",
    "monitored_error",
    "register_condition",
    "unsafe_entry_rows",
]
