# Training schedule on panda_reach (reference "Learning": noise 2.0 -> 0.2 over 50 episodes).
# The reference's Panda scripts made 10 gradient steps after each episode; with them the critic never
# learns what the goal is worth (docs/training.md, "The critic at the end of a run") and the task is
# not kept. 300, as after each planar episode (conf/algo/*.yaml), is the deviation docs/results.md
# reports.
episodes: 200
noise_scale: 2.0
noise_scale_end: 0.2
exploration_end: 50
updates_per_episode: 300
parallel_episodes: 1       # episodes played at once by a batch of envs (training loop docstring); 1: one after another
