# @package _global_
# Table III and Fig. 2 (d): NAF null space / baseline on panda_book x 3 seeds, 100 episodes each.
# Violations are counted by scripts/report.py at the thresholds report.thresholds (0.02 and 0.05 m)
# from each episode's largest constraint error; the monitor ends an episode at safety.threshold.
#   python scripts/train.py +experiment=table3
defaults:
  - override /hydra/launcher: parallel

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env: panda_book
      algo: naf
      safety: nullspace,baseline
      seed: 0,1,2
  sweep:
    dir: multirun/table3
