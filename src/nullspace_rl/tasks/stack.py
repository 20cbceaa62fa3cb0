"""Rows of several tasks at one state, stacked in order, with fewer tensor operations.

A control step evaluates many small tasks at one state; at small batch sizes the cost is the number
of tensor operations, not their size. :class:`TaskStack` returns exactly the concatenation of the
tasks' own :meth:`~nullspace_rl.tasks.Task.rows`, but evaluates runs of consecutive tasks of one
kind on the same points together:

- :class:`~nullspace_rl.tasks.geometry.LinearPointTask` s (e.g. the planes of a workspace, all on
  the end effector): their maps ``M_t`` are stacked into one matrix, so the whole run costs one
  matrix product with the point data and a few operations for ``b``, instead of several per task;
- :class:`~nullspace_rl.tasks.geometry.DistancePointTask` s (e.g. cylindrical obstacles): one
  matrix product for all their terms, then one norm for all of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .base import Task
from .geometry import DistancePointTask, LinearPointTask, Quantity


class TaskStack:
    """The rows of ``tasks`` at a state, in order, as one ``(A, b)`` pair.

    ``rows(state)`` equals ``(cat([t.rows(state).A ...], 1), cat([t.rows(state).b ...], 1))``,
    rounding aside; the tasks' ``equality`` flags are not looked at (stack tasks of one kind, or
    split the rows afterwards with the returned counts). ``tasks`` is a tuple, fixed at
    construction (a task's own settings may change; the stack notices): make a new stack for other
    tasks.
    """

    def __init__(self, tasks: Sequence[Task]):
        self.tasks = tuple(tasks)
        self._plan = None  # (key, [run, ...]) where a run is a task or a _LinearRun

    def rows(self, state) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        """``A`` ``(B, m, n)``, ``b`` ``(B, m)`` and each task's number of rows (summing to ``m``);
        ``m = 0`` for an empty stack."""
        robot = getattr(state, "robot", None)
        pieces_A, pieces_b, counts = [], [], []
        for run in self._runs(robot, state):
            if isinstance(run, _Run):
                A, b = run.rows(state)
                pieces_A.append(A)
                pieces_b.append(b)
                counts += run.counts
            else:
                r = run.rows(state)
                pieces_A.append(r.A)
                pieces_b.append(r.b)
                counts.append(r.b.shape[1])
        if len(pieces_A) == 1:
            return pieces_A[0], pieces_b[0], counts
        if not pieces_A:
            b, n = state.q.shape
            return torch.zeros(b, 0, n, dtype=torch.float64), torch.zeros(b, 0, dtype=torch.float64), counts
        return torch.cat(pieces_A, dim=1), torch.cat(pieces_b, dim=1), counts

    def state_errors(self, state) -> tuple[torch.Tensor, list[int]]:
        """Every task's :meth:`~nullspace_rl.tasks.Task.state_error` at ``state``, ``(B, m)``, and
        each task's number of error rows.

        Equals ``cat([t.state_error(state) ...], 1)``, rounding aside; a run of point tasks costs one
        matrix product of the points' positions only (no Jacobian terms are formed).
        """
        robot = getattr(state, "robot", None)
        pieces, counts = [], []
        for run in self._runs(robot, state):
            if isinstance(run, _Run):
                pieces.append(run.errors(state))
                counts += run.counts
            else:
                e = run.state_error(state)
                pieces.append(e)
                counts.append(e.shape[1])
        if len(pieces) == 1:
            return pieces[0], counts
        if not pieces:
            return torch.zeros(state.q.shape[0], 0, dtype=torch.float64), counts
        return torch.cat(pieces, dim=1), counts

    def _runs(self, robot, state) -> list:
        """The tasks grouped into runs, rebuilt when a task's map, gains or points change."""
        fusable = robot is not None and hasattr(state, "point_data")
        key = []  # per task: None, or (run class, robot PointSet, map parameters..., kp, kd)
        for t in self.tasks:
            terms = None
            if fusable and isinstance(t, LinearPointTask):
                terms = (_LinearRun, *t.linear_map())
            elif fusable and isinstance(t, DistancePointTask):
                terms = t.distance_terms()
                terms = None if terms is None else (_DistanceRun, *terms)
            key.append(None if terms is None else (terms[0], t.points.for_robot(robot), *terms[1:], t.kp, t.kd))
        plan = self._plan
        if plan is not None and _same(plan[0], key):
            return plan[1]
        runs, i = [], 0
        with torch.inference_mode(False):  # kept across calls: never an inference tensor
            while i < len(self.tasks):
                j = i + 1
                if key[i] is not None:
                    while (j < len(self.tasks) and key[j] is not None and key[j][0] is key[i][0]
                           and key[j][1] is key[i][1]):
                        j += 1
                if j - i > 1:
                    runs.append(key[i][0]([k[2:] for k in key[i:j]], key[i][1]))
                else:
                    runs.append(self.tasks[i])
                i = j
        self._plan = (key, runs)
        return runs


def _positions(state, point_set) -> torch.Tensor:
    """The points' world positions ``(B, K, 3)``: :meth:`KinematicState.positions`, or the ``p``
    column of the point data for a state without it."""
    if hasattr(state, "positions"):
        return state.positions(point_set)
    return state.point_data(point_set)[..., -3]


def _same(old: list, new: list) -> bool:
    """Whether two plan keys match: the same objects, and equal gains and float offsets."""
    if len(old) != len(new):
        return False
    for a, b in zip(old, new):
        if a is None or b is None:
            if a is not b:
                return False
            continue
        if len(a) != len(b):
            return False
        for x, y in zip(a, b):  # tensors and point sets: the same objects; numbers: equal
            if x is not y and not (isinstance(x, float) and isinstance(y, float) and x == y):
                return False
    return True


class _Run:
    """Consecutive tasks of one kind on one robot PointSet, evaluated together.

    ``counts`` is each task's number of rows. Rows come task by task, each task's point by point as
    the task stacks them; ``gains`` ``(R, 3)`` holds each row's ``(−Kp, −Kd, −1)``.
    """

    def __init__(self, point_set, widths: list[int], gains: list[tuple[float, float]]):
        """``widths``: rows per point of each task (in the run's stacked layout, point-major)."""
        self.point_set = point_set
        k = len(point_set.links)
        total = sum(widths)
        order, rows_gains, self.counts = [], [], []
        start = 0
        for width, (kp, kd) in zip(widths, gains):
            for point in range(k):
                order += [point * total + start + i for i in range(width)]
            rows_gains += [[-kp, -kd, -1.0]] * (k * width)
            self.counts.append(k * width)
            start += width
        # Evaluated point-major over all tasks' rows; the order puts them task by task.
        self.order = None if order == list(range(len(order))) else torch.tensor(order)
        self.gains = torch.tensor(rows_gains, dtype=torch.float64)  # (R, 3)

    def _by_task(self, rows: torch.Tensor) -> torch.Tensor:
        return rows if self.order is None else rows[:, self.order]

    def _pd(self, data: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``A``, ``b`` from ``[J_e | e | ė | J̇_e q̇]`` rows ``(B, R, n + 3)``."""
        return data[..., :-3], torch.linalg.vecdot(data[..., -3:], self.gains)


class _LinearRun(_Run):
    """Linear point tasks: with the point data ``X`` ``(B, K, 3, n + 3)`` = ``[J | p | ṗ | J̇q̇]`` and
    the stacked maps ``M = [M_1; …; M_r]`` ``(D, 3)``, ``Y = M X`` holds every task's
    ``[J_e | e − c | ė | J̇_e q̇]``; ``b = −Kp (e − c) − Kd ė − J̇_e q̇ − Kp c`` with each row's own
    gains.
    """

    def __init__(self, maps: list[tuple], point_set):
        k = len(point_set.links)
        widths = [m[0].shape[0] for m in maps]
        super().__init__(point_set, widths, [(kp, kd) for _, _, kp, kd in maps])
        self.matrix = torch.cat([m[0] for m in maps]).to(torch.float64)  # (D, 3)
        constants = []
        for (matrix, offset, kp, kd), width in zip(maps, widths):
            c = torch.as_tensor(offset, dtype=torch.float64).expand(k, width)
            constants += [c[point] for point in range(k)]
        self.offsets = torch.cat(constants)  # (R,) the c of every row, in task order
        self.constants = self.offsets * self.gains[:, 0]  # (R,) −Kp c

    def rows(self, state) -> tuple[torch.Tensor, torch.Tensor]:
        data = state.point_data(self.point_set)  # (B, K, 3, n + 3)
        b, k, _, c = data.shape
        y = self._by_task((self.matrix @ data).reshape(b, -1, c))  # (B, R, n + 3)
        A, b = self._pd(y)
        return A, b + self.constants

    def errors(self, state) -> torch.Tensor:
        """``e = M p + c`` of every row, ``(B, R)``."""
        p = _positions(state, self.point_set)  # (B, K, 3)
        return self._by_task((p @ self.matrix.T).reshape(p.shape[0], -1)) + self.offsets


class _DistanceRun(_Run):
    """Distance tasks: every term ``(M_j, c_j, r_j)`` of every task in one matrix product
    ``[M_1; …; M_J] X``, then one norm of all ``M_j p + c_j`` and ``e = r_j − ‖·‖``."""

    def __init__(self, maps: list[tuple], point_set):
        k = len(point_set.links)
        widths = [m[0].shape[0] for m in maps]  # terms per point
        super().__init__(point_set, widths, [(kp, kd) for *_, kp, kd in maps])
        matrices = torch.cat([m[0] for m in maps]).to(torch.float64)  # (J, 3, 3)
        self.terms = matrices.shape[0]
        self.matrix = matrices.reshape(-1, 3)  # (3J, 3)
        offsets, radii = [], []
        for matrix, offset, radius, *_ in maps:
            offsets += [offset] * k
            radii += [radius] * k
        # Per row in task order: each task's (K·J_t) rows are its terms repeated for every point.
        self.offsets = torch.cat(offsets).to(torch.float64)  # (R, 3)
        self.radii = torch.cat(radii).to(torch.float64)[:, None]  # (R, 1)

    def rows(self, state) -> tuple[torch.Tensor, torch.Tensor]:
        data = state.point_data(self.point_set)  # (B, K, 3, n + 3)
        b, k, _, c = data.shape
        y = self._by_task((self.matrix @ data).reshape(b, k * self.terms, 3, c))  # (B, R, 3, n + 3)
        y[..., -3] += self.offsets
        e = Quantity.from_data(y).norm().affine(-1.0, self.radii)  # (B, R, 1, n + 3)
        return self._pd(e.data[:, :, 0])

    def errors(self, state) -> torch.Tensor:
        """``e = r − ‖M p + c‖`` of every row, ``(B, R)``."""
        p = _positions(state, self.point_set)  # (B, K, 3)
        v = self._by_task((p @ self.matrix.T).reshape(p.shape[0], -1, 3)) + self.offsets  # (B, R, 3)
        return self.radii[:, 0] - torch.linalg.vector_norm(v, dim=-1)
