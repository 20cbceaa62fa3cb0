# scripts/evaluate.py: run a policy for N episodes on a task, with the null space or the baseline.
defaults:
  - env: planar_reach
  - safety: nullspace
  - episode: default
  - _self_

policy: random     # "random" (uniform commands in the action bounds), "constant" (the command below),
                   # "toward_goal" (the full command towards the goal, reaching tasks) or the path of a run's policy.pt
                   # (not its checkpoint.pt, which holds the training state)
command: null      # policy=constant: the command, e.g. [-1.0, -0.5]
run: null          # a training run's directory: its policy.pt on its own env, safety and episode settings
episodes: 20
seed: 0

hydra:
  output_subdir: null   # scripts/evaluate.py writes .hydra/ itself, once the directory is its own
  run:
    # <env>/<safety>: the run's own with run=<dir> (scripts/evaluate.py's output_subdir)
    dir: outputs/evaluate/${evaluate_subdir:${run},${hydra:runtime.choices.env},${hydra:runtime.choices.safety}}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
