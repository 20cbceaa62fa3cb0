# scripts/inspect_critic.py: how well a finished DDPG or NAF run's critic fits its own replay buffer.
defaults:
  - override hydra/job_logging: stdout   # no log file: the script writes nothing
  - _self_

run: ???        # the run directory (holds .hydra/config.yaml, checkpoint.pt and replay-<episodes>/)
chunk: 4096     # transitions evaluated per call of the loss module
greedy_episode: false   # also play one greedy episode: Q(s_t, a_t) there against the return it collects

hydra:
  run:
    dir: .      # reads the run only; writes nothing
  output_subdir: null
