# @package _global_
# The whole pipeline in a minute: two algorithms x both safety modes on planar_reach, one seed,
# 2 short episodes each. Used by the test suite (multirun -> scripts/report.py).
#   python scripts/train.py +experiment=quick
defaults:
  - override /hydra/launcher: basic

train:
  episodes: 2
episode:
  max_policy_steps: 10
algo:
  batch_size: 8
  updates_per_episode: 2
progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env: planar_reach
      algo: naf,reinforce
      safety: nullspace,baseline
      seed: 0
  sweep:
    dir: multirun/quick
