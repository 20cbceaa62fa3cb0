"""A tiny MuJoCo-backed TorchRL env around the planar3 asset, used by the transforms' tests.

``Planar3Env``: action = joint velocity command (the asset's velocity actuators, bounded by their
ctrlrange); observations ``joint_position``, ``joint_velocity`` and ``ee_position`` (site ``ee``);
reward ``−‖ee_xy − goal‖``; truncation after ``max_steps``; batch size ``[]`` or ``[B]`` (one
MjData per element; honours the ``"_reset"`` and ``"_step"`` masks). For each call of ``_step``,
``step_log`` records the joint positions of the stepped elements before stepping and ``action_log``
the action received.

``KinematicEnv``: the same arm as a kinematic integrator, for specs and batching corner cases
(non-batch-locked envs, extra observations, other done flags).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import torch
import yaml
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

from nullspace_rl.control import HierarchicalController, build_levels
from nullspace_rl.robot import asset_path

START_Q = (0.3, -0.8, -1.3)
GOAL = (-0.2, -0.5)
#: The 3-DOF arm's Table I stack as a plain spec, and the controller period of the test env.
STACK = yaml.safe_load((Path(__file__).parents[1] / "conf" / "stack" / "planar3_table1.yaml").read_text())["levels"]
DT = 0.01


def table1(robot, dt=DT):
    """The Table I stack's controller for ``robot``."""
    return HierarchicalController(robot, build_levels(robot, STACK, dt), dt)


class Planar3Env(EnvBase):
    batch_locked = True

    def __init__(self, batch_size=(), control_dt=0.01, start_q=START_Q, goal=GOAL, max_steps=1000):
        super().__init__(batch_size=torch.Size(batch_size), device="cpu")
        self.model = mujoco.MjModel.from_xml_path(asset_path("planar3"))
        self.substeps = round(control_dt / self.model.opt.timestep)
        self.control_dt = control_dt
        self.count = max(1, math.prod(self.batch_size))
        self.datas = [mujoco.MjData(self.model) for _ in range(self.count)]
        self.ee = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.start_q = np.asarray(start_q, dtype=float)
        self.goal = np.asarray(goal, dtype=float)
        self.max_steps = max_steps
        self.steps = np.zeros(self.count, dtype=np.int64)
        self.step_log: list[np.ndarray] = []
        self.action_log: list[np.ndarray] = []
        b = tuple(self.batch_size)
        ctrl = torch.as_tensor(self.model.actuator_ctrlrange[:, 1], dtype=torch.float64)
        self.action_spec = Bounded(low=-ctrl.expand(*b, 3), high=ctrl.expand(*b, 3), shape=(*b, 3), dtype=torch.float64)
        self.observation_spec = Composite(
            joint_position=Unbounded(shape=(*b, 3), dtype=torch.float64),
            joint_velocity=Unbounded(shape=(*b, 3), dtype=torch.float64),
            ee_position=Unbounded(shape=(*b, 3), dtype=torch.float64),
            shape=b,
        )
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float64)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=b)

    def _obs(self) -> dict[str, torch.Tensor]:
        b = tuple(self.batch_size)
        q = np.stack([d.qpos.copy() for d in self.datas])
        qd = np.stack([d.qvel.copy() for d in self.datas])
        ee = np.stack([d.site_xpos[self.ee].copy() for d in self.datas])
        return {
            "joint_position": torch.from_numpy(q).reshape(*b, 3),
            "joint_velocity": torch.from_numpy(qd).reshape(*b, 3),
            "ee_position": torch.from_numpy(ee).reshape(*b, 3),
        }

    def _mask(self, td, key) -> np.ndarray:
        m = None if td is None else td.get(key, None)
        if m is None:
            return np.ones(self.count, dtype=bool)
        return m.reshape(self.count).cpu().numpy()

    def _reset(self, tensordict=None, **kwargs):
        for i in np.flatnonzero(self._mask(tensordict, "_reset")):
            d = self.datas[i]
            mujoco.mj_resetData(self.model, d)
            d.qpos[:] = self.start_q
            mujoco.mj_forward(self.model, d)
            self.steps[i] = 0
        b = tuple(self.batch_size)
        out = self._obs()
        for k in ("done", "terminated", "truncated"):
            out[k] = torch.zeros(*b, 1, dtype=torch.bool)
        return TensorDict(out, batch_size=self.batch_size)

    def _step(self, tensordict):
        b = tuple(self.batch_size)
        action = tensordict.get("action").reshape(self.count, 3).detach().cpu().numpy()
        active = self._mask(tensordict, "_step")
        self.action_log.append(action.copy())
        self.step_log.append(np.stack([self.datas[i].qpos.copy() for i in np.flatnonzero(active)]))
        for i in np.flatnonzero(active):
            d = self.datas[i]
            d.ctrl[:] = action[i]
            for _ in range(self.substeps):
                mujoco.mj_step(self.model, d)
            mujoco.mj_forward(self.model, d)  # site_xpos at the new qpos (mj_step leaves it one step behind)
            self.steps[i] += 1
        out = self._obs()
        ee = out["ee_position"].reshape(self.count, 3)[:, :2].numpy()
        reward = -np.linalg.norm(ee - self.goal, axis=-1)
        truncated = torch.from_numpy(self.steps >= self.max_steps).reshape(*b, 1)
        out["reward"] = torch.from_numpy(reward).reshape(*b, 1)
        out["truncated"] = truncated
        out["terminated"] = torch.zeros(*b, 1, dtype=torch.bool)
        out["done"] = truncated.clone()
        return TensorDict(out, batch_size=self.batch_size)

    def logged_actions(self, n: int) -> torch.Tensor:
        """The last ``n`` actions received, ``(n, *batch_size, 3)``."""
        return torch.from_numpy(np.stack(self.action_log[-n:])).reshape(n, *self.batch_size, 3)

    def _set_seed(self, seed):
        return seed


class KinematicEnv(EnvBase):
    """The planar3 arm as a kinematic integrator without MuJoCo: action = joint velocity ``q̇``,
    ``q ← q + q̇·dt``; reward 0, never done.

    ``batch_locked=False`` lets an env of batch size ``[]`` reset and step tensordicts of any batch.
    ``extra_obs`` adds float observations ``(1,)`` of those names (holding 7); ``done_keys`` are the
    done flags declared and returned.
    """

    def __init__(self, batch_size=(), batch_locked=True, start_q=START_Q, extra_obs=(),
                 done_keys=("done", "terminated", "truncated")):
        super().__init__(batch_size=torch.Size(batch_size), device="cpu")
        self._batch_locked = batch_locked
        self.start_q = start_q
        self.extra_obs = list(extra_obs)
        self.returned_done_keys = list(done_keys)
        b = tuple(self.batch_size)
        self.action_spec = Bounded(-2.0, 2.0, shape=(*b, 3), dtype=torch.float64)
        obs = {k: Unbounded(shape=(*b, 3), dtype=torch.float64) for k in ("joint_position", "joint_velocity")}
        obs.update({k: Unbounded(shape=(*b, 1), dtype=torch.float64) for k in self.extra_obs})
        self.observation_spec = Composite(obs, shape=b)
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float64)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool)
        self.full_done_spec = Composite({k: flag.clone() for k in done_keys}, shape=b)

    def _out(self, q, qd, batch, reward):
        out = TensorDict(joint_position=q, joint_velocity=qd, batch_size=batch)
        for k in self.extra_obs:
            out[k] = torch.full((*batch, 1), 7.0, dtype=torch.float64)
        for k in self.returned_done_keys:
            out[k] = torch.zeros(*batch, 1, dtype=torch.bool)
        if reward:
            out["reward"] = torch.zeros(*batch, 1, dtype=torch.float64)
        return out

    def _reset(self, tensordict=None, **kwargs):
        batch = self.batch_size if tensordict is None or self.batch_locked else tensordict.batch_size
        q = torch.tensor(self.start_q, dtype=torch.float64).expand(*batch, 3).clone()
        return self._out(q, torch.zeros_like(q), batch, reward=False)

    def _step(self, tensordict):
        qd = tensordict["action"].clone()
        return self._out(tensordict["joint_position"] + qd * DT, qd, tensordict.batch_size, reward=True)

    def _set_seed(self, seed):
        return seed


def test_planar3_env_specs():
    check_env_specs(Planar3Env())
    check_env_specs(Planar3Env(batch_size=(2,)))
    check_env_specs(KinematicEnv())
    check_env_specs(KinematicEnv(batch_size=(2,)))


def test_planar3_env_follows_velocity_commands():
    env = Planar3Env()
    td = env.reset()
    td["action"] = torch.tensor([0.5, 0.0, -0.5], dtype=torch.float64)
    for _ in range(20):
        td = env.step(td)["next"].set("action", td["action"])
    assert torch.allclose(td["joint_velocity"], td["action"], atol=1e-2)
