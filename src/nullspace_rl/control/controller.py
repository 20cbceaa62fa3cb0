"""A stack of tasks solved by the strict-priority hierarchical QP, at every control step.

``HierarchicalController`` turns the joint state ``(q, q̇)`` into a joint acceleration ``q̈``:

1. one batched kinematics evaluation of the robot (:meth:`Robot.state`), and one of all the points
   the tasks use (their :meth:`~nullspace_rl.tasks.Task.point_sets`, merged by
   :meth:`Robot.point_union` and evaluated by :meth:`KinematicState.prefetch`);
2. every task's rows ``A q̈ ≤ b`` / ``A q̈ = b`` (eq. 2, 6), concatenated per priority level;
3. :class:`~nullspace_rl.hqp.HierarchicalQP` solves the levels in order (eq. 5–7).

With ``compile=True`` step 1 and 2 run as one ``torch.compile``d graph of ``(q, q̇)`` (inductor with
its C++ wrapper, which needs a C++ compiler): the same rows up to rounding (≈ 1e-13), after a
compilation of several seconds at the first step of each batch size (and again when a task's Python
parameters change, e.g. a gain or a plane's offset assigned anew). A step on new states then costs
12–49 % less at batch 1 (``docs/performance.md``); where the state's kinematics were already
evaluated (:meth:`Robot.state` keeps the last state, which an environment's constraint monitor has
just measured) the eager step reuses them and compiling saves little. Off by default.

When the QP fails on some level ``p > 0``, the solution of the levels above it is used: it is still
optimal for every level above ``p``, so the safety levels are kept. When no level with rows has
solved (level 0 failed, or every level above the failed one is empty), the controller brakes: ``q̈ = clip(−q̇ / dt, −q̈_max, q̈_max)``, the largest deceleration the acceleration
limits allow (``q̈_max``: the robot's, or a stack's :class:`~nullspace_rl.tasks.JointLimits` where tighter). Both cases are counted and logged; neither produces NaN.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Sequence

import numpy as np
import torch

from nullspace_rl.hqp import HierarchicalQP, HQPResult, LevelBatch
from nullspace_rl.robot import KinematicState, Robot
from nullspace_rl.tasks import AccelerationCommand, JointLimits, Task, TaskStack

log = logging.getLogger(__name__)


class ControllerConfigError(ValueError):
    """The stack given to :class:`HierarchicalController` is malformed."""


#: The :class:`~nullspace_rl.hqp.HierarchicalQP` keywords a controller passes on (``qp_settings``);
#: ``n``, ``regularization``, ``solver`` and ``log_failures`` are the controller's own.
QP_SETTINGS = ("equality_band", "inequality_band", "eps_abs", "eps_rel", "max_iter", "shortcut", "solver_settings",
               "retry_settings")


@dataclass
class ControlOutput:
    """Result of one control step for a batch of ``B`` states.

    - ``qdd``: joint accelerations, ``(B, n)`` float64.
    - ``slacks``: one ``(B, m_p)`` tensor per level (inequality rows, then equality rows), each
      evaluated at its own level's optimum (:attr:`~nullspace_rl.hqp.HQPResult.slacks`), which the
      returned ``qdd`` of a lower level may move within the frozen bands; where a level failed, its
      rows and those below it are evaluated at the returned ``qdd``.
    - ``failed_level``: ``(B,)`` int64, −1 where every level solved, else the first failed level.
    - ``braked``: ``(B,)`` bool, True where no level with rows solved (level 0 failed, or a level
      below only empty ones) and the braking fallback was used.
    """

    qdd: torch.Tensor
    slacks: list[torch.Tensor]
    failed_level: torch.Tensor
    braked: torch.Tensor


class HierarchicalController:
    """Solve a prioritized stack of tasks for the joint acceleration.

    Args:
        robot: the robot whose kinematics the tasks use.
        levels: tasks per priority level, highest priority first.
        dt: control period in seconds (used by the braking fallback).
        regularization: λ of the objective ``½(‖w‖² + λ‖q̈‖²)``.
        solver: the QP backend of :class:`~nullspace_rl.hqp.HierarchicalQP`, ``"piqp"`` or ``"daqp"``.
        qp_settings: further keywords of the :class:`~nullspace_rl.hqp.HierarchicalQP` (those of
            :data:`QP_SETTINGS`: the frozen rows' bands, the backend's tolerances, ...), checked
            there; ``None`` or ``{}`` for its defaults.
        compile: evaluate the kinematics and the rows of :meth:`solve` as one ``torch.compile``d graph
            (see the module docstring); :meth:`state`, :meth:`level_rows` and :meth:`errors` stay eager.
    """

    def __init__(
        self,
        robot: Robot,
        levels: Sequence[Sequence[Task]],
        dt: float,
        regularization: float = 5e-5,
        *,
        solver: str = "piqp",
        qp_settings: Mapping[str, Any] | None = None,
        compile: bool = False,
    ):
        if not isinstance(compile, bool):
            raise ControllerConfigError(f"compile must be True or False, got {compile!r}")
        levels = list(levels)  # a generator would be used up by the checks below
        if not levels:
            raise ControllerConfigError("levels must hold at least one priority level")
        for p, level in enumerate(levels):
            if not isinstance(level, (list, tuple)):
                raise ControllerConfigError(f"level {p}: a level is a list of tasks, got {type(level).__name__} "
                                            "(levels: a list of such lists, highest priority first)")
        self._levels = tuple(tuple(level) for level in levels)
        for p, level in enumerate(self._levels):
            for task in level:
                if not isinstance(task, Task):
                    raise ControllerConfigError(f"level {p}: {task!r} is not a Task")
        names = [t.name for t in self.tasks]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            raise ControllerConfigError(f"task names must be unique; repeated: {duplicated}")
        if (isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating))
                or not math.isfinite(dt) or dt <= 0):
            raise ControllerConfigError(f"dt must be a finite positive number (the control period in s), got {dt!r}")
        self.robot = robot
        self.dt = float(dt)
        self._qp_settings = _qp_settings(qp_settings)
        self.qp = HierarchicalQP(robot.dof, regularization=regularization, solver=solver, log_failures=False,
                                 **self._qp_settings)
        commands = [t for t in self.tasks if isinstance(t, AccelerationCommand)]
        if len(commands) > 1:
            raise ControllerConfigError("at most one AccelerationCommand task per stack")
        self.command_task: AccelerationCommand | None = commands[0] if commands else None
        self.solve_count = 0
        self.partial_failure_count = 0
        self.brake_count = 0
        self._points = None  # (robot PointSets of the tasks, their PointUnion), built on first use
        # The tasks as level 0 inequalities, level 0 equalities, level 1 ..., and one TaskStack of
        # all of them in that order: the row order of level_rows.
        self._groups = [[t for t in level if t.equality == eq] for level in self._levels for eq in (False, True)]
        self._stack = TaskStack([t for group in self._groups for t in group])
        self.compile = compile
        self._compiled = None  # (PointUnion, compiled rows of (q, q̇)), built on first use and anew for new points
        self._check_tasks_fit_robot()

    def _check_tasks_fit_robot(self) -> None:
        """``ControllerConfigError`` naming the level and task whose rows cannot be evaluated on this
        robot (a link it does not have, a joint vector of another size): found here, not at the
        first :meth:`solve`. The command task's rows need a command: its kinematics are checked."""
        with torch.inference_mode():
            q = torch.zeros(1, self.robot.dof, dtype=torch.float64)
            state = KinematicState(self.robot, q, torch.zeros_like(q), *self.robot.transforms(q))
            for p, level in enumerate(self.levels):
                for task in level:
                    try:
                        if task is self.command_task:
                            task.kinematics(state)
                        else:
                            task.rows(state)
                    except Exception as exc:  # noqa: BLE001  (re-raised with the task named)
                        raise ControllerConfigError(f"level {p}, task {task.name!r}: {exc}") from exc

    def __getstate__(self) -> dict:
        """For pickling and ``copy.deepcopy``: without the compiled graph (``compile=True``), which a
        copy compiles again at its first step."""
        state = self.__dict__.copy()
        state["_compiled"] = None
        return state

    @property
    def qp_settings(self) -> Mapping[str, Any]:
        """The further :class:`~nullspace_rl.hqp.HierarchicalQP` keywords it was made with (read-only)."""
        return MappingProxyType(self._qp_settings)

    @property
    def tasks(self) -> list[Task]:
        """All tasks, highest priority first."""
        return [t for level in self.levels for t in level]

    def state(self, q, qd=None):
        """:meth:`Robot.state` at ``(q, q̇)`` with the points of every task evaluated in one call."""
        state = self.robot.state(q, qd)
        union = self._point_union()
        if union is not None:
            state.prefetch(union)
        return state

    def _point_union(self):
        """The :class:`PointUnion` of every task's point sets (None without points), rebuilt when they change."""
        robot = self.robot
        sets = [ps for task in self.tasks for ps in task.point_sets(robot)]
        if self._points is None or len(sets) != len(self._points[0]) or any(
            a is not b for a, b in zip(sets, self._points[0])
        ):
            with torch.inference_mode(False):  # kept across calls: never an inference tensor
                self._points = (sets, robot.point_union(sets) if sets else None)
        return self._points[1]

    def level_rows(self, state) -> list[tuple[np.ndarray | None, ...]]:
        """Per level, the stacked ``(A_ineq, b_ineq, A_eq, b_eq)`` as numpy arrays with a batch axis.

        A task's rows are inequalities or equalities by its ``equality`` flag; within a level, the
        inequality tasks come first, each group in task order. ``ValueError`` naming the task when a
        row is not finite.
        """
        return self._level_rows(state)

    @property
    def levels(self) -> tuple[tuple[Task, ...], ...]:
        """The tasks of each priority level, highest priority first. Fixed at construction (where the
        stack is checked); a task's parameters may be assigned anew, another stack needs another
        controller."""
        return self._levels

    def _level_rows(self, state) -> list[tuple[np.ndarray | None, ...]]:
        """:meth:`level_rows`."""
        groups, stack = self._groups, self._stack
        if not stack.tasks:
            return [(None, None, None, None) for _ in self.levels]
        A, b, counts = stack.rows(state)
        return self._split_levels(groups, A, b, counts, state.q, state.qd)

    def _compiled_level_rows(self, q: torch.Tensor, qd: torch.Tensor):
        """:meth:`_level_rows` at checked ``(q, q̇)``, kinematics and rows from the compiled graph."""
        groups, stack = self._groups, self._stack
        if not stack.tasks:
            return [(None, None, None, None) for _ in self.levels]
        union = self._point_union()
        compiled = self._compiled
        if compiled is None or compiled[0] is not union:
            robot = self.robot

            def rows(q, qd):
                state = KinematicState(robot, q, qd, *robot.transforms(q))
                if union is not None:
                    state.prefetch(union)
                return stack.rows(state)[:2]

            # Once eagerly first: the stack's plan and the robot's point sets are built outside the
            # graph, so that tracing finds them (and guards on them) instead of creating them.
            with torch.inference_mode(False):
                rows(q.detach().clone(), qd.detach().clone())
            graph = torch.compile(rows, dynamic=False, fullgraph=True, options={"cpp_wrapper": True})
            compiled = self._compiled = (union, graph)
        try:
            A, b = compiled[1](q, qd)
        except Exception as exc:  # noqa: BLE001  (the eager rows below raise the tasks' own errors)
            # Tracing raises its own errors for a bad input (a command of another batch size), and
            # some stacks cannot be compiled, or no more of them in this process (Dynamo keeps at
            # most recompile_limit graphs of one function). The eager rows tell the two apart.
            result = self._level_rows(self.state(q, qd))
            log.warning("compile=True: these rows could not be compiled (%s: %s); evaluating them eagerly "
                        "from now on (the same rows, at the eager cost)", type(exc).__name__, str(exc)[:200])
            self.compile = False
            return result
        counts = [t.dim for t in stack.tasks]
        if sum(counts) != A.shape[1]:
            raise RuntimeError(f"the compiled rows have {A.shape[1]} rows, the tasks {sum(counts)}")
        return self._split_levels(groups, A, b, counts, q, qd)

    def _split_levels(self, groups, A: torch.Tensor, b: torch.Tensor, counts, q: torch.Tensor, qd: torch.Tensor):
        """Per level the ``(A_ineq, b_ineq, A_eq, b_eq)`` views of the stacked rows; ``ValueError``
        naming the task, the batch element and its ``(q, q̇)`` when an entry is not finite."""
        # Converted to numpy once; each level's blocks are views of the arrays.
        A, b = _numpy(A), _numpy(b)
        if not (np.isfinite(A).all() and np.isfinite(b).all()):
            raise ValueError(self._non_finite_rows(A, b, counts, q, qd))
        blocks, start, t = [], 0, 0
        for group in groups:
            if group:
                stop = start + sum(counts[t : t + len(group)])
                blocks += [A[:, start:stop], b[:, start:stop]]
                start, t = stop, t + len(group)
            else:
                blocks += [None, None]
        return [tuple(blocks[4 * p : 4 * p + 4]) for p in range(len(self.levels))]

    def _non_finite_rows(self, A: np.ndarray, b: np.ndarray, counts, q: torch.Tensor, qd: torch.Tensor) -> str:
        """Which task's row is not finite, at which batch element and joint state (the first one found)."""
        bad = ~(np.isfinite(A).all(-1) & np.isfinite(b))  # (B, rows), rows in the stack's task order
        i, r = (int(v[0]) for v in np.nonzero(bad))
        ends = np.cumsum(counts)
        t = int(np.searchsorted(ends, r, side="right"))
        task = self._stack.tasks[t]
        level = next(p for p, tasks in enumerate(self.levels) if any(x is task for x in tasks))
        return (f"the rows of task {task.name!r} (level {level}, its row {r - int(ends[t] - counts[t])}) are not finite "
                f"at batch element {i}, q = {_numpy(q[i]).tolist()}, q̇ = {_numpy(qd[i]).tolist()}")

    def brake_acceleration_limit(self) -> np.ndarray:
        """``q̈_max`` of the braking fallback, ``(n,)``: the robot's acceleration limits, or those of a
        :class:`~nullspace_rl.tasks.JointLimits` task of the stack where tighter (a model without limit
        numerics has infinite ones, and the task then gives the only finite limits)."""
        limit = _numpy(self.robot.limits.acceleration)
        for task in self._stack.tasks:
            if isinstance(task, JointLimits):
                limit = np.minimum(limit, _numpy(task.limits.acceleration))
        return limit

    def solve(self, q, qd, command: torch.Tensor | None = None) -> ControlOutput:
        """Joint accelerations for joint states ``q``, ``qd`` (``(B, n)`` or ``(n,)``).

        ``command`` is the task-space acceleration of the stack's :class:`AccelerationCommand`
        task (``(B, d)`` or ``(d,)``); it is required exactly when the stack has one.
        """
        if self.command_task is not None:
            if command is None:
                raise ValueError(f"the stack's task {self.command_task.name!r} needs a command")
            self.command_task.set_command(command)
        elif command is not None:
            raise ValueError("a command was given but the stack has no AccelerationCommand task")
        # Nothing here is differentiated and every result leaves as numpy: no autograd bookkeeping.
        with torch.inference_mode():
            if self.compile:
                q, qd = self.robot.joint_state(q, qd)
                _check_not_empty(q)
                rows = self._compiled_level_rows(q, qd)
            else:
                state = self.state(q, qd)
                q, qd = state.q, state.qd
                _check_not_empty(q)
                rows = self._level_rows(state)
        batch = q.shape[0]
        # Rows checked once for the whole batch (finite, float64 from torch, shapes by construction):
        # the levels are views of them, built without copies or further checks.
        levels = [LevelBatch(*r, copy=False, validate=False) for r in rows]
        result = self.qp.solve_batch(levels, batch_size=batch)
        qdd, slacks = result.x, result.slacks
        failed = np.flatnonzero(~result.ok)
        for i in failed:
            one = result.element(i)
            if one.x is None:
                acc_limit = self.brake_acceleration_limit()
                qdd[i] = np.clip(-_numpy(qd[i]) / self.dt, -acc_limit, acc_limit)
                self.brake_count += 1
                log.warning("hierarchical QP failed at level %d (%s after %d iterations) before any level with rows "
                            "solved; braking (%d so far)", *_failure(one), self.brake_count)
            else:
                self.partial_failure_count += 1
                log.warning("hierarchical QP failed at level %d (%s after %d iterations); using the solution of the "
                            "levels above it (%d so far)", *_failure(one), self.partial_failure_count)
            for p, level in enumerate(levels):
                if one.slacks[p] is None:
                    slacks[p][i] = level.element(i).residual(qdd[i])
        self.solve_count += batch
        return ControlOutput(
            qdd=torch.from_numpy(qdd),
            slacks=[torch.from_numpy(w) for w in slacks],
            failed_level=torch.from_numpy(result.failed_level),
            braked=torch.from_numpy(~result.has_x),
        )

    def errors(self, q, qd) -> dict[str, torch.Tensor]:
        """Each task's signed error ``e`` at ``(q, q̇)``, keyed by task name: ``(B, dim)``, and
        ``(B, 0)`` for the command task, which has no error of its own."""
        state = self.state(q, qd)
        return {t.name: t.error(state) for t in self.tasks}


def _check_not_empty(q: torch.Tensor) -> None:
    if q.shape[0] == 0:
        raise ValueError(f"q holds no state (shape {tuple(q.shape)}): the controller solves a batch of one or more")


def _failure(result: HQPResult) -> tuple[int, str, int]:
    """The failed level of ``result``, its status and its iterations, for the warning."""
    p = result.failed_level
    return p, result.status[p], result.iterations[p]


def _numpy(t: torch.Tensor) -> np.ndarray:
    return t.numpy(force=True)


def _qp_settings(settings) -> dict[str, Any]:
    """``settings`` as a dict of :data:`QP_SETTINGS` keywords, else ControllerConfigError naming them."""
    if settings is None:
        return {}
    if not isinstance(settings, Mapping):
        raise ControllerConfigError(f"qp_settings must be a mapping of HierarchicalQP keywords, got {settings!r}")
    unknown = sorted((k for k in settings if k not in QP_SETTINGS), key=str)
    if unknown:
        raise ControllerConfigError(f"qp_settings: unknown {unknown}; known: {list(QP_SETTINGS)}")
    return dict(settings)
