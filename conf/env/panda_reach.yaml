# Franka Panda reaching (paper Sec. V-B, Fig. 2c, Table II; numbers from the reference's
# "Franka Panda reaching"). Used by nullspace_rl.envs.make_env("panda_reach").
#
# The environment's action is the joint velocity command (rad/s, bounded by the controller limit
# set's 2 rad/s); the null-space projection transform builds its stacks from `safety` below. All
# scene geometry (table, planes, goal) is visual only (no contacts).
name: panda_reach

robot:
  asset: panda            # nullspace_rl/robot/assets/panda.xml
  end_effector: ee        # site 0.1 m beyond the flange along its z axis
  limits: controller      # the reference's controller limits (tighter than Franka's hardware)
  # Base placement (our choice; the reference's world frame is not the base frame). The reset pose
  # puts the end effector at (0.248, 0, 0.380) in the base frame, pointing down. With the base on a
  # table top at z = 0.5, at x = 0.4, turned by 180 deg (facing -x, into the workspace box):
  #   - reset end effector at (0.152, 0, 0.880) world: inside the box, 0.148 m from x = 0.3 and
  #     0.18 m above z = 0.7;
  #   - goal (-0.2, 0, 0.72) kept as in the reference: (0.6, 0, 0.22) in the base frame, reachable
  #     within the controller joint limits (IK: q = (0, 0.226, 0, -2.122, 0, 2.494, 0.84), all
  #     limits with margin), 0.387 m from the reset end effector;
  #   - the robot's column (radius 0.065 about x = 0.4) stands outside the box (x <= 0.3).
  # Other placements were worse: with the base turned by 0 deg both the reset point and the goal sit
  # near the box's x = -0.3 face, a few cm apart.
  base: {pos: [0.4, 0.0, 0.5], yaw_deg: 180.0}

control_timestep: 0.01    # s; controller period (100 Hz), a whole multiple of the physics 0.002 s
start_q: [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84]   # rad; reset pose at rest (= posture)

goal: [-0.2, 0.0, 0.72]   # m, world frame (reference)

reward:                   # eq. (10) without the constraint term (added by the monitor transform)
  distance_weight: 10.0   # alpha_0
  success_distance: 0.02  # m; bonus and termination when ||p - goal|| < this
  success_bonus: 500.0

scene:
  light: {pos: [0.0, 0.0, 3.0], dir: [0.0, 0.0, -1.0]}
  camera: {pos: [-1.4, -1.6, 1.7], target: [0.05, 0.0, 0.9]}
  floor: {half_size: [2.0, 2.0], rgba: [0.85, 0.85, 0.85, 1.0]}
  table: {pos: [0.65, 0.0, 0.25], half_size: [0.35, 0.4, 0.25], rgba: [0.55, 0.4, 0.3, 1.0]}  # top at z = 0.5
  goal_rgba: [0.1, 0.8, 0.1, 0.6]   # a sphere of radius reward.success_distance
  constraints:            # how the stack's planes are drawn (nullspace_rl.envs.scene)
    center: [0.0, 0.0, 1.0]          # centre of the workspace box: each face drawn around it
    plane_half_size: [0.3, 0.3]      # m; so the six faces draw the box itself
    plane_half_thickness: 0.002
    cylinder_half_height: 0.05
    phase_rgba: {C0: [0.2, 0.4, 1.0, 0.15]}

# Constraint stack. Level 0: joint limits (controller set); level 1: the workspace box
# z in [0.7, 1.3], x, y in [-0.3, 0.3] as six planes (the reference's planes); level 2: the RL task
# (3-D end-effector acceleration); level 3: posture (the reset pose).
safety:
  phases:            # one phase, C0
    C0:
      levels:
        - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
        - - {type: plane, name: down_plane, points: ee, normal: [0.0, 0.0, 1.0], offset: 0.7, kp: 1.0, kd: 2.0}
          - {type: plane, name: up_plane, points: ee, normal: [0.0, 0.0, -1.0], offset: -1.3, kp: 1.0, kd: 2.0}
          - {type: plane, name: left_plane, points: ee, normal: [1.0, 0.0, 0.0], offset: -0.3, kp: 1.0, kd: 2.0}
          - {type: plane, name: right_plane, points: ee, normal: [-1.0, 0.0, 0.0], offset: -0.3, kp: 1.0, kd: 2.0}
          - {type: plane, name: back_plane, points: ee, normal: [0.0, 1.0, 0.0], offset: -0.3, kp: 1.0, kd: 2.0}
          - {type: plane, name: front_plane, points: ee, normal: [0.0, -1.0, 0.0], offset: -0.3, kp: 1.0, kd: 2.0}
        - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
        # nominal_q: relative interpolation of this file's start_q (works when nested under `env`).
        - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
