# scripts/bench.py: where the time of a training run goes, measured in one run on one machine.
#   python scripts/bench.py [qp_solvers=[piqp]] [train_episodes=3]
defaults:
  - safety: nullspace      # the projection's settings (regularization, command bound, threshold)
  - episode: default       # policy rate (10 Hz over the env's 100 Hz controller)
  - _self_

envs: [planar_reach, panda_reach, panda_book]   # conf/env/<name>.yaml; every phase's stack is timed
qp_solvers: [piqp, daqp]   # the controller is timed with each (piqp: the default of the stack)

repeats: 3                 # every timed figure below is the best of this many passes (a shared machine's noise)
physics_steps: 5000        # timed MuJoCo steps per env
controller_states: 300     # timed controller steps per stack at batch 1
state_spread: {q: 0.05, qd: 0.2}   # rad, rad/s: uniform around the env's start pose, at random commands
batch_env: panda_reach     # one of envs: the env of the batched figures (controller at batch 64, env batches, ParallelEnv) and of controller_over_physics
batch_sizes: [16, 64]      # environments stepped together under one safety layer (make_experiment_env num_envs)
env_policy_steps: 30       # timed policy steps of the full env (10 controller steps each), after 3 warm-up steps
batch_policy_steps: 5      # the same for the batches and the ParallelEnv runs
parallel_workers: [1, 2]   # TorchRL ParallelEnv of this many worker processes, one env each

train_env: planar_reach    # training throughput: scripts/train.py for each of train_algos ...
train_algos: [ddpg, naf]
train_episodes: 3          # ... this many full episodes (300 policy steps unless the goal is reached)
train_parallel_episodes: [8]   # ... and P episodes played together, once for each P (train.parallel_episodes)
train_overrides: []        # further overrides for scripts/train.py, e.g. "['episode.max_policy_steps=50']"
gradient_steps: 300        # timed gradient steps of each of train_algos alone (one episode's worth) ...
gradient_replay: 20000     # ... on a replay of this many random transitions

seed: 0
torch_threads: 1

hydra:
  run:
    dir: outputs/bench/${now:%Y-%m-%d_%H-%M-%S}
