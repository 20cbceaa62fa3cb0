# scripts/render.py: pictures (and optionally an MP4) of one episode of a task, constraint geometry drawn.
defaults:
  - env: planar_reach
  - safety: nullspace
  - episode: default
  - _self_

policy: random          # as scripts/evaluate.py's: "random", "constant" (the command below), "toward_goal" or a run's policy.pt
command: null           # policy=constant: the command, e.g. [-1.0, -0.5]
run: null               # a training run's directory: its policy.pt on its own env, safety and episode settings
seed: 0
frames: [0, 25, 100]    # policy steps whose state is written as PNG (step 0 = after reset); past the end: the last
width: 640
height: 480
camera: overview        # the env scene's camera looking at the workspace
mp4: false              # also write <env>.mp4 with one frame per policy step
fps: 10                 # MP4 frame rate (= the policy rate: real time)
out_dir: null           # default: the Hydra run directory

hydra:
  run:
    # <env>: the run's own with run=<dir> (scripts/render.py's render_subdir)
    dir: outputs/render/${render_subdir:${run},${hydra:runtime.choices.env}}/${now:%Y-%m-%d_%H-%M-%S}
