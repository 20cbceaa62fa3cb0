"""Rows of several tasks at one state, stacked in order, with fewer tensor operations.

A control step evaluates many small tasks at one state; at small batch sizes the cost is the number
of tensor operations, not their size. :class:`TaskStack` returns exactly the concatenation of the
tasks' own :meth:`~nullspace_rl.tasks.Task.rows`, but evaluates each run of consecutive
:class:`~nullspace_rl.tasks.geometry.LinearPointTask` s on the same points (e.g. the planes of a
workspace, all on the end effector) together: their maps ``M_t`` are stacked into one matrix, so
the whole run costs one matrix product with the point data and a few operations for ``b``, instead
of several per task.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .base import Task
from .geometry import LinearPointTask


class TaskStack:
    """The rows of ``tasks`` at a state, in order, as one ``(A, b)`` pair.

    ``rows(state)`` equals ``(cat([t.rows(state).A ...], 1), cat([t.rows(state).b ...], 1))``,
    rounding aside; the tasks' ``equality`` flags are not looked at (stack tasks of one kind, or
    split the rows afterwards with the returned counts).
    """

    def __init__(self, tasks: Sequence[Task]):
        self.tasks = list(tasks)
        self._plan = None  # (key, [run, ...]) where a run is a task or a _LinearRun

    def rows(self, state) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        """``A`` ``(B, m, n)``, ``b`` ``(B, m)`` and each task's number of rows (summing to ``m``)."""
        robot = getattr(state, "robot", None)
        pieces_A, pieces_b, counts = [], [], []
        for run in self._runs(robot, state):
            if isinstance(run, _LinearRun):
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
        return torch.cat(pieces_A, dim=1), torch.cat(pieces_b, dim=1), counts

    def _runs(self, robot, state) -> list:
        """The tasks grouped into runs, rebuilt when a task's map, gains or points change."""
        fusable = robot is not None and hasattr(state, "point_data")
        key = []
        for t in self.tasks:
            if fusable and isinstance(t, LinearPointTask):
                matrix, offset = t.linear_map()
                key.append((t.points.for_robot(robot), matrix, offset, t.kp, t.kd))
            else:
                key.append(None)
        plan = self._plan
        if plan is not None and _same(plan[0], key):
            return plan[1]
        runs, i = [], 0
        with torch.inference_mode(False):  # kept across calls: never an inference tensor
            while i < len(self.tasks):
                j = i + 1
                if key[i] is not None:
                    while j < len(self.tasks) and key[j] is not None and key[j][0] is key[i][0]:
                        j += 1
                if j - i > 1:
                    runs.append(_LinearRun(self.tasks[i:j], [k[1:] for k in key[i:j]], key[i][0]))
                else:
                    runs.append(self.tasks[i])
                i = j
        self._plan = (key, runs)
        return runs


def _same(old: list, new: list) -> bool:
    """Whether two plan keys match: the same objects, and equal gains and float offsets."""
    if len(old) != len(new):
        return False
    for a, b in zip(old, new):
        if a is None or b is None:
            if a is not b:
                return False
            continue
        ps_a, m_a, c_a, kp_a, kd_a = a
        ps_b, m_b, c_b, kp_b, kd_b = b
        if ps_a is not ps_b or m_a is not m_b or kp_a != kp_b or kd_a != kd_b:
            return False
        if c_a is not c_b and not (isinstance(c_a, float) and isinstance(c_b, float) and c_a == c_b):
            return False
    return True


class _LinearRun:
    """Consecutive linear point tasks on one robot PointSet, as one matrix product.

    With the point data ``X`` ``(B, K, 3, n + 3)`` = ``[J | p | ṗ | J̇q̇]`` and the stacked maps
    ``M = [M_1; …; M_r]`` ``(D, 3)``, ``Y = M X`` holds every task's ``[J_e | e − c | ė | J̇_e q̇]``;
    rows are reordered task by task (then point by point, as each task stacks them), ``A = J_e`` and
    ``b = −Kp (e − c) − Kd ė − J̇_e q̇ − Kp c`` with each row's own gains.
    """

    def __init__(self, tasks: list[LinearPointTask], maps: list[tuple], point_set):
        self.point_set = point_set
        k = len(point_set.links)
        matrices, gains, constants, order, self.counts = [], [], [], [], []
        start = 0
        total = sum(m[0].shape[0] for m in maps)
        for matrix, offset, kp, kd in maps:
            d = matrix.shape[0]
            matrices.append(matrix.to(torch.float64))
            c = torch.as_tensor(offset, dtype=torch.float64).expand(k, d)
            for point in range(k):
                order += [point * total + start + i for i in range(d)]
                gains += [[-kp, -kd, -1.0]] * d
                constants.append(-kp * c[point])
            self.counts.append(k * d)
            start += d
        self.matrix = torch.cat(matrices)  # (D, 3)
        self.order = None if order == list(range(len(order))) else torch.tensor(order)
        self.gains = torch.tensor(gains, dtype=torch.float64)  # (R, 3)
        self.constants = torch.cat(constants)  # (R,)

    def rows(self, state) -> tuple[torch.Tensor, torch.Tensor]:
        data = state.point_data(self.point_set)  # (B, K, 3, n + 3)
        b, k, _, c = data.shape
        y = (self.matrix @ data).reshape(b, -1, c)  # (B, K·D, n + 3)
        if self.order is not None:
            y = y[:, self.order]
        return y[..., :-3], torch.linalg.vecdot(y[..., -3:], self.gains) + self.constants
