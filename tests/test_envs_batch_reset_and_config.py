"""ArmEnvBatch: physics_error at reset, and a config key only one env has."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nullspace_rl.envs import ArmEnvBatch, EnvConfigError, make_env

F64 = torch.float64


def test_physics_error_is_false_at_reset_also_after_a_physics_error():
    """``physics_error`` is False at reset; an element reset after a physics error shows False again."""
    envs = [make_env("planar_reach") for _ in range(2)]
    batch = ArmEnvBatch(envs)
    td = batch.reset()
    assert td["physics_error"].flatten().tolist() == [False, False]
    envs[1].physics.data.qvel[0] = np.nan  # an unstable state in element 1
    out = batch.step(td.set("action", torch.zeros(2, 3, dtype=F64)))["next"]
    assert out["physics_error"].flatten().tolist() == [False, True]
    reset = batch.reset(out.clone().set("_reset", torch.tensor([[False], [True]])))
    assert reset["physics_error"].flatten().tolist() == [False, False]


def test_a_config_key_of_one_env_only_is_a_difference():
    """A key present in one env's config and missing from the other's makes the configs differ."""
    first, second = make_env("planar_reach"), make_env("planar_reach")
    second.config = {**second.config, "note": "extra"}
    with pytest.raises(EnvConfigError, match="env 1's config differs from env 0's at note"):
        ArmEnvBatch([first, second])
