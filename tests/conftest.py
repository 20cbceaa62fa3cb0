"""Test-wide settings, and the fixture that loads scripts/report.py."""

import importlib.util
import os
from pathlib import Path

import pytest
import torch

# Tiny batched tensor ops are several hundred times slower with two threads than with one on a
# 2-core machine that is also running the simulator; every part of this project runs one thread.
torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture(scope="module")
def report():
    """scripts/report.py as a module, for its functions."""
    spec = importlib.util.spec_from_file_location("report_script", Path(__file__).resolve().parents[1] / "scripts" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
