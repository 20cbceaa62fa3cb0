# @package _global_
# Table II and Fig. 2 (a)-(c): DDPG, NAF, REINFORCE x null space / baseline x both reaching tasks x
# 3 seeds, 200 episodes each (conf/train/<env>.yaml).
#   python scripts/train.py +experiment=table2 [hydra.launcher.n_jobs=2]
defaults:
  - override /hydra/launcher: parallel

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env: planar_reach,panda_reach
      algo: ddpg,naf,reinforce
      safety: nullspace,baseline
      seed: 0,1,2
  sweep:
    dir: multirun/table2
