# @package _global_
# Table III and Fig. 2 (d): NAF null space / baseline on panda_book x both violation thresholds
# x 3 seeds, 100 episodes each. The monitor ends an episode at its run's safety.threshold, so each
# column of Table III (conf/report.yaml thresholds) needs runs of its own; scripts/report.py counts
# every run at its own threshold, and Fig. 2 (d) shows the runs at 0.02 m.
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
      safety.threshold: 0.02,0.05
      seed: 0,1,2
  sweep:
    dir: multirun/table3
    # one directory per threshold: <env>/<algo>/<safety>_<threshold>/seed<seed>
    subdir: ${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}_${safety.threshold}/seed${seed}
