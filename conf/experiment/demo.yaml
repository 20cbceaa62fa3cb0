# @package _global_
# The README's main job: NAF in the null space on planar_reach, a short run that finishes in minutes
# on a laptop CPU. Curves: <run dir>/episodes.jsonl and <run dir>/logs/train/scalars/*.csv.
#   python scripts/train.py +experiment=demo
defaults:
  - override /env: planar_reach
  - override /algo: naf
  - override /safety: nullspace

train:
  episodes: 20

hydra:
  run:
    dir: outputs/demo/${now:%Y-%m-%d_%H-%M-%S}
