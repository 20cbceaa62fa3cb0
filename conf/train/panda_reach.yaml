# Training schedule on panda_reach (reference "Learning": noise 2.0 -> 0.2 over 50 episodes,
# 10 gradient steps after each episode in the Panda scripts).
episodes: 200
noise_scale: 2.0
noise_scale_end: 0.2
exploration_end: 50
updates_per_episode: 10
