"""The reinforcement-learning task: a commanded task-space acceleration of a point (equality)."""

from __future__ import annotations

import math

import torch

from .base import Checked, CommandError, Rows, Task, TaskConfigError, TaskKinematics
from .geometry import OnPoints, PointSet, as_axes


class AccelerationCommand(OnPoints, Task):
    r"""Equality: make the point's acceleration along ``axes`` equal to a commanded ``a``.

    With the ``(d, 3)`` matrix ``S`` of ``axes`` (rows used as given, e.g. ``[[1, 0, 0], [0, 1, 0]]``
    for the plane of the planar arm) and the point's kinematics ``p̈ = J q̈ + J̇ q̇``:
    ``A = S J``, ``b = a − S J̇ q̇``; ``A q̈ = b`` means ``S p̈ = a``. ``a`` is the policy's action
    (the task dynamics ``ë* = a``, no PD terms), ``(B, d)``, set with :meth:`set_command` before
    each :meth:`rows`.

    :meth:`error` returns an empty ``(B, 0)`` tensor: the task has no error of its own (the goal
    lives in the reward). :meth:`kinematics` gives ``S p``, ``S ṗ``, ``S J`` and ``S J̇ q̇``, from
    which a tracking residual ``S p̈ − a`` can be formed for a solved ``q̈``.

    Args:
        point: a :class:`~nullspace_rl.robot.types.PointRef`.
        axes: ``(d, 3)`` row vectors, ``1 ≤ d ≤ 3``.
    """

    equality = True

    axes = Checked(as_axes)

    def __init__(self, point, axes, *, name: str = "acceleration_command"):
        super().__init__(name)
        self.points = PointSet(point, "point")
        if len(self.points) != 1:
            raise TaskConfigError(f"point must be a single PointRef, got {len(self.points)}")
        self.axes = axes
        self.command: torch.Tensor | None = None

    @property
    def dim(self) -> int:
        return self.axes.shape[0]

    def set_command(self, a: torch.Tensor) -> None:
        """Set the commanded acceleration ``a``: a finite float64 tensor ``(B, d)`` or ``(d,)``."""
        d = self.dim
        if not isinstance(a, torch.Tensor):
            raise CommandError(f"command must be a torch.Tensor, got {type(a).__name__}")
        if a.dtype != torch.float64:
            raise CommandError(f"command must be float64, got {a.dtype}")
        if not (a.ndim in (1, 2) and a.shape[-1] == d):
            raise CommandError(f"command must have shape (B, {d}) or ({d},), got {tuple(a.shape)}")
        # One reduction: a finite sum means finite entries (NaN/inf propagate); if it is not
        # finite, the entries decide (a sum of large finite entries may overflow).
        if not math.isfinite(float(a.sum())) and not torch.isfinite(a).all():
            raise CommandError("command must be finite, got NaN or inf entries")
        self.command = a.clone()  # a later write into the caller's tensor must not reach the rows

    def clear_command(self) -> None:
        """Forget the command; :meth:`rows` raises until a new one is set."""
        self.command = None

    def kinematics(self, state) -> TaskKinematics:
        """``S p``, ``S ṗ``, ``S J``, ``S J̇ q̇``, each ``(B, d[, n])``."""
        return self.points.quantity(state).linear(self.axes).flatten()

    def rows(self, state) -> Rows:
        if self.command is None:
            raise CommandError(f"{self.name}: no command set; call set_command(a) before rows(state)")
        if self.command.shape[-1] != self.dim:  # the axes were assigned anew since
            raise CommandError(f"{self.name}: the command has {self.command.shape[-1]} components, the axes "
                               f"{self.dim}; set a command for the new axes")
        if len(self.points) != 1:  # links and offsets were assigned anew since
            raise TaskConfigError(f"{self.name}: the command moves a single point, the task now has "
                                  f"{len(self.points)}")
        data = self.points.quantity(state).linear(self.axes).data  # (B, 1, d, n + 3): [S J | S p | S ṗ | S J̇q̇]
        bsz = data.shape[0]
        a = self.command.to(data.device)
        if a.ndim == 2 and a.shape[0] != bsz:
            raise CommandError(f"command has batch size {a.shape[0]} but the state has {bsz}")
        flat = data[:, 0]  # one point
        return Rows(flat[..., :-3], a - flat[..., -1], True)

    def error(self, state) -> torch.Tensor:
        """Empty ``(B, 0)``: the task has no error of its own."""
        return state.q.new_zeros(state.q.shape[0], 0)
