# @package _global_
# Fig. 2 alone: the 33 runs its four panels draw, each a run of table2 or table3 written into that
# experiment's directory (conf/fig2/<run>.yaml), so that the tables' multiruns then reuse them:
# (a) DDPG, NAF, REINFORCE with the null space on planar_reach, (b) their baselines there, (c) the
# three with the null space on panda_reach, (d) NAF null space and baseline on panda_book at the
# default safety.threshold; x 3 seeds.
#   python scripts/train.py +experiment=fig2 [hydra.launcher.n_jobs=2]
#   python scripts/report.py multirun/table2 multirun/table3
# Once a run has finished, table2/table3 refuse its directory unless resume=true (which trains it no
# further), e.g. python scripts/train.py +experiment=table2 resume=true.
defaults:
  - override /hydra/launcher: parallel

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +fig2: planar_reach_ddpg_nullspace,planar_reach_naf_nullspace,planar_reach_reinforce_nullspace,planar_reach_ddpg_baseline,planar_reach_naf_baseline,planar_reach_reinforce_baseline,panda_reach_ddpg_nullspace,panda_reach_naf_nullspace,panda_reach_reinforce_nullspace,panda_book_naf_nullspace,panda_book_naf_baseline
      seed: 0,1,2
  sweep:
    dir: multirun   # + each run's subdir (conf/fig2/): table2/<env>/<algo>/<safety>/seed<seed>, table3/...
