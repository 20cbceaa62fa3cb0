"""``make_safe_env``: the transforms of the safety layer, in order, around any TorchRL env."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from torchrl.envs import Compose, DoubleToFloat, EnvBase, TransformedEnv

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import Robot
from nullspace_rl.transforms._common import TransformConfigError
from nullspace_rl.transforms.baseline import baseline_controller
from nullspace_rl.transforms.hold import REWARD_MODES, HoldCommand
from nullspace_rl.transforms.monitor import ConstraintMonitor
from nullspace_rl.transforms.phases import ConstraintPhases
from nullspace_rl.transforms.projection import NullSpaceProjection

SAFETY_MODES = ("nullspace", "baseline")


def make_safe_env(
    base_env: EnvBase,
    robot: Robot,
    stacks: Any,
    *,
    safety: str = "nullspace",
    dt: float,
    policy_steps: int = 1,
    switches: Sequence[Mapping] = (),
    threshold: float | Mapping[str, float] = 0.02,
    penalty_weight: float = 1.0,
    terminate: bool = True,
    regularization: float = 5e-5,
    qp_solver: str = "piqp",
    qp_settings: Mapping[str, Any] | None = None,
    joint_position_key="joint_position",
    joint_velocity_key="joint_velocity",
    action_key="action",
    phase_key="phase",
    joint_command="velocity",
    command_bound: float = 1.0,
    hold_reward: str = "last",
    double_to_float: bool = False,
) -> TransformedEnv:
    """``base_env`` wrapped in NullSpaceProjection, ConstraintMonitor, [ConstraintPhases], [HoldCommand],
    [DoubleToFloat], in that order.

    Args:
        base_env: any TorchRL env whose action is the joint command (velocity by default, see
            ``joint_command``) and whose observations hold ``q`` and ``q̇``.
        robot: the robot the stacks are built on.
        stacks: one stack — a stack spec (list of levels of task specs, or ``{levels: ...}``) or a
            :class:`HierarchicalController` — or a mapping ``phase name -> stack`` (phase 0 first).

    Keyword Args:
        safety: ``"nullspace"`` — the projection solves the full stacks; ``"baseline"`` — it solves
            the RL task alone (:func:`baseline_controller`). The monitor measures the full stacks'
            constraints in both cases.
        dt: the controller period (the base env's control step).
        policy_steps: control steps per policy step, an integer ≥ 1 (:class:`HoldCommand` when
            above 1), e.g. 10 for a 10 Hz policy over a 100 Hz controller.
        switches: phase switches (see :class:`ConstraintPhases`), when ``stacks`` is a mapping.
        double_to_float: append ``DoubleToFloat`` (float32 networks over a float64 env); it casts
            every float64 entry, so the first control step of each policy step is solved at the
            float32-rounded ``q, q̇`` the tensordict then holds (the repeats at the env's float64 ones).
        qp_solver: the hierarchical QP's solver, ``"piqp"`` or ``"daqp"`` (see ``docs/performance.md``).
        qp_settings: further :class:`~nullspace_rl.hqp.HierarchicalQP` keywords of the controllers
            built from stack specs (``HierarchicalController(qp_settings=...)``: the frozen rows'
            bands, the backend's tolerances and iterations); a controller given as a stack keeps its own.

    The remaining keywords are passed to the transforms of the same name.
    """
    if safety not in SAFETY_MODES:
        raise TransformConfigError(f"safety must be one of {SAFETY_MODES}, got {safety!r}")
    if isinstance(policy_steps, bool) or not isinstance(policy_steps, int) or policy_steps < 1:
        raise TransformConfigError(f"policy_steps must be an integer ≥ 1, got {policy_steps!r}")
    if hold_reward not in REWARD_MODES:  # checked whether or not HoldCommand is used
        raise TransformConfigError(f"hold_reward must be one of {REWARD_MODES}, got {hold_reward!r}")
    phased = isinstance(stacks, Mapping) and "levels" not in stacks
    items = dict(stacks) if phased else {"default": stacks}
    full = {name: _controller(robot, s, dt, regularization, qp_solver, qp_settings, f"stacks[{name!r}]")
            for name, s in items.items()}
    if switches and not phased:
        raise TransformConfigError("switches need several phases: pass stacks as a mapping phase name -> stack")
    used = {n: (c if safety == "nullspace" else baseline_controller(c)) for n, c in full.items()}
    keys = dict(joint_position_key=joint_position_key, joint_velocity_key=joint_velocity_key)
    pk = phase_key if phased else None
    transforms = [
        NullSpaceProjection(
            used if phased else used["default"], dt=dt, action_key=action_key, phase_key=pk,
            joint_command=joint_command, command_bound=command_bound, **keys,
        ),
        ConstraintMonitor.from_controllers(
            full if phased else full["default"], threshold=threshold, penalty_weight=penalty_weight,
            terminate=terminate, phase_key=pk, **keys,
        ),
    ]
    if phased:
        transforms.append(ConstraintPhases(full, switches, robot=robot, phase_key=phase_key, **keys))
    if policy_steps > 1:
        transforms.append(HoldCommand(policy_steps, reward=hold_reward))
    if double_to_float:
        transforms.append(DoubleToFloat())
    return TransformedEnv(base_env, Compose(*transforms))


def _controller(robot: Robot, stack: Any, dt: float, regularization: float, qp_solver: str,
                qp_settings: Mapping[str, Any] | None, path: str) -> HierarchicalController:
    if isinstance(stack, HierarchicalController):
        return stack
    if isinstance(stack, Mapping):
        if "levels" not in stack:
            raise TransformConfigError(f"{path}: a stack spec is a list of levels or {{levels: [...]}}")
        stack = stack["levels"]
    levels = build_levels(robot, stack, dt, f"{path}.levels")
    return HierarchicalController(robot, levels, dt, regularization=regularization, solver=qp_solver,
                                  qp_settings=qp_settings)
