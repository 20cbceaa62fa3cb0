"""nullspace_rl.settings: a script's settings checked by name, as Hydra hands them over."""

import re

import numpy as np
import pytest
from omegaconf import OmegaConf

from nullspace_rl.settings import choices, file_settings, flag, integer, known, real, rng_seed, vector


def test_good_values_are_returned_as_python_numbers():
    assert integer("n", np.int64(3), 1) == 3 and type(integer("n", 3)) is int
    assert real("x", 2, positive=True) == 2.0 and real("x", 0.0, low=0.0) == 0.0
    assert flag("f", np.bool_(True)) is True
    q = OmegaConf.create({"q": [0.3, -0.8, -1.3]}).q  # a ListConfig, as from a config file
    np.testing.assert_array_equal(vector("q", q, 3), [0.3, -0.8, -1.3])
    assert choices("qp_solvers", OmegaConf.create({"s": ["daqp", "piqp"]}).s, ("piqp", "daqp")) == ["daqp", "piqp"]


@pytest.mark.parametrize(
    ("check", "args", "message"),
    [
        (integer, ("chunk", 2.7, 1), "chunk must be an integer >= 1, got 2.7"),
        (integer, ("chunk", True, 1), "chunk must be an integer >= 1, got True"),
        (integer, ("seed", -1, 0), "seed must be an integer >= 0, got -1"),
        (integer, ("n", "3"), "n must be an integer, got '3'"),
        (real, ("fps", 0, None, True), "fps must be a finite number > 0, got 0"),
        (real, ("bound", float("nan"), 0.0), "bound must be a finite number >= 0.0, got nan"),
        (real, ("x", True), "x must be a finite number, got True"),
        (real, ("x", "1.0"), "x must be a finite number, got '1.0'"),
        (flag, ("mp4", "no"), "mp4 must be true or false, got 'no'"),
        (flag, ("mp4", 1), "mp4 must be true or false, got 1"),
        (vector, ("command", "abc"), "command must be a list of finite numbers, got 'abc'"),
        (vector, ("command", 1.0), "command must be a list of finite numbers, got 1.0"),
        (vector, ("command", [1.0, "a"]), "command must be a list of finite numbers"),
        (vector, ("command", [[1.0], [2.0]]), "command must be a list of finite numbers"),
        (vector, ("start_q", [0.0, float("inf")]), "start_q must be a list of finite numbers"),
        (vector, ("start_q", [0.3, -0.8], 3), "start_q must have 3 entries, got 2: [0.3, -0.8]"),
        (choices, ("qp_solvers", "piqp", ("piqp", "daqp")), "qp_solvers: give a list of one or more of ['piqp', 'daqp'], e.g. [piqp], got 'piqp'"),
        (choices, ("qp_solvers", [], ("piqp", "daqp")), "qp_solvers: give a list of one or more of"),
        (choices, ("qp_solvers", ["osqp"], ("piqp", "daqp")), "got ['osqp']"),
        (choices, ("qp_solvers", 3, ("piqp", "daqp")), "got 3"),
        (rng_seed, ("seed", 2**32), "seed must be an integer in [0, 2**32), got 4294967296"),
        (rng_seed, ("seed", -1), "seed must be an integer in [0, 2**32), got -1"),
        (rng_seed, ("seed", 1.5), "seed must be an integer in [0, 2**32), got 1.5"),
        (known, ("", {"episodes": 5, "episdoes": 5}, ("episodes", "seed")), "unknown settings ['episdoes']; known: ['episodes', 'seed']"),
        (known, ("episode", {"max_steps": 3}, ("max_policy_steps",)), "episode: unknown settings ['max_steps']"),
    ],
)
def test_bad_values_are_refused_by_name(check, args, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        check(*args)

@pytest.mark.parametrize("low", [0, 1, 5])
def test_integer_accepts_its_lower_bound(low):
    assert integer("train.episodes", low, low=low) == low
    with pytest.raises(ValueError, match=rf"train.episodes must be an integer >= {low}, got {low - 1}"):
        integer("train.episodes", low - 1, low=low)


def test_real_accepts_its_lower_bound():
    assert real("chunk", 0.0, low=0.0) == 0.0
    with pytest.raises(ValueError, match=r"chunk must be a finite number >= 0.0"):
        real("chunk", -1e-12, low=0.0)


def test_a_seed_may_be_any_of_numpys_and_known_settings_pass():
    assert rng_seed("seed", 0) == 0 and rng_seed("seed", np.int64(2**32 - 1)) == 2**32 - 1
    known("episode", {"max_policy_steps": 3}, ("max_policy_steps", "policy_rate_hz"))


def test_a_scripts_settings_are_its_config_files_keys_and_groups(tmp_path):
    path = tmp_path / "script.yaml"
    path.write_text("defaults:\n  - env: planar_reach\n  - safety: nullspace\n  - override hydra/job_logging: stdout\n"
                    "  - _self_\n"
                    "policy: random\nseed: 0\nhydra:\n  run:\n    dir: x\n")
    assert file_settings(path) == ("env", "safety", "policy", "seed")


def test_a_scripts_settings_include_those_of_a_config_its_defaults_list_by_name(tmp_path):
    """``bench_qp_solvers.yaml`` takes ``bench_controller.yaml`` whole: its settings are the script's too."""
    (tmp_path / "base.yaml").write_text("defaults:\n  - stack@planar.stack: planar3_table1\n  - _self_\n"
                                        "planar: {robot: planar3}\nrepeats: 300\n")
    (tmp_path / "script.yaml").write_text("defaults:\n  - base\n  - _self_\npasses: 5\nrepeats: 10\n")
    assert file_settings(tmp_path / "script.yaml") == ("planar", "repeats", "passes")
