# The 3-DOF planar arm's stack of tasks (paper Table I; numbers from the original setup).
# Level 0: joint limits and self-collision; level 1: workspace planes and cylinder obstacles;
# level 2: the RL task (2-D end-effector acceleration in the x-y plane); level 3: posture.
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
  - - {type: posture, name: posture, nominal_q: [0.3, -0.8, -1.3], kp: 1.0, kd: 2.0}
