# NAF (reference "Learning (authors' scripts)").
name: naf
gamma: 0.99
tau: 0.001
lr: 1.0e-3
hidden: 128
batch_size: 512
buffer_size: 1000000
updates_per_episode: 300   # gradient steps after each episode (train/<env>.yaml may override)
grad_clip: 1.0
noise: {theta: 0.15, sigma: 0.2}   # Ornstein-Uhlenbeck; its scale follows train.noise_scale*
