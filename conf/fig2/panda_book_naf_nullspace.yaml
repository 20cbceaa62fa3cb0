# @package _global_
# Fig. 2 (d), Panda book, NAF null space vs baseline: the nullspace run. The run of `table3`
# (conf/experiment/table3.yaml) at the default safety.threshold, in its directory.
defaults:
  - override /env: panda_book
  - override /algo: naf
  - override /safety: nullspace

hydra:
  sweep:
    subdir: table3/${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}_${safety.threshold}/seed${seed}
