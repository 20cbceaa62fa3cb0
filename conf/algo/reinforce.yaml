# REINFORCE (reference "Learning (authors' scripts)"): one update per episode on its returns.
name: reinforce
gamma: 0.99
lr: 1.0e-3
hidden: 128                # units of the hidden layer (ReLU)
min_variance: 0.0          # added to the policy's variance softplus(·), a floor on its scale (reference: none)
entropy_coeff: 1.0e-4
grad_clip: 40.0
