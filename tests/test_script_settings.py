"""The settings scripts/evaluate.py and scripts/render.py refuse by name before they build anything,
checked on the configs Hydra composes from ``conf/`` and the command line's overrides."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scripts():
    """The two scripts as modules (each registers its output-directory resolver once)."""
    loaded = {}
    for name in ("evaluate", "render"):
        spec = importlib.util.spec_from_file_location(f"{name}_script", ROOT / "scripts" / f"{name}.py")
        loaded[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(loaded[name])
    return loaded


def _composed(config_name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def test_the_defaults_pass_and_give_the_checked_values(scripts):
    assert scripts["evaluate"].check_settings(_composed("evaluate")) == (20, 0)
    assert scripts["render"].check_settings(_composed("render", "seed=3")) == (3, 640, 480, False, None)
    assert scripts["render"].check_settings(_composed("render", "mp4=true", "fps=25"))[3:] == (True, 25.0)
    assert scripts["evaluate"].check_settings(_composed("evaluate", "seed=4294967295"))[1] == 2**32 - 1


@pytest.mark.parametrize("script, overrides, message", [
    ("evaluate", ["+episdoes=5"], "unknown settings ['episdoes']; known: ['env', 'safety', 'episode', 'policy',"),
    ("evaluate", ["+episode.max_steps=3"], "episode: unknown settings ['max_steps']"),
    ("evaluate", ["seed=4294967296"], "seed must be an integer in [0, 2**32), got 4294967296"),
    ("evaluate", ["seed=-1"], "seed must be an integer in [0, 2**32), got -1"),
    ("evaluate", ["episodes=0"], "episodes must be an integer >= 1, got 0"),
    ("render", ["+camra=top"], "unknown settings ['camra']"),
    ("render", ["+episode.max_steps=3"], "episode: unknown settings ['max_steps']"),
    ("render", ["mp4=no"], "mp4 must be true or false, got 'no'"),  # read as it is, a true string
    ("render", ["width=0"], "width must be an integer >= 1, got 0"),
    ("render", ["seed=1.5"], "seed must be an integer in [0, 2**32), got 1.5"),
    ("render", ["frames=5"], "frames: a list of policy steps (0 = after reset), e.g. [0, 25, 100], got 5"),
    ("render", ["frames=[0,-1]"], "frames: policy steps are integers >= 0 (0 = after reset), got [-1]"),
    ("render", ["mp4=true", "fps=0"], "fps must be a finite number > 0, got 0"),
])
def test_a_bad_setting_is_refused_by_name(scripts, script, overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        scripts[script].check_settings(_composed(script, *overrides))
