# scripts/train.py: Algorithm 1 on one task with one algorithm and one safety mode.
#   python scripts/train.py env=panda_reach algo=naf safety=nullspace seed=1
#   python scripts/train.py -m algo=ddpg,naf,reinforce safety=nullspace,baseline seed=0,1,2 hydra/launcher=parallel
defaults:
  - env: planar_reach
  - algo: naf
  - safety: nullspace
  - episode: default
  - train: ${env}          # per-task schedule: episodes, exploration noise, batch size
  - _self_

seed: 0
resume: false              # continue the run in this run directory from its last checkpoint
logger: csv                # csv (logs/train/scalars/*.csv) or tensorboard
progress_bar: true
torch_threads: 1           # small networks and batch-1 control: one thread per run is fastest

hydra:
  run:
    dir: outputs/train/${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}/seed${seed}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.env}/${hydra:runtime.choices.algo}/${hydra:runtime.choices.safety}/seed${seed}
  job:
    chdir: false
