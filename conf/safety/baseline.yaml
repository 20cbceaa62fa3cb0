# The paper's baseline: the projection solves the RL task alone; the monitor still measures every
# constraint of the full stacks, so both modes are measured the same way. Everything else as nullspace.
defaults:
  - nullspace
  - _self_

mode: baseline
