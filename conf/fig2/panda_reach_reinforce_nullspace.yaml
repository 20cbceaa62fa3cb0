# @package _global_
# Fig. 2 (c), Panda reaching, null space: REINFORCE. The run of `table2` (conf/experiment/table2.yaml), in its directory.
defaults:
  - override /env: panda_reach
  - override /algo: reinforce
  - override /safety: nullspace

hydra:
  sweep:
    subdir: table2/${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}/seed${seed}
