# Training schedule on panda_book (reference: 100 episodes, batch 1024, Panda noise schedule).
episodes: 100
noise_scale: 2.0
noise_scale_end: 0.2
exploration_end: 50
updates_per_episode: 10
batch_size: 1024
parallel_episodes: 1       # episodes played at once by a batch of envs (training loop docstring); 1: one after another
