# Runs of a multirun as SLURM jobs: hydra/launcher=slurm hydra.launcher.partition=<yours>.
defaults:
  - submitit_slurm
timeout_min: 180
cpus_per_task: 1
mem_gb: 4
nodes: 1
tasks_per_node: 1
