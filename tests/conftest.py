"""Test-wide settings."""

import os

import torch

# Tiny batched tensor ops are several hundred times slower with two threads than with one on a
# 2-core machine that is also running the simulator; every part of this project runs one thread.
torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "osmesa")
