"""The record type every task produces and the base class of all tasks.

A task maps the joint state ``(q, q̇)`` to acceleration-level QP rows. With task function ``e(q)``,
its Jacobian ``J = ∂e/∂q`` and the desired task dynamics ``ë* = −Kp e − Kd ė`` (paper eq. 2), the
rows are ``A = J`` and ``b = ë* − J̇ q̇`` (eq. 6):

- an inequality task asks ``ë ≤ ë*``, i.e. ``A q̈ ≤ b``; its safe set is ``e(q) ≤ 0``;
- an equality task asks ``ë = ë*``, i.e. ``A q̈ = b``.

Tasks know nothing of the priority level they are put at, nor of the solver.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
import torch


class TaskConfigError(ValueError):
    """A task was constructed with invalid parameters (the message names the parameter)."""


class CommandError(ValueError):
    """A task's run-time command (e.g. the policy's acceleration) is missing or malformed."""


class Rows(NamedTuple):
    """QP rows of one task, batched: ``A`` is ``(B, m, n)``, ``b`` is ``(B, m)``.

    ``equality`` tells whether the rows mean ``A q̈ = b`` (True) or ``A q̈ ≤ b`` (False).
    """

    A: torch.Tensor
    b: torch.Tensor
    equality: bool


class TaskKinematics(NamedTuple):
    """The task function and its derivatives at ``(q, q̇)``, batched, ``m`` rows:

    - ``error``: ``e``, shape ``(B, m)``;
    - ``rate``: ``ė = J q̇``, shape ``(B, m)``;
    - ``jacobian``: ``J = ∂e/∂q``, shape ``(B, m, n)``;
    - ``bias``: ``J̇ q̇``, the value of ``ë`` at ``q̈ = 0``, shape ``(B, m)``; ``ë = J q̈ + J̇ q̇``.
    """

    error: torch.Tensor
    rate: torch.Tensor
    jacobian: torch.Tensor
    bias: torch.Tensor


class Checked:
    """A parameter (of a task, say) checked at every assignment, the constructor's included:
    ``check(name, value, *args)`` returns the value stored (converted, e.g. to a unit vector) or
    raises :class:`TaskConfigError` naming the parameter. Reading it returns that stored object, so
    the tasks' caches keyed on the parameters' identity see an assignment."""

    def __init__(self, check, *args, optional: bool = False):
        self.check, self.args, self.optional = check, args, optional

    def __set_name__(self, owner, name: str) -> None:
        self.name, self.slot = name, f"_{name}_value"

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(f"{type(obj).__name__}.{self.name} is not set yet") from None

    def __set__(self, obj, value) -> None:
        obj.__dict__[self.slot] = None if self.optional and value is None else self.check(self.name, value, *self.args)


def check_name(key: str, value, label: str = "task name", kind: str = "string") -> str:
    """``value`` if it is a non-empty string, else :class:`TaskConfigError` naming the parameter
    (``label``: a task's name by default, e.g. ``"link"`` for a link's)."""
    if not isinstance(value, str) or not value:
        raise TaskConfigError(f"{label} must be a non-empty {kind}, got {value!r}")
    return value


class Task(ABC):
    """Base class: a named task of ``dim`` rows, all equality or all inequality."""

    #: True if the rows are equalities ``A q̈ = b``; False for inequalities ``A q̈ ≤ b``.
    equality: bool = False
    name = Checked(check_name)

    def __init__(self, name: str):
        self.name = name

    @property
    @abstractmethod
    def dim(self) -> int:
        """Number of rows this task contributes."""

    @abstractmethod
    def rows(self, state) -> Rows:
        """The task's QP rows at ``state`` (a :class:`nullspace_rl.robot.KinematicState`)."""

    @abstractmethod
    def error(self, state) -> torch.Tensor:
        """The task error ``e``, shape ``(B, dim)``, signed, in metres or radians (rad/s for velocity
        limits). For an inequality task ``e ≤ 0`` is safe and ``e > 0`` is a violation by ``e``."""

    def point_sets(self, robot) -> tuple:
        """The :class:`~nullspace_rl.robot.PointSet` s of ``robot`` whose kinematics :meth:`rows` and
        :meth:`error` ask the state for (empty for tasks on joints or frames only).

        A caller evaluating several tasks at one state may compute them all in one call first
        (:meth:`Robot.point_union`, :meth:`KinematicState.prefetch`); the rows are the same either way.
        """
        return ()

    def state_error(self, state) -> torch.Tensor:
        """The rows of :meth:`error` that measure the state, for monitoring constraints: all of them
        unless a task has rows on ``q̈`` itself (see :class:`~nullspace_rl.tasks.JointLimits`)."""
        return self.error(state)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim})"


def check_positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is a finite positive number (a gain, time step, radius, ...),
    else raise :class:`TaskConfigError` naming ``name``."""
    if isinstance(value, (bool, np.bool_, str, bytes)):  # float(True) is 1.0, float("1") 1.0: not numbers
        raise TaskConfigError(f"{name} must be a positive number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TaskConfigError(f"{name} must be a positive number, got {value!r}") from None
    if not (v > 0.0) or v == float("inf"):
        raise TaskConfigError(f"{name} must be a finite positive number, got {value!r}")
    return v


class PDTask(Task):
    """A task with PD task dynamics ``ë* = −Kp e − Kd ė`` (eq. 2) on a task function ``e(q)``.

    Subclasses implement :meth:`kinematics`; the rows are ``A = J`` and
    ``b = −Kp e − Kd ė − J̇ q̇`` (eq. 6), so that ``A q̈ = b`` (or ``≤``) means ``ë = ë*`` (or ``≤``).
    """

    kp = Checked(check_positive)
    kd = Checked(check_positive)

    def __init__(self, name: str, kp: float, kd: float):
        super().__init__(name)
        self.kp = kp
        self.kd = kd

    @abstractmethod
    def kinematics(self, state) -> TaskKinematics:
        """``e``, ``ė``, ``J`` and ``J̇ q̇`` at ``state``."""

    def error(self, state) -> torch.Tensor:
        return self.kinematics(state).error

    def rows(self, state) -> Rows:
        k = self.kinematics(state)
        b = -self.kp * k.error - self.kd * k.rate - k.bias
        return Rows(k.jacobian, b, self.equality)
