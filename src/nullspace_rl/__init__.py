"""nullspace_rl: reinforcement learning in the null space of hierarchical safety constraints.

Layers (each usable on its own):

- :mod:`nullspace_rl.hqp`: strict-priority hierarchical QP on plain arrays.
- :mod:`nullspace_rl.robot`: MJCF robot models, batched kinematics (pytorch-kinematics).
- :mod:`nullspace_rl.tasks`: acceleration-level QP rows of safety constraints and motion tasks.
- :mod:`nullspace_rl.control`: a stack of tasks solved by the hierarchical QP, with a safe fallback.
"""

__version__ = "0.1.0"
