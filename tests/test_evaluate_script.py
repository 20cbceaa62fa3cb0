"""``scripts/evaluate.py``: one ``episodes.jsonl`` line per episode, numbered from 0, and a summary
line that is the rates and means of those lines."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_evaluate_numbers_its_episodes_and_summarises_them(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), "env=planar_reach", "safety=baseline",
                           "policy=random", "episodes=3", "episode.max_policy_steps=8", f"hydra.run.dir={tmp_path}"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    lines = [json.loads(ln) for ln in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in lines] == [0, 1, 2]
    assert summary["episodes"] == 3
    assert summary["mean_return"] == pytest.approx(sum(r["episode_return"] for r in lines) / 3)
    assert summary["success_rate"] == pytest.approx(sum(r["success"] for r in lines) / 3)
    assert summary["violation_rate"] == pytest.approx(sum(r["violated"] for r in lines) / 3)
    errors = [r["max_error"] for r in lines if r["max_error"] is not None]
    assert summary["max_error"] == pytest.approx(max(errors))
    assert all(1 <= r["steps"] <= 8 for r in lines)
