# scripts/bench_qp_solvers.py: the QP backends on the controller's own QPs.
#   python scripts/bench_qp_solvers.py [backends=[piqp,daqp]] [passes=5]
defaults:
  - bench_controller   # the planar and panda cases, control_dt, regularization, the number of states (repeats), seed
  - _self_

backends: [piqp, daqp, quadprog]   # piqp, daqp: HierarchicalQP, solvers set up once and updated; quadprog: qpsolvers, a new solve per call
reference: daqp                    # every backend's x is compared with this one's
passes: 5                          # every timed figure is the best of this many passes over the stacks
solver_settings: {piqp: {}, daqp: {}}   # settings over HierarchicalQP's own (e.g. +solver_settings.piqp.preconditioner_iter=0)

hydra:
  run:
    dir: outputs/bench_qp_solvers/${now:%Y-%m-%d_%H-%M-%S}
