# scripts/bench_controller.py: cost of one control step (kinematics of every task point + every QP
# level) for the 3-DOF stack and a Panda stack, and of one MuJoCo physics step.
defaults:
  - stack@planar.stack: planar3_table1
  - _self_

planar:
  robot: planar3
  limits: hardware
  q: [0.3, -0.8, -1.3]
  command_dim: 2

# The Panda reaching stack (joint limits, the four-plus-two workspace planes, the RL task, posture)
# with the robot's base at the origin: the workspace box is the reference's 0.6 × 0.6 × 0.6 m box
# placed around the reset pose's end-effector point (0.25, 0, 0.38) in the base frame. Only the cost
# is measured here, so the box's exact placement does not matter beyond keeping the start pose inside.
panda:
  robot: panda
  limits: controller
  q: [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84]
  command_dim: 3
  stack:
    levels:
      - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
        - {type: plane, name: floor, points: ee, normal: [0, 0, 1], offset: 0.1, kp: 1.0, kd: 2.0}
        - {type: plane, name: ceiling, points: ee, normal: [0, 0, -1], offset: -0.7, kp: 1.0, kd: 2.0}
        - {type: plane, name: back, points: ee, normal: [1, 0, 0], offset: -0.05, kp: 1.0, kd: 2.0}
        - {type: plane, name: front, points: ee, normal: [-1, 0, 0], offset: -0.55, kp: 1.0, kd: 2.0}
        - {type: plane, name: left, points: ee, normal: [0, 1, 0], offset: -0.3, kp: 1.0, kd: 2.0}
        - {type: plane, name: right, points: ee, normal: [0, -1, 0], offset: -0.3, kp: 1.0, kd: 2.0}
      - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
      - - {type: posture, name: posture, nominal_q: [0.0, -1.17, 0.0, -2.85, 0.0, 1.82, 0.84], kp: 1.0, kd: 2.0}

control_dt: 0.01
regularization: 5.0e-5
qp_solvers: [piqp, daqp]  # HierarchicalQP backends, each timed on the same states (piqp: the default)
batch: 64
repeats: 300          # timed control steps per case at batch 1 (a tenth of that at batch 64)
physics_repeats: 5000
seed: 0
torch_threads: 1      # one core, as the target is stated
compile_kinematics: false   # also time the Panda kinematics (and with the rows) under torch.compile (minutes more)
compile_options: {}         # inductor options of those compiles, e.g. +compile_options.cpp_wrapper=true
compiled_controller: false  # also time every backend with HierarchicalController(compile=True)
breakdown: false            # also split a Panda step at batch 1 into its sections, with their torch calls
qp_only: false              # also time HierarchicalQP.solve_batch alone on the levels of the same states ...
qp_passes: 5                # ... best of this many passes

hydra:
  run:
    dir: outputs/bench_controller/${now:%Y-%m-%d_%H-%M-%S}
