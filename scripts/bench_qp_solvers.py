"""The QP backends on the controller's own QPs: PIQP and DAQP (``HierarchicalQP``) and quadprog.

The level stacks are those the two controllers of ``scripts/bench_controller.py`` (the 3-DOF Table I
stack and the Panda reaching stack) build at that script's batch-1 states (``conf/bench_controller.yaml``:
near the start pose, random velocities and commands). On the same stacks, for each backend of
``backends``:

- ``piqp``, ``daqp``: :class:`~nullspace_rl.hqp.HierarchicalQP` with that backend, solvers set up
  once per level and updated, as in the controller (the closed-form shortcut where it applies);
- ``quadprog``: the same hierarchy (explicit slacks, the higher levels frozen with the same bands)
  written out per level and solved by ``qpsolvers.solve_qp(..., solver="quadprog")``, a new
  solve per call.

Figures: µs per hierarchical solve (mean over the stacks, best of ``passes`` passes); per level,
the cost of solving the first ``p + 1`` levels minus that of the first ``p``; for ``HierarchicalQP``
the share of stacks on which a level needed its solver (the shortcut did not apply) and the mean
iterations there; the largest ``|x − x_ref|`` against the ``reference`` backend; and the failed
solves. Prints a table and, as its last line, JSON.

    python scripts/bench_qp_solvers.py [backends=[piqp,daqp]] [passes=5] [+solver_settings.piqp.eps_abs=1e-13]
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path

import hydra
import numpy as np
import qpsolvers
import torch
from omegaconf import DictConfig

from bench_controller import _controller, _states  # scripts/ is on sys.path when this script runs
from nullspace_rl.hqp import HierarchicalQP, Level
from nullspace_rl.settings import choices, file_settings, integer, known

HQP_BACKENDS = ("piqp", "daqp")
QPSOLVERS_BACKENDS = ("quadprog",)


def collect_stacks(case: DictConfig, cfg: DictConfig, rng: np.random.Generator) -> list[list[Level]]:
    """The controller's levels (numpy, one stack per state) at ``cfg.repeats`` batch-1 states of ``case``."""
    controller = _controller(case, cfg, "piqp")
    stacks = []
    for q, qd, command in _states(case, 1, cfg.repeats, rng):
        controller.command_task.set_command(command)
        with torch.inference_mode():
            rows = controller.level_rows(controller.state(q, qd))
        stacks.append([Level(*(None if a is None else a[0].copy() for a in level)) for level in rows])
    return stacks


def band_scale(Ax: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(np.abs(b), np.abs(Ax)), 1.0)


def qpsolvers_hierarchy(levels: list[Level], qp: HierarchicalQP, solver: str) -> np.ndarray | None:
    """``x`` of the hierarchy ``HierarchicalQP`` solves, one ``qpsolvers`` call per level.

    Level ``p``: min ½(‖w‖² + λ‖x‖²) over ``[x, w_ineq, w_eq]`` s.t. ``A_ineq x − w_ineq ≤ b_ineq``,
    ``A_eq x − w_eq = b_eq`` and, for every higher level with optimum ``x*`` and ``s = max(1, |b|,
    |A x*|)`` per row, ``A_ineq x ≤ max(A_ineq x*, b_ineq) + inequality_band·s`` and
    ``|A_eq (x − x*)| ≤ equality_band·s``. None when a level fails.
    """
    n, lam = qp.n, qp.regularization
    G_f, h_f = np.zeros((0, n)), np.zeros(0)
    x = np.zeros(n)
    for level in levels:
        mi, me = level.m_ineq, level.m_eq
        A_in, A_eq = level.A_ineq.reshape(mi, n), level.A_eq.reshape(me, n)
        P = np.diag(np.concatenate([np.full(n, lam), np.ones(mi + me)]))
        G = np.vstack([np.hstack([G_f, np.zeros((len(h_f), mi + me))]),
                       np.hstack([A_in, -np.eye(mi), np.zeros((mi, me))])])
        h = np.concatenate([h_f, level.b_ineq])
        A = np.hstack([A_eq, np.zeros((me, mi)), -np.eye(me)])
        z = qpsolvers.solve_qp(P, np.zeros(n + mi + me), G if len(h) else None, h if len(h) else None,
                               A if me else None, level.b_eq if me else None, solver=solver)
        if z is None:
            return None
        x = z[:n]
        if mi:
            Ax = A_in @ x
            G_f = np.vstack([G_f, A_in])
            h_f = np.concatenate([h_f, np.maximum(Ax, level.b_ineq) + qp.inequality_band * band_scale(Ax, level.b_ineq)])
        if me:
            Ax = A_eq @ x
            band = qp.equality_band * band_scale(Ax, level.b_eq)
            G_f = np.vstack([G_f, A_eq, -A_eq])
            h_f = np.concatenate([h_f, Ax + band, -Ax + band])
    return x


def check_backends(cfg: DictConfig) -> None:
    """Refuse, before any work, an unknown or missing backend, a reference outside ``backends``, a
    number of states or passes that is not a positive integer, and ``solver_settings`` that are not
    a mapping of the hierarchical QP's backends (PIQP, DAQP) to mappings of settings (the settings
    themselves are checked by ``HierarchicalQP``), or a setting the script does not have (a misspelt
    one would be ignored)."""
    known("", cfg, file_settings(Path(__file__).resolve().parents[1] / "conf" / "bench_qp_solvers.yaml"))
    for key in ("repeats", "passes"):
        integer(key, cfg[key], 1)
    for backend in choices("backends", cfg.backends, (*HQP_BACKENDS, *QPSOLVERS_BACKENDS)):
        if backend in QPSOLVERS_BACKENDS and backend not in qpsolvers.available_solvers:
            raise ValueError(f"backends: {backend!r} is not installed (pip install {backend}, or the 'bench' extra)")
    if cfg.reference not in cfg.backends:
        raise ValueError(f"reference {cfg.reference!r} must be one of backends {list(cfg.backends)}")
    settings = cfg.solver_settings
    if not isinstance(settings, Mapping):
        raise ValueError(f"solver_settings: expected a mapping of backend to settings, got {settings!r}")
    for backend, given in settings.items():
        if backend not in HQP_BACKENDS:  # a mistyped name would leave the backend's defaults, silently
            raise ValueError(f"solver_settings.{backend}: not a backend of the hierarchical QP; known: {list(HQP_BACKENDS)}")
        if given is not None and not isinstance(given, Mapping):
            raise ValueError(f"solver_settings.{backend}: expected a mapping of settings, got {given!r}")


def solver_for(backend: str, n: int, cfg: DictConfig):
    """``(levels -> x or None, its HierarchicalQP)`` for a backend of :func:`check_backends`. PIQP and
    DAQP solve with that ``HierarchicalQP`` (``cfg.solver_settings[backend]`` over its own settings);
    quadprog solves the hierarchy it defines (bands and λ) with :func:`qpsolvers_hierarchy`."""
    if backend in QPSOLVERS_BACKENDS:
        qp = HierarchicalQP(n, regularization=cfg.regularization)
        return (lambda levels: qpsolvers_hierarchy(levels, qp, backend)), qp
    settings = dict(cfg.solver_settings.get(backend) or {})
    qp = HierarchicalQP(n, regularization=cfg.regularization, solver=backend, solver_settings=settings)

    def solve(levels):
        result = qp.solve(levels)
        return result.x if result.ok else None

    return solve, qp


def mean_us(solve, stacks, passes: int) -> tuple[float, list]:
    """Mean µs of ``solve`` over the stacks, best of ``passes`` passes, and the last pass's solutions."""
    best, xs = np.inf, []
    for _ in range(passes):
        start = time.perf_counter()
        xs = [solve(levels) for levels in stacks]
        best = min(best, (time.perf_counter() - start) / len(stacks) * 1e6)
    return best, xs


def bench_case(stacks: list[list[Level]], n: int, cfg: DictConfig) -> dict:
    """Every backend's figures on ``stacks`` (see the module docstring)."""
    num_levels = len(stacks[0])
    out = {}
    for backend in cfg.backends:
        prefix_us = [0.0]
        for p in range(num_levels):
            solve, _ = solver_for(backend, n, cfg)
            us, xs = mean_us(solve, [levels[: p + 1] for levels in stacks], cfg.passes)
            prefix_us.append(us)
        row = {"us_per_solve": prefix_us[-1], "level_us": list(np.diff(prefix_us)),
               "failed": sum(x is None for x in xs), "x": xs}
        if backend in HQP_BACKENDS:
            _, qp = solver_for(backend, n, cfg)
            iterations = np.array([qp.solve(levels).iterations for levels in stacks])  # (stacks, levels)
            used = iterations > 0
            row["solver_used"] = list(used.mean(0))
            row["iterations"] = [float(iterations[used[:, p], p].mean()) if used[:, p].any() else 0.0
                                 for p in range(num_levels)]
        out[backend] = row
    reference = out[cfg.reference]["x"]
    for row in out.values():
        diffs = [np.abs(x - r).max() for x, r in zip(row.pop("x"), reference) if x is not None and r is not None]
        row["max_x_difference"] = float(max(diffs, default=np.nan))
    return out


@hydra.main(config_path="../conf", config_name="bench_qp_solvers", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_backends(cfg)
    rng = np.random.default_rng(cfg.seed)
    results = {}
    for name in ("planar", "panda"):
        case = cfg[name]
        stacks = collect_stacks(case, cfg, rng)
        results[name] = bench_case(stacks, len(case.q), cfg)
        sizes = [f"{lv.m_ineq}+{lv.m_eq}" for lv in stacks[0]]
        print(f"{name}: {len(stacks)} stacks, rows per level (inequality+equality) {', '.join(sizes)}")
        print(f"  {'backend':<10}{'µs/solve':>10}  {'µs per level':<30}{'solver used, iterations':<40}"
              f"{f'max |x − x_{cfg.reference}|':>20}{'failed':>8}")
        for backend, r in results[name].items():
            levels = " ".join(f"{v:.0f}" for v in r["level_us"])
            used = " ".join(f"{u:.0%}/{it:.1f}" for u, it in zip(r.get("solver_used", []), r.get("iterations", [])))
            print(f"  {backend:<10}{r['us_per_solve']:>10.1f}  {levels:<30}{used or '—':<40}"
                  f"{r['max_x_difference']:>20.1e}{r['failed']:>8}")
    print(json.dumps({name: {b: {k: _rounded(k, v) for k, v in r.items()} for b, r in res.items()}
                      for name, res in results.items()}))


def _rounded(key: str, value):
    if key == "max_x_difference" or isinstance(value, int):
        return value
    if isinstance(value, list):
        return [round(float(v), 3 if key == "solver_used" else 1) for v in value]
    return round(float(value), 1)


if __name__ == "__main__":
    main()
