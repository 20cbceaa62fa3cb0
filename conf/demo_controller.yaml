# scripts/demo_controller.py: the 3-DOF arm under the Table I stack, driven by random task-space
# acceleration commands at the RL level, simulated in MuJoCo with velocity-controlled joints.
defaults:
  - stack: planar3_table1
  - _self_

robot: planar3
start_q: [0.3, -0.8, -1.3]
control_rate_hz: 100      # the hierarchical QP runs at this rate (physics timestep 0.002 s in the MJCF)
command_rate_hz: 10       # a new random command this often, held in between
duration_s: 60.0
command_bound: 1.0        # random commands uniform in [-bound, bound]^2 (m/s^2)
regularization: 5.0e-5    # λ of ½(‖w‖² + λ‖q̈‖²)
qp_solver: piqp           # the HierarchicalQP backend: piqp (the default of the stack) or daqp
seed: 0

hydra:
  run:
    dir: outputs/demo_controller/${now:%Y-%m-%d_%H-%M-%S}
