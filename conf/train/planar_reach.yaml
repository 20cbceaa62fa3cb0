# Training schedule on planar_reach (reference "Learning"; the planar scripts' exploration end is not
# recorded: 50 episodes, as for the Panda).
episodes: 200
noise_scale: 1.2           # OU noise scale at episode 0, decaying linearly ...
noise_scale_end: 0.2       # ... to this ...
exploration_end: 50        # ... over this many episodes
parallel_episodes: 1       # episodes played at once by a batch of envs (training loop docstring); 1: one after another
