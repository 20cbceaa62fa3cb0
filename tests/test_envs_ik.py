"""solve_site_ik keeps q within [lower, upper] (its IKResult contract)."""

import mujoco
import numpy as np

from nullspace_rl.envs import solve_site_ik
from nullspace_rl.robot import asset_path, load_robot


def _planar():
    robot = load_robot("planar3")
    return robot, mujoco.MjModel.from_xml_path(asset_path("planar3"))


def _ee_at(model, robot, q):
    data = mujoco.MjData(model)
    data.qpos[robot.qpos_indices] = q
    mujoco.mj_kinematics(model, data)
    return data.site(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")).xpos.copy()


def test_a_start_outside_the_limits_is_clipped_even_when_it_solves_the_target():
    """q0 puts the end effector on the target but joint 0 beyond its bound: the result stays in bounds."""
    robot, model = _planar()
    lo, hi = -1.0 * np.ones(3), 1.0 * np.ones(3)
    q0 = np.array([1.5, -0.5, 0.4])
    target = _ee_at(model, robot, q0)
    r = solve_site_ik(model, ["ee"], [target], q0, robot.qpos_indices, robot.qvel_indices, lo, hi, iterations=50)
    assert np.all(r.q >= lo) and np.all(r.q <= hi), r.q
    np.testing.assert_allclose(r.error, np.linalg.norm(_ee_at(model, robot, r.q) - target), atol=1e-12)


def test_a_target_reachable_only_beyond_the_limits_is_approached_within_them():
    robot, model = _planar()
    lo, hi = -0.5 * np.ones(3), 0.5 * np.ones(3)
    target = _ee_at(model, robot, np.array([1.2, -0.3, 0.2]))  # joint 0 at 1.2 is needed
    r = solve_site_ik(model, ["ee"], [target], np.zeros(3), robot.qpos_indices, robot.qvel_indices, lo, hi,
                      iterations=200)
    assert np.all(r.q >= lo) and np.all(r.q <= hi), r.q
    assert r.error > 1e-3  # out of reach within the limits
