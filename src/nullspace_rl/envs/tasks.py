"""dm_control tasks of the paper's three experiments: velocity-commanded arms, shaped rewards.

**Action** (all tasks): the joint velocity command ``q̇_cmd`` (rad/s), one entry per robot joint in
the robot's joint order, bounded by the robot limit set's velocity limits; it is clipped to those
bounds and written to the joints' velocity actuators (``data.ctrl[actuators] = q̇_cmd``; the actuator
of each joint is found from ``actuator_trnid``, so actuator order need not be joint order).

**Observations** (float64, one key each): ``joint_position`` ``q``, ``joint_velocity`` ``q̇``, and
``goal_error`` (reaching: end effector − goal, 2-D in the plane for the planar arm, 3-D for the
Panda) or ``corner_error`` (book: each corner's ``(y, z)`` minus its target line's ``(y, z)``, 4 × 2
numbers, corner by corner); and ``success`` (bool, ``(1,)``): the goal is reached at this state.

**Reward** (paper eq. 10 / 11 without the constraint term, which the monitor transform adds):
``r = −α0 · dist`` with ``dist = ‖p − p_goal‖`` (reaching) or ``Σᵢ δᵢ`` (book, ``δᵢ`` the distance
of corner ``i`` to its target line, which runs along world x: the norm of the corner's ``(y, z)``
offset from the line's); when ``dist < success_distance`` the bonus is added and the episode
terminates (discount 0). There is no time limit here: episode length is enforced above.
"""

from __future__ import annotations

import collections

import numpy as np
from dm_control.suite import base
from dm_env import specs

from nullspace_rl.control import velocity_actuators
from nullspace_rl.robot import Robot


class VelocityArmTask(base.Task):
    """Shared part: reset to ``start_q`` at rest, joint velocity action, distance-shaped reward.

    Subclasses define :meth:`task_error` (the goal-related observation) and :meth:`distance`.
    """

    #: Name of the goal-related observation key.
    error_key = "goal_error"

    def __init__(self, physics, robot: Robot, start_q, reward: dict, random=None):
        super().__init__(random=random)
        self.robot = robot
        self._qpos = np.asarray(robot.qpos_indices)
        self._qvel = np.asarray(robot.qvel_indices)
        self._actuators = velocity_actuators(physics.model.ptr, robot)
        self.start_q = np.asarray(start_q, dtype=np.float64)
        self.velocity_limit = robot.limits.velocity.numpy().astype(np.float64)
        self.distance_weight = float(reward["distance_weight"])
        self.success_distance = float(reward["success_distance"])
        self.success_bonus = float(reward["success_bonus"])
        self._error_dim = int(self.task_error(physics).shape[0])

    # -------------------------------------------------------------------------------------- dm_control
    def action_spec(self, physics):
        return specs.BoundedArray(
            shape=(self.robot.dof,), dtype=np.float64, minimum=-self.velocity_limit, maximum=self.velocity_limit,
            name="joint_velocity_command",
        )

    def observation_spec(self, physics):
        n = self.robot.dof
        return collections.OrderedDict(
            joint_position=specs.Array((n,), np.float64, name="joint_position"),
            joint_velocity=specs.Array((n,), np.float64, name="joint_velocity"),
            **{self.error_key: specs.Array((self._error_dim,), np.float64, name=self.error_key)},
            success=specs.Array((1,), bool, name="success"),
        )

    def initialize_episode(self, physics):
        physics.data.qpos[self._qpos] = self.start_q
        physics.data.qvel[self._qvel] = 0.0
        physics.data.ctrl[:] = 0.0
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        """The joint velocity command ``action`` (one finite number per joint), clipped to the limits,
        into the actuators; anything else is refused (NaN would reach MuJoCo as a physics error)."""
        action = np.asarray(getattr(action, "continuous_actions", action), dtype=np.float64)
        if action.shape != self.velocity_limit.shape:
            raise ValueError(f"action: the joint velocity command must have shape {self.velocity_limit.shape} "
                             f"(one value per joint), got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action: the joint velocity command must be finite, got {action.tolist()}")
        physics.data.ctrl[self._actuators] = np.clip(action, -self.velocity_limit, self.velocity_limit)

    def get_observation(self, physics):
        return collections.OrderedDict(
            joint_position=physics.data.qpos[self._qpos].astype(np.float64),
            joint_velocity=physics.data.qvel[self._qvel].astype(np.float64),
            **{self.error_key: self.task_error(physics)},
            success=np.array([self.success(physics)]),
        )

    def get_reward(self, physics) -> float:
        dist = self.distance(physics)
        reward = -self.distance_weight * dist
        if dist < self.success_distance:
            reward += self.success_bonus
        return float(reward)

    def get_termination(self, physics):
        """0.0 (terminate, not a truncation) on success, else None."""
        return 0.0 if self.success(physics) else None

    # ------------------------------------------------------------------------------------------ goal
    def success(self, physics) -> bool:
        return bool(self.distance(physics) < self.success_distance)

    def task_error(self, physics) -> np.ndarray:
        raise NotImplementedError

    def distance(self, physics) -> float:
        raise NotImplementedError


class ReachTask(VelocityArmTask):
    """Bring the end-effector site to ``goal`` (2 numbers: x, y in the plane; or 3 numbers: x, y, z)."""

    def __init__(self, physics, robot: Robot, start_q, goal, reward: dict, end_effector: str = "ee", random=None):
        self.goal = np.asarray(goal, dtype=np.float64)
        self._ee = physics.model.name2id(end_effector, "site")
        super().__init__(physics, robot, start_q, reward, random=random)

    def task_error(self, physics) -> np.ndarray:
        return physics.data.site_xpos[self._ee][: self.goal.shape[0]].astype(np.float64) - self.goal

    def distance(self, physics) -> float:
        return float(np.linalg.norm(self.task_error(physics)))


class BookTask(VelocityArmTask):
    """Bring each book corner ``i`` to its target line ``lines[i]`` (a line along world x at ``(y, z)``)."""

    error_key = "corner_error"

    def __init__(self, physics, robot: Robot, start_q, corner_sites, lines, reward: dict, random=None):
        self.lines = np.asarray(lines, dtype=np.float64).reshape(-1, 2)
        self._corners = np.array([physics.model.name2id(s, "site") for s in corner_sites])
        if len(self._corners) != len(self.lines):
            raise ValueError(f"{len(corner_sites)} corners but {len(self.lines)} target lines")
        super().__init__(physics, robot, start_q, reward, random=random)

    def corner_offsets(self, physics) -> np.ndarray:
        """``(K, 2)``: each corner's ``(y, z)`` minus its line's ``(y, z)``."""
        return physics.data.site_xpos[self._corners][:, 1:].astype(np.float64) - self.lines

    def task_error(self, physics) -> np.ndarray:
        return self.corner_offsets(physics).reshape(-1)

    def distance(self, physics) -> float:
        return float(np.linalg.norm(self.corner_offsets(physics), axis=1).sum())
