# @package _global_
# Fig. 2 (a), 3-DOF reaching, null space: REINFORCE. The run of `table2` (conf/experiment/table2.yaml), in its directory.
defaults:
  - override /env: planar_reach
  - override /algo: reinforce
  - override /safety: nullspace

hydra:
  sweep:
    subdir: table2/${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}/seed${seed}
