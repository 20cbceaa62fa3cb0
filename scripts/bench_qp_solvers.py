"""Time one hierarchical solve per control step: HierarchicalQP (PIQP, reused) vs qpsolvers.

Stacks like the controller's: level 0 has 2n joint bounds plus obstacle-like rows (24 rows
for n = 3, 28 for n = 7); level 1 a 2- or 3-row task; level 2 an n-row posture task. In the
"near" scenario some level-0 rows are violated at x = 0 (the robot is at a limit), in the
"free" one none is. The qpsolvers baselines solve the same levels in the same way (explicit
slacks, higher levels frozen with the same bands) with a new solver on every call.

    .venv/bin/python scripts/bench_qp_solvers.py [--stacks 100] [--repeats 5]

Prints a table of µs per full solve (median over stacks) and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import qpsolvers

from nullspace_rl.hqp import HierarchicalQP, Level

LAM, EQ_BAND, INEQ_BAND = 5e-5, 1e-5, 1e-6


def random_stack(rng: np.random.Generator, n: int, near: bool) -> list[Level]:
    m_obstacles = 18 if n == 3 else 14
    bounds = np.vstack([np.eye(n), -np.eye(n)])
    planes = rng.standard_normal((m_obstacles, n))
    limits = Level(
        A_ineq=np.vstack([bounds, planes]),
        b_ineq=np.concatenate([rng.uniform(0.5, 3.0, 2 * n), rng.uniform(-0.3 if near else 0.2, 2.0, m_obstacles)]),
    )
    m_task = 2 if n == 3 else 3
    task = Level(A_eq=rng.standard_normal((m_task, n)), b_eq=3.0 * rng.standard_normal(m_task))
    posture = Level(A_eq=np.eye(n), b_eq=rng.standard_normal(n))
    return [limits, task, posture]


def band_scale(Ax: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(np.abs(b), np.abs(Ax)), 1.0)


def qpsolvers_hierarchy(levels: list[Level], n: int, solver: str, **settings) -> np.ndarray | None:
    """The same hierarchy, one qpsolvers call per level (variables [x, w_ineq, w_eq])."""
    G_f, h_f = np.zeros((0, n)), np.zeros(0)
    x = np.zeros(n)
    for level in levels:
        mi, me = level.m_ineq, level.m_eq
        A_in, A_eq = level.A_ineq.reshape(mi, n), level.A_eq.reshape(me, n)
        P = np.diag(np.concatenate([np.full(n, LAM), np.ones(mi + me)]))
        G = np.vstack([np.hstack([G_f, np.zeros((len(h_f), mi + me))]),
                       np.hstack([A_in, -np.eye(mi), np.zeros((mi, me))])])
        h = np.concatenate([h_f, level.b_ineq])
        A = np.hstack([A_eq, np.zeros((me, mi)), -np.eye(me)])
        z = qpsolvers.solve_qp(P, np.zeros(n + mi + me), G, h, A if me else None, level.b_eq if me else None,
                               solver=solver, **settings)
        if z is None:
            return None
        x = z[:n]
        if mi:
            Ax = A_in @ x
            G_f = np.vstack([G_f, A_in])
            h_f = np.concatenate([h_f, np.maximum(Ax, level.b_ineq) + INEQ_BAND * band_scale(Ax, level.b_ineq)])
        if me:
            Ax = A_eq @ x
            band = EQ_BAND * band_scale(Ax, level.b_eq)
            G_f = np.vstack([G_f, A_eq, -A_eq])
            h_f = np.concatenate([h_f, Ax + band, -Ax + band])
    return x


def time_per_solve(solve, stacks, repeats: int) -> tuple[float, list]:
    """Median over stacks of the best of ``repeats`` timings, in µs, and the solutions."""
    times, xs = [], []
    for levels in stacks:
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            x = solve(levels)
            best = min(best, time.perf_counter() - t0)
        times.append(best)
        xs.append(x)
    return float(np.median(times) * 1e6), xs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    piqp_settings = dict(HierarchicalQP(1).settings)
    daqp_settings = {"primal_tol": 1e-10, "dual_tol": 1e-10}
    summary: dict[str, dict[str, float]] = {}
    print(f"{'n':>3} {'level 0':<7} {'solver':<32} {'us/solve':>9} {'max |x - x_hqp|':>16} {'failed':>7}")
    for n, near in ((3, True), (3, False), (7, True), (7, False)):
        scenario = "near" if near else "free"
        rng = np.random.default_rng(args.seed + n)
        stacks = [random_stack(rng, n, near) for _ in range(args.stacks)]
        bands = dict(regularization=LAM, equality_band=EQ_BAND, inequality_band=INEQ_BAND)
        qp, qp_no_shortcut = HierarchicalQP(n, **bands), HierarchicalQP(n, **bands, shortcut=False)
        candidates = {
            "hqp (PIQP reused)": lambda L: qp.solve(L).x,
            "hqp (PIQP reused, no shortcut)": lambda L: qp_no_shortcut.solve(L).x,
            "qpsolvers piqp (new each call)": lambda L: qpsolvers_hierarchy(L, n, "piqp", **piqp_settings),
            "qpsolvers daqp": lambda L: qpsolvers_hierarchy(L, n, "daqp", **daqp_settings),
            "qpsolvers quadprog": lambda L: qpsolvers_hierarchy(L, n, "quadprog"),
        }
        reference = None
        row = summary[f"n={n} {scenario}"] = {}
        for name, solve in candidates.items():
            if name.startswith("qpsolvers") and name.split()[1] not in qpsolvers.available_solvers:
                continue
            us, xs = time_per_solve(solve, stacks, args.repeats)
            if reference is None:
                reference = xs
            failed = sum(x is None for x in xs)
            diffs = [np.abs(x - r).max() for x, r in zip(xs, reference) if x is not None and r is not None]
            print(f"{n:>3} {scenario:<7} {name:<32} {us:>9.1f} {max(diffs, default=np.nan):>16.1e} {failed:>7}")
            row[name] = round(us, 1)
        calls = np.mean([sum(it > 0 for it in qp.solve(L).iterations) for L in stacks])
        print(f"{'':>11} PIQP calls per solve with the shortcut: {calls:.2f} of 3")
    print(json.dumps({"us_per_solve": summary, "levels": "ineq 24/28 rows, eq 2/3 rows, eq n rows"}))


if __name__ == "__main__":
    main()
