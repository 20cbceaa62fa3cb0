# @package _global_
# Ablation of the book task's phases: NAF with the null space on panda_book with the reference's C0
# (the end-effector cuboid) and C1's top alone on the book corners (a plane keeping them below
# z = 0.8, on C0's second level beside the end-effector cuboid), and the safe-entry switch without
# tolerance, 3 seeds at the 0.02 m threshold. What it changes: docs/training.md, "The book: what
# exploration has to find". Hydra merges lists whole, so C0's levels and the switch are written out;
# tests/test_experiment.py checks that they differ from conf/env/panda_book.yaml only in what this
# comment names.
#   python scripts/train.py +experiment=book_c0_top
defaults:
  - override /hydra/launcher: parallel

env:
  safety:
    phases:
      C0:
        levels:
          - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
          - - {type: box, name: c0_cuboid, points: ee, lower: [-0.2, -0.1, 0.0], upper: [0.2, 0.2, 0.9], kp: 1.0, kd: 2.0}
            - {type: plane, name: c1_top, points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3], normal: [0.0, 0.0, -1.0], offset: -0.8, kp: 1.0, kd: 2.0}
          - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
          - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
    switches:
      - from: C0
        to: C1
        condition:
          type: all
          of:
            - {type: points_above, points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3], height: 0.555}
            - {type: target_phase_safe}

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
    subdir: ${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/c0_top_${safety.threshold}/seed${seed}
