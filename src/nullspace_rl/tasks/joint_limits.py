"""Joint position, velocity and acceleration limits as acceleration-level inequality rows."""

from __future__ import annotations

import torch

from nullspace_rl.robot.types import JointLimits as LimitRecord

from .base import Checked, Rows, Task, TaskConfigError, check_positive
from .geometry import as_tensor

#: The six row groups, in row order; each group has one row per joint (joint order).
ROW_KINDS = (
    "position_upper",
    "position_lower",
    "velocity_upper",
    "velocity_lower",
    "acceleration_upper",
    "acceleration_lower",
)


class JointLimits(Task):
    r"""Inequality: six rows per joint keeping ``q``, ``q̇`` and ``q̈`` within limits.

    Rows come in six groups of ``n`` (one row per joint, joint order), ``A`` being ``±I``:

    ========================= ======= ==================================== ========================
    group (:data:`ROW_KINDS`) ``A``   bound ``b`` before shaping           :meth:`error`
    ========================= ======= ==================================== ========================
    ``position_upper``        ``+I``  ``−Kp (q − q_max) − Kd q̇``          ``q − q_max`` (rad)
    ``position_lower``        ``−I``  ``−Kp (q_min − q) + Kd q̇``          ``q_min − q`` (rad)
    ``velocity_upper``        ``+I``  ``k_v (q̇_max − q̇)``                ``q̇ − q̇_max`` (rad/s)
    ``velocity_lower``        ``−I``  ``k_v (q̇_max + q̇)``                ``−q̇ − q̇_max`` (rad/s)
    ``acceleration_upper``    ``+I``  ``q̈_max``                            ``0``
    ``acceleration_lower``    ``−I``  ``q̈_max``                            ``0``
    ========================= ======= ==================================== ========================

    The position rows are PD task dynamics on ``e = q − q_max`` / ``q_min − q`` (``ë ≤ ë*``); the
    velocity rows ask that one step of length ``1/k_v`` (``k_v = 1/dt`` by default) brings ``q̇``
    back within ``±q̇_max``. The acceleration rows report error ``0`` (``q̈`` is the decision
    variable, not a state to monitor); they are kept in :meth:`error` so that its shape matches
    the rows.

    **Shaping for feasibility.** Writing each row as an interval on ``q̈``, the bounds are shaped so
    that the six rows of every joint always admit a common ``q̈`` inside ``[−q̈_max, q̈_max]``:

    1. velocity rows: ``b_v ← max(b_v, −q̈_max)`` (never demand more deceleration than allowed);
    2. position rows: ``b_p ← max(b_p, −q̈_max, −b_v')``, where ``b_v'`` is the shaped bound of the
       opposite velocity row: a position row never contradicts a velocity row (when both are
       violated, e.g. beyond ``q_max`` while moving down faster than ``q̇_max``, velocity wins).

    The unshaped upper/lower position pair is consistent when ``q_min < q_max`` and so is the
    velocity pair, and shaping only relaxes bounds, so every upper bound is ≥ every lower bound.
    Where no shaping applies, the position rows are exactly ``b = −Kp e − Kd ė``.

    The PD position rows do not account for the braking distance ``q̇²/(2 q̈_max)``: with gains large
    relative to ``q̈_max`` the joint can reach speeds from which ``q̈_max`` cannot stop it at the
    limit. Pushing a Panda joint into its upper limit at the top of the allowed interval with
    ``q̈_max = 1 rad/s²``, ``dt = 0.01`` overshoots by < 1e-4 rad with ``Kp = 1, Kd = 2`` but by about
    0.7 rad with ``Kp = 16, Kd = 9``.

    Args:
        limits: a :class:`~nullspace_rl.robot.types.JointLimits` (``robot.limits``): finite, with
            ``position_lower < position_upper`` and ``velocity``, ``acceleration`` ``> 0``.
        dt: control period in seconds (``> 0``).
        kp, kd: positive gains of the position rows.
        velocity_gain: ``k_v > 0`` (1/s); ``None`` means ``1/dt`` (and follows a new ``dt``).

    ``dt``, ``kp``, ``kd`` and ``velocity_gain`` may be assigned later (checked as here); the limits
    are changed together, by assigning ``limits`` a new record (checked as here): ``q_min``,
    ``q_max``, ``qd_max`` and ``qdd_max`` are read-only views of it.
    """

    equality = False
    row_kinds = ROW_KINDS

    dt = Checked(check_positive)
    kp = Checked(check_positive)
    kd = Checked(check_positive)

    def __init__(
        self,
        limits,
        dt: float,
        *,
        kp: float = 1.0,
        kd: float = 2.0,
        velocity_gain: float | None = None,
        name: str = "joint_limits",
    ):
        super().__init__(name)
        self.limits = limits
        self.dt = dt
        self.kp = kp
        self.kd = kd
        self.velocity_gain = velocity_gain
        self._cached = None  # see _constants

    @property
    def limits(self) -> LimitRecord:
        """The limits as a :class:`~nullspace_rl.robot.types.JointLimits` record (float64 tensors);
        assign such a record to replace them all."""
        return LimitRecord(*self._limits)

    @limits.setter
    def limits(self, limits) -> None:
        fields = ("position_lower", "position_upper", "velocity", "acceleration")
        if not all(hasattr(limits, f) for f in fields):
            raise TaskConfigError(f"limits must be a JointLimits record with fields {fields}, got {type(limits).__name__}")
        vals = {f: as_tensor(f"limits.{f}", getattr(limits, f)) for f in fields}
        n = vals["position_lower"].numel()
        for f, v in vals.items():
            if v.ndim != 1 or v.numel() != n or n == 0:
                raise TaskConfigError(f"limits.{f} must have shape (n,) like limits.position_lower ({n},), got {tuple(v.shape)}")
        bad = (vals["position_lower"] >= vals["position_upper"]).nonzero().flatten().tolist()
        if bad:
            raise TaskConfigError(f"limits.position_lower must be < limits.position_upper; not for joints {bad}")
        for f in ("velocity", "acceleration"):
            bad = (vals[f] <= 0).nonzero().flatten().tolist()
            if bad:
                raise TaskConfigError(f"limits.{f} must be > 0; not for joints {bad}")
        self._limits = tuple(vals[f] for f in fields)
        eye = torch.eye(n, dtype=torch.float64)
        self._A = torch.cat([eye, -eye] * 3)  # (6n, n)

    q_min = property(lambda self: self._limits[0], doc="Lower position limits, ``(n,)`` (read-only).")
    q_max = property(lambda self: self._limits[1], doc="Upper position limits, ``(n,)`` (read-only).")
    qd_max = property(lambda self: self._limits[2], doc="Velocity limits, ``(n,)`` (read-only).")
    qdd_max = property(lambda self: self._limits[3], doc="Acceleration limits, ``(n,)`` (read-only).")

    @property
    def velocity_gain(self) -> float:
        """``k_v`` (1/s) of the velocity rows: the one given, else ``1/dt``."""
        return 1.0 / self.dt if self._velocity_gain is None else self._velocity_gain

    @velocity_gain.setter
    def velocity_gain(self, value: float | None) -> None:
        self._velocity_gain = None if value is None else check_positive("velocity_gain", value)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q_min.shape[0]

    @property
    def dim(self) -> int:
        return 6 * self.n

    @property
    def row_labels(self) -> list[str]:
        """``"position_upper[j]"`` … ``"acceleration_lower[j]"``, one per row, in row order."""
        return [f"{kind}[{j}]" for kind in ROW_KINDS for j in range(self.n)]

    def rows_of(self, kind: str) -> slice:
        """The slice of rows of one group of :data:`ROW_KINDS`."""
        i = ROW_KINDS.index(kind)
        return slice(i * self.n, (i + 1) * self.n)

    def _check(self, q: torch.Tensor) -> None:
        if q.shape[-1] != self.n:
            raise TaskConfigError(f"limits are for {self.n} joints but the robot state has {q.shape[-1]}")

    def _constants(self, q: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Per-call constants of :meth:`rows`, rebuilt only when a limit, gain, dtype or device changes."""
        tensors = (self.q_min, self.q_max, self.qd_max, self.qdd_max)
        key = (self.kp, self.kd, self.velocity_gain, q.dtype, q.device)
        cached = self._cached
        if cached is None or cached[0] != key or not all(a is b for a, b in zip(cached[1], tensors)):
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                q_min, q_max, v, a = (t.to(q) for t in (self.q_min, self.q_max, self.qd_max, self.qdd_max))
                sign = torch.tensor([[1.0], [-1.0]], dtype=q.dtype, device=q.device)  # upper rows, lower rows
                cached = self._cached = (key, tensors, (
                    sign,
                    torch.stack([q_max, q_min]),  # (2, n): the limit each row group's position row faces
                    self.kp * sign,
                    v,
                    -a,
                    torch.stack([a, a]),
                    self._A.to(q),
                ))
        return cached[2]

    def rows(self, state) -> Rows:
        q, qd = state.q, state.qd
        self._check(q)
        sign, limit, kp_sign, v, neg_a, acc, A = self._constants(q)
        bsz, n = q.shape
        # Bounds as rows "±q̈ ≤ b", upper (+q̈) and lower (−q̈) rows side by side along axis 1, where
        # ``s = ±1``: velocity ``k_v (q̇_max − s q̇)``, position ``s (−Kp (q − q_lim) − Kd q̇)``.
        s_qd = qd.unsqueeze(1) * sign  # (B, 2, n): [q̇, −q̇]
        vel = torch.maximum(self.velocity_gain * (v - s_qd), neg_a)  # [velocity_upper, velocity_lower]
        pos = kp_sign * (limit - q.unsqueeze(1)) - self.kd * s_qd
        # A position row never contradicts the opposite velocity row (see the class docstring).
        pos = torch.maximum(torch.maximum(pos, neg_a), -vel.flip(1))
        b = torch.cat([pos, vel, acc.expand(bsz, 2, n)], dim=1).reshape(bsz, 6 * n)
        return Rows(A.expand(bsz, -1, -1), b, False)

    def error(self, state) -> torch.Tensor:
        q, qd = state.q, state.qd
        self._check(q)
        q_min, q_max, v = (t.to(q) for t in (self.q_min, self.q_max, self.qd_max))
        zero = torch.zeros_like(q)
        return torch.cat([q - q_max, q_min - q, qd - v, -qd - v, zero, zero], dim=-1)

    def state_error(self, state) -> torch.Tensor:
        """The position and velocity rows of :meth:`error` (the acceleration rows bound ``q̈``, the
        QP's decision variable, and always read 0)."""
        return self.error(state)[:, : 4 * self.n]


#: Alias for code that also imports the :class:`~nullspace_rl.robot.types.JointLimits` record.
JointLimitConstraint = JointLimits
