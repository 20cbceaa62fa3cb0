# Runs of a multirun in parallel on this machine: hydra/launcher=parallel (joblib, one process per run).
defaults:
  - joblib
n_jobs: 2
