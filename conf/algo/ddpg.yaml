# DDPG (reference "Learning (authors' scripts)").
name: ddpg
gamma: 0.99
tau: 0.001
actor_lr: 1.0e-4           # the reference's; the paper states one learning rate, 1e-3, for all methods
critic_lr: 1.0e-3
hidden: 128                # units of each of the two hidden layers (layer norm, ReLU), actor and critic
output_init_scale: 0.1     # the output layers start at 0.1 × PyTorch's default initial weights and biases
batch_size: 512
buffer_size: 1000000
store_violating: false     # false: a transition that violated a constraint is not stored, as in the reference
updates_per_episode: 300
grad_clip: 0.0             # the reference does not clip DDPG's gradients
noise: {theta: 0.15, sigma: 0.2, dt: 1.0}   # Ornstein-Uhlenbeck, x += theta*(0 - x)*dt + sigma*sqrt(dt)*N(0, 1) per policy step;
                                          # dt 1 as in the reference (TorchRL defaults to 0.01); its scale follows train.noise_scale*
