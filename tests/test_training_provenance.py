"""Which code and settings a run records, and which settings a script evaluating a run may not override."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from nullspace_rl.training.provenance import code_info, output_subdir, override_keys, run_setup

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("override", ["env=panda_reach", "env.goal=[0.1,0.2]", "+safety.threshold=0.1",
                                      "~safety.command_bound", "++episode.max_policy_steps=5"])
def test_run_setup_refuses_any_override_of_the_settings_the_run_owns(tmp_path, override):
    """A group given whole, one of its keys, or one added or deleted with Hydra's ``+``/``++``/``~``:
    each is a setting of the run's own and is refused by name."""
    (tmp_path / "policy.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=re.escape(f"drop [{override!r}]")):
        run_setup(tmp_path, [override], ("env", "safety", "episode"))


def test_run_setup_lets_other_overrides_through_to_the_policy_check(tmp_path):
    with pytest.raises(FileNotFoundError, match="no policy.pt"):
        run_setup(tmp_path, ["episodes=3", "seed=1", "environment_note=x"], ("env", "safety", "episode"))


def test_override_keys_strip_hydra_prefixes():
    assert override_keys(["a.b=1", "+c=2", "++d.e=3", "~f", "~g.h=4"]) == ["a.b", "c", "d.e", "f", "g.h"]


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_code_info_reports_the_commit_and_whether_tracked_files_changed(tmp_path):
    def git(*args):
        return subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=tmp_path,
                              capture_output=True, text=True, check=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    git("add", "a.py")
    git("commit", "-q", "-m", "one")
    head = git("rev-parse", "HEAD")
    info = code_info(tmp_path)
    assert (info["commit"], info["dirty"]) == (head, False)
    (tmp_path / "untracked.py").write_text("")  # untracked files do not make the tree dirty
    assert code_info(tmp_path)["dirty"] is False
    (tmp_path / "a.py").write_text("x = 2\n")
    assert code_info(tmp_path) == {**info, "dirty": True}
    outside = tmp_path.parent / (tmp_path.name + "_nogit")
    outside.mkdir()
    assert (code_info(outside)["commit"], code_info(outside)["dirty"]) == (None, None)


def test_an_output_directory_is_named_after_the_runs_own_env_and_safety(tmp_path):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=panda_book", "safety=baseline"])
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(cfg, tmp_path / ".hydra" / "config.yaml")
    assert output_subdir(str(tmp_path), "planar_reach") == "panda_book"
    assert output_subdir(str(tmp_path), "planar_reach", "nullspace") == "panda_book/baseline"
    assert output_subdir(None, "planar_reach", "nullspace") == "planar_reach/nullspace"
    assert output_subdir(None, "planar_reach") == "planar_reach"
    assert output_subdir(str(tmp_path / "missing"), "planar_reach") == "run"  # the script then says why
    (tmp_path / "run_info.json").write_text("{not json")
    assert output_subdir(str(tmp_path), "planar_reach") == "run"  # ... as for a damaged record of its starts
    numbered = tmp_path.parent / f"{tmp_path.name}_7" / "7"
    (numbered / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, numbered / ".hydra" / "config.yaml")
    import os
    cwd = os.getcwd()
    try:
        os.chdir(numbered.parent)
        assert output_subdir(7, "planar_reach") == "panda_book"  # run=7 on the command line: an int
    finally:
        os.chdir(cwd)
