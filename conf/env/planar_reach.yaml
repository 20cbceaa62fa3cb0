# 3-DOF planar reaching (paper Sec. V-B, Fig. 1a, Table I; numbers from the reference's
# "3-DOF planar reaching"). Used by nullspace_rl.envs.make_env("planar_reach").
#
# The environment's action is the joint velocity command (rad/s, bounded by the limit set's velocity
# limits); the policy's task-space command is turned into it by the null-space projection transform,
# which builds its stacks from `safety` below. All scene geometry is visual only (no contacts).
name: planar_reach

robot:
  asset: planar3          # nullspace_rl/robot/assets/planar3.xml, base at the world origin
  end_effector: ee        # site at the tip of the last link
  limits: controller      # the controller limit set (equal to the hardware set for this arm)

control_timestep: 0.01    # s; the controller period (100 Hz), a whole multiple of the physics 0.002 s
start_q: [0.3, -0.8, -1.3]  # rad; reset pose, at rest (q_dot = 0); end effector at (0.486, 0.215)

goal: [-0.2, -0.5]        # m, in the x-y plane (z = 0)

reward:                   # eq. (10) without the constraint term (added by the monitor transform)
  distance_weight: 10.0   # alpha_0: r = -alpha_0 * ||p - goal||
  success_distance: 0.02  # m; success when ||p - goal|| < this: bonus, episode terminates
  success_bonus: 500.0

scene:
  light: {pos: [0.0, 0.0, 3.0], dir: [0.0, 0.0, -1.0]}
  camera: {pos: [0.0, 0.0, 2.4], target: [0.0, 0.0, 0.0]}   # top-down view
  goal_rgba: [0.1, 0.8, 0.1, 0.6]   # the goal is a sphere of radius reward.success_distance
  constraints:            # how the stack's planes and cylinders are drawn (nullspace_rl.envs.scene)
    center: [0.0, 0.0, 0.0]          # planes drawn around this point's projection onto them
    plane_half_size: [0.6, 0.05]     # m; along the plane (horizontal, vertical)
    plane_half_thickness: 0.002
    cylinder_half_height: 0.05       # the cylinders are infinite; drawn this tall around z = 0
    phase_rgba: {C0: [0.2, 0.4, 1.0, 0.3]}

# Constraint stack: the same stack as conf/stack/planar3_table1.yaml (kept equal by
# tests/test_envs_config.py). Level 0: joint limits, self-collision; level 1: planes and cylinders;
# level 2: the RL task; level 3: posture (the reset pose).
safety:
  phases:            # one phase, C0
    C0:
      levels:
        - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
          - type: self_collision
            name: self_collision
            point: ee
            # The end effector stays outside a capsule around the first link and the base.
            capsules:
              - {link: link1, start: [0.0, 0.0, 0.0], end: [0.5, 0.0, 0.0], radius: 0.05, spacing: 0.04}
            kp: 1.0
            kd: 2.0
        - - {type: plane, name: back_plane, points: ee, normal: [0.0, 1.0, 0.0], offset: -0.6, kp: 1.0, kd: 2.0}
          - {type: plane, name: front_plane, points: ee, normal: [0.0, -1.0, 0.0], offset: -0.6, kp: 1.0, kd: 2.0}
          - {type: plane, name: left_plane, points: ee, normal: [1.0, 0.0, 0.0], offset: -0.6, kp: 1.0, kd: 2.0}
          - {type: plane, name: right_plane, points: ee, normal: [-1.0, 0.0, 0.0], offset: -0.6, kp: 16.0, kd: 9.0}
          - {type: cylinder, name: obstacle_1, points: ee, center: [0.3, 0.2, 0.0], axis: [0.0, 0.0, 1.0], radius: 0.1, kp: 1.0, kd: 2.0}
          - {type: cylinder, name: obstacle_2, points: ee, center: [0.2, -0.1, 0.0], axis: [0.0, 0.0, 1.0], radius: 0.1, kp: 1.0, kd: 2.0}
          - {type: cylinder, name: obstacle_3, points: ee, center: [0.4, -0.4, 0.0], axis: [0.0, 0.0, 1.0], radius: 0.1, kp: 1.0, kd: 2.0}
        - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}
        # nominal_q: relative interpolation of this file's start_q (works when nested under `env`).
        - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
