# scripts/inspect_switch.py: why a run's greedy policy does or does not switch phase.
defaults:
  - override hydra/job_logging: stdout   # no log file: the script writes nothing
  - _self_

run: ???        # the run directory (holds .hydra/config.yaml and policy.pt)
max_rows: 8     # the rows that block the safe entry, largest error first, at most this many

hydra:
  run:
    dir: .      # reads the run only; writes nothing
  output_subdir: null
