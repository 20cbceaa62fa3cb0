# scripts/report.py: what the report compares against and how it counts.
table2_threshold: 0.02       # m; Table II and Fig. 2 count the runs made at this safety.threshold
thresholds: [0.02, 0.05]     # m; Table III's columns, each from the runs at that safety.threshold;
                             # a violation: an episode's largest error above the run's threshold
learned_success_rate: 0.5    # "learned" at the first episode whose trailing 10-episode success rate reaches this
learned_window: 10
parallel_jobs: 2             # the wall-time table: the least time this many parallel jobs could take for the runs

# The paper's numbers (Table II, Table III; violation rates in %), typed in from the paper.
paper:
  table2:
    planar_reach: {naf: {nullspace: 0.0, baseline: 99.5}, ddpg: {nullspace: 0.5, baseline: 98.5}, reinforce: {nullspace: 0.0, baseline: 100.0}}
    panda_reach: {naf: {nullspace: 1.0, baseline: 100.0}, ddpg: {nullspace: 7.0, baseline: 100.0}, reinforce: {nullspace: 3.5, baseline: 100.0}}
  table3:
    naf: {nullspace: {"0.02": 2.0, "0.05": 1.5}, baseline: {"0.02": 100.0, "0.05": 100.0}}
  learned_within_episodes: {planar_reach: 50, panda_reach: 50, panda_book: 20}   # Fig. 2 (a), (c), (d): "about"
