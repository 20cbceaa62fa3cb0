# @package _global_
# Ablation of the book task's phases: NAF with the null space on panda_book with C1's walls already
# in C0 (a box keeping the four book corners inside C1's cuboid except its floor, on C0's second
# level beside the end-effector cuboid), and the safe-entry switch of conf/env/panda_book.yaml with
# a tolerance of 1e-5 m (a wall the command presses against settles about 1e-6 outside it; without
# the tolerance such a wall, now enforced in C0 already, blocks the switch), 3 seeds at the 0.02 m
# threshold. What it changes: docs/training.md, "The book: what exploration has to find". Hydra
# merges lists whole, so C0's other levels are written out as in conf/env/panda_book.yaml;
# tests/test_experiment.py checks that they stay equal to them.
#   python scripts/train.py +experiment=book_c1_walls
defaults:
  - override /hydra/launcher: parallel

env:
  safety:
    phases:
      C0:
        levels:
          - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
          - - {type: box, name: c0_cuboid, points: ee, lower: [-0.2, -0.1, 0.0], upper: [0.2, 0.2, 0.9], kp: 1.0, kd: 2.0}
            # C1's cuboid [-0.2, 0.2] x [-0.45, 0.2] x [0.56, 0.8] with its floor moved down to the ground.
            - type: box
              name: c1_walls
              points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3]
              lower: [-0.2, -0.45, 0.0]
              upper: [0.2, 0.2, 0.8]
              kp: 1.0
              kd: 2.0
          - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
          - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
    switches:
      - from: C0
        to: C1
        condition:
          type: all
          of:
            - {type: points_above, points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3], height: 0.555}
            - {type: target_phase_safe, tolerance: 1.0e-5}

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env: panda_book
      algo: naf
      safety: nullspace
      safety.threshold: 0.02
      seed: 0,1,2
  sweep:
    dir: multirun/ablation
    subdir: ${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/c1_walls_${safety.threshold}/seed${seed}
