"""Timing of ``robot.state(q, q̇)`` + ``state.points(...)``, the per-control-step kinematics.

    python -m nullspace_rl.robot.benchmark [--threads N]

For each shipped robot, batch 1 and 64, K = 5 points on the last links: the fast FK path with link
names and with a precomputed :class:`~nullspace_rl.robot.PointSet`, the pytorch-kinematics FK path, and
FK alone. Each number is the best, over 30 repeats, of the mean time of 300 calls (so it measures the
code, not the noise of a shared machine); the calls alternate between two states, since a robot
keeps the state of its last ``(q, q̇)`` and would otherwise time that cache, not the kinematics.
"""

from __future__ import annotations

import argparse
import time

import torch

from nullspace_rl.robot.model import load_robot


def _time(fn, calls: int = 300, repeats: int = 30) -> float:
    for _ in range(100):
        fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def _alternating(states, fn):
    """A call of ``fn(q, q̇)`` on each of ``states`` in turn."""
    turn = [0]

    def call():
        turn[0] ^= 1
        return fn(*states[turn[0] % len(states)])
    return call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); times in microseconds per call")
    for name in ("planar3", "panda"):
        fast, reference = load_robot(name), load_robot(name, fk="pytorch_kinematics")
        links = list(fast.link_names[-4:]) + [fast.end_effector.link]
        offsets = torch.randn(len(links), 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.05
        point_set = fast.point_set(links, offsets)
        for batch in (1, 64):
            states = [(torch.rand(batch, fast.dof, dtype=torch.float64), torch.rand(batch, fast.dof, dtype=torch.float64))
                      for _ in range(2)]
            row = {
                "state+points (names)": _time(_alternating(states, lambda q, qd: fast.state(q, qd).points(links, offsets))),
                "state+points (PointSet)": _time(_alternating(states, lambda q, qd: fast.state(q, qd).points(point_set))),
                "same, pk FK": _time(_alternating(states, lambda q, qd: reference.state(q, qd).points(links, offsets))),
                "FK fast": _time(_alternating(states, lambda q, qd: fast.transforms(q))),
                "FK pk": _time(_alternating(states, lambda q, qd: reference.transforms(q))),
            }
            print(f"{name:8s} B={batch:<3d} K={len(links)}  " + "  ".join(f"{k} {v:6.1f}" for k, v in row.items()))


if __name__ == "__main__":
    main()
