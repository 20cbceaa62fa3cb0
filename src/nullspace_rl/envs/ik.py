"""A small position-level inverse kinematics on MuJoCo sites (damped least squares, box joint limits).

Used to construct configurations numerically: a pose whose end effector is at the goal (tests),
a pose holding the book at given corner positions (how the book task's reset pose was found).
Several sites at once fix an orientation too (e.g. the book's four corners).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from nullspace_rl.robot.model import name_to_id


class IKResult(NamedTuple):
    q: np.ndarray  # (n,) joint positions, within [lower, upper]
    error: float  # largest site position error (m) at q
    iterations: int


def solve_site_ik(
    model: mujoco.MjModel,
    sites: Sequence[str],
    targets,
    q0,
    qpos_indices,
    qvel_indices,
    lower=None,
    upper=None,
    *,
    iterations: int = 2000,
    damping: float = 1e-2,
    step: float = 0.5,
    tol: float = 1e-6,
    posture_weight: float = 0.0,
) -> IKResult:
    """Joint positions putting each site ``sites[k]`` at ``targets[k]`` (world, metres).

    Iterates ``q ← clip(q + step · Jᵀ (J Jᵀ + λ² I)⁻¹ e, lower, upper)`` from ``q0`` (other joints of
    the model stay at ``qpos0``). With ``posture_weight > 0`` a pull ``posture_weight · (q0 − q)`` is
    added in the null space of ``J`` (keeps the solution near ``q0``). Works on its own ``MjData``.
    """
    data = mujoco.MjData(model)
    qpos_idx = np.asarray(qpos_indices)
    dof_idx = np.asarray(qvel_indices)
    q0 = np.asarray(q0, dtype=np.float64)
    q = q0.copy()
    lo = np.full_like(q, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
    hi = np.full_like(q, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
    q = np.clip(q, lo, hi)
    targets = np.asarray(targets, dtype=np.float64).reshape(len(sites), 3)
    site_ids = []
    for s in sites:
        sid = name_to_id(model, mujoco.mjtObj.mjOBJ_SITE, s, "site")
        if sid < 0:
            raise ValueError(f"no site named {s!r}")
        site_ids.append(sid)
    jacp = np.zeros((3, model.nv))
    n = q.shape[0]
    err_max = np.inf
    it = 0
    for it in range(1, iterations + 1):
        data.qpos[qpos_idx] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        errs, jacs = [], []
        for sid, target in zip(site_ids, targets):
            errs.append(target - data.site_xpos[sid])
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            jacs.append(jacp[:, dof_idx].copy())
        e = np.concatenate(errs)
        err_max = float(np.max(np.linalg.norm(e.reshape(-1, 3), axis=1)))
        if err_max < tol:
            break
        J = np.vstack(jacs)
        JJt = J @ J.T + damping**2 * np.eye(J.shape[0])
        dq = J.T @ np.linalg.solve(JJt, e)
        if posture_weight > 0:
            pinv = J.T @ np.linalg.solve(JJt, np.eye(J.shape[0]))
            dq = dq + (np.eye(n) - pinv @ J) @ (posture_weight * (q0 - q))
        q = np.clip(q + step * dq, lo, hi)
    data.qpos[qpos_idx] = q
    mujoco.mj_kinematics(model, data)
    err = max(float(np.linalg.norm(t - data.site_xpos[s])) for s, t in zip(site_ids, targets))
    return IKResult(q, err, it)
