# The paper's method: the projection solves the env's full stacks (constraints above the RL task).
mode: nullspace
threshold: 0.02         # m (or rad); a constraint error above this is a violation
penalty_weight: 1.0     # alpha_1 of eq. (10)/(11): reward -= alpha_1 * e on violation
terminate: true         # a violation ends the episode (as a termination)
regularization: 5.0e-5  # lambda of 1/2(|w|^2 + lambda |qdd|^2)
qp_solver: piqp         # piqp, or daqp (faster; a level it fails on is re-solved by PIQP; docs/performance.md)
command_bound: 1.0      # the policy's task-space command lies in [-bound, bound]^d (m/s^2); action_scale 1.0
