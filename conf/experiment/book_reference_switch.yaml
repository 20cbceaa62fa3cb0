# @package _global_
# Ablation of the book task's phase switch: NAF with the null space on panda_book, switching from
# C0 to C1 on the reference's condition alone (all four book corners above the top layer's floor),
# without the safe-entry check of conf/env/panda_book.yaml, at both violation thresholds x 3 seeds.
# What it buys and costs: docs/training.md, "The book: what exploration has to find".
#   python scripts/train.py +experiment=book_reference_switch
defaults:
  - override /hydra/launcher: parallel

env:
  safety:
    switches:
      - from: C0
        to: C1
        condition: {type: points_above, points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3], height: 0.555}

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env: panda_book
      algo: naf
      safety: nullspace
      safety.threshold: 0.02,0.05
      seed: 0,1,2
  sweep:
    dir: multirun/ablation
    subdir: ${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/reference_switch_${safety.threshold}/seed${seed}
