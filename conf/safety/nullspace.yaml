# The paper's method: the projection solves the env's full stacks (constraints above the RL task).
mode: nullspace
threshold: 0.02         # m (or rad); a constraint error above this is a violation
penalty_weight: 1.0     # alpha_1 of eq. (10)/(11): reward -= alpha_1 * e on violation
terminate: true         # a violation ends the episode (as a termination)
regularization: 5.0e-5  # lambda of 1/2(|w|^2 + lambda |qdd|^2)
qp_solver: piqp         # piqp, or daqp (faster; a level it fails on is re-solved by PIQP; docs/performance.md)
qp:                     # the hierarchical QP's numerics (nullspace_rl.hqp.HierarchicalQP, docs/controller.md)
  equality_band: 1.0e-5     # half-width of a higher level's frozen equality row (times max(1, |b|, |A x*|))
  inequality_band: 1.0e-6   # room left to a higher level's frozen inequality row (the same scale)
  eps_abs: 1.0e-11          # PIQP's residual and duality-gap tolerances (DAQP: primal tolerance)
  eps_rel: 1.0e-11          # ... relative ones (DAQP: dual tolerance)
  max_iter: 100             # PIQP's iterations per attempt
command_bound: 1.0      # the policy's task-space command lies in [-bound, bound]^d (m/s^2); action_scale 1.0
