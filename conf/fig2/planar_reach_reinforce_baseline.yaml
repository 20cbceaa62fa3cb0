# @package _global_
# Fig. 2 (b), 3-DOF reaching, baseline: REINFORCE. The run of `table2` (conf/experiment/table2.yaml), in its directory.
defaults:
  - override /env: planar_reach
  - override /algo: reinforce
  - override /safety: baseline

hydra:
  sweep:
    subdir: table2/${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}/seed${seed}
