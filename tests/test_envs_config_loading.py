"""load_env_config: overrides resolved after merging, nodes of a Hydra-style root, and require()."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from nullspace_rl.envs import EnvConfigError, env_config_path, load_env_config
from nullspace_rl.envs.config import require


def test_an_interpolation_in_the_overrides_resolves_against_the_merged_configuration():
    """An override given as a DictConfig may interpolate keys of the environment's file: it is resolved after merging."""
    overrides = OmegaConf.create({"reward": {"success_bonus": "${reward.distance_weight}"}})
    cfg = load_env_config("planar_reach", overrides=overrides)
    assert cfg["reward"]["success_bonus"] == cfg["reward"]["distance_weight"] == 10.0


def _node_of_a_struct_root(**extra):
    raw = OmegaConf.load(env_config_path("planar_reach"))
    raw.control_timestep = "${sim.dt}"  # reaches outside the node: resolved where it sits in its root
    for key, value in extra.items():
        raw[key] = value
    root = OmegaConf.create({"env": raw, "sim": {"dt": 0.02}})
    OmegaConf.set_struct(root, True)
    OmegaConf.set_readonly(root, True)
    return root


def test_overrides_may_add_keys_to_a_node_of_a_struct_root():
    """A node of a struct (Hydra) root resolved in its root still takes overrides that add keys, like a plain mapping."""
    root = _node_of_a_struct_root()
    cfg = load_env_config("planar_reach", root.env, {"reward": {"extra_weight": 2.0}, "note": "x"})
    assert cfg["control_timestep"] == 0.02
    assert cfg["reward"]["extra_weight"] == 2.0 and cfg["note"] == "x"
    assert "note" not in root.env and "extra_weight" not in root.env.reward  # the root is left as it was


def test_an_interpolation_that_resolves_nowhere_in_the_root_is_refused_by_name():
    """A node whose interpolation reaches a key missing from its root too is an EnvConfigError naming the env."""
    root = _node_of_a_struct_root(goal="${nowhere.goal}")
    with pytest.raises(EnvConfigError, match="configuration of 'planar_reach': cannot resolve an interpolation"):
        load_env_config("planar_reach", root.env)


def test_a_plain_mapping_with_an_unresolvable_interpolation_is_refused_by_name():
    """A plain mapping has no root to fall back on: its unresolvable interpolation is an EnvConfigError."""
    raw = OmegaConf.to_container(OmegaConf.load(env_config_path("planar_reach")))
    raw["goal"] = "${nowhere.goal}"
    with pytest.raises(EnvConfigError, match="cannot resolve an interpolation"):
        load_env_config("planar_reach", raw)


@pytest.mark.parametrize("cfg, dotted", [
    ({"a": {"b": 1}}, "a.c"),     # a key missing from a mapping
    ({"a": {"b": 1}}, "x"),       # at the top
    ({"a": 1}, "a.b"),            # below a value that is not a mapping
    ({"a": {"b": None}}, "a.b"),  # a key holding None (e.g. a YAML `b:` left empty)
])
def test_require_names_the_missing_key(cfg, dotted):
    """require() refuses a missing, None or unreachable key with an EnvConfigError naming its dotted path."""
    with pytest.raises(EnvConfigError, match=f"missing config key '{dotted}'"):
        require(cfg, dotted)


def test_require_returns_the_nested_value():
    """require() walks the dotted path down nested mappings and returns the value found there."""
    cfg = {"robot": {"asset": "planar3.xml", "limits": {"q": [1, 2]}}, "zero": 0}
    assert require(cfg, "robot.asset") == "planar3.xml"
    assert require(cfg, "robot.limits.q") == [1, 2]
    assert require(cfg, "zero") == 0  # a falsy value is not a missing one
