# NAF (reference "Learning (authors' scripts)").
name: naf
gamma: 0.99
tau: 0.001
lr: 1.0e-3
hidden: 128                # units of each hidden layer (tanh)
num_hidden_layers: 2
output_init_scale: 0.1     # the V, μ and L heads start at 0.1 × PyTorch's default initial weights and biases
diag_offset: 1.0e-3        # λ added to L's exponentiated diagonal, keeping P = L Lᵀ positive definite
                           # (the reference adds "a small λI" without its value; 1e-3 is ours)
batch_size: 512
buffer_size: 1000000
store_violating: false     # false: a transition that violated a constraint is not stored, as in the reference
updates_per_episode: 300   # gradient steps after each episode (train/<env>.yaml may override)
grad_clip: 1.0
input_norm: batch          # batch: batch-normalize the observation, as the NAF network of the implementation
                           # linked from the paper does; none: no normalization (docs/training.md)
noise: {theta: 0.15, sigma: 0.2, dt: 1.0}   # Ornstein-Uhlenbeck, x += theta*(0 - x)*dt + sigma*sqrt(dt)*N(0, 1) per policy step;
                                          # dt 1 as in the reference (TorchRL defaults to 0.01); its scale follows train.noise_scale*
