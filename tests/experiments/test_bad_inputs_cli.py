"""Bad inputs through the ``lmkf-gym`` command line: a clear error (exit status 2), never a
traceback (issue 9 sec. 7)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _cli(*args, cwd=ROOT):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run([sys.executable, "-m", "lmkf_gym.experiments.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=120)


def test_the_cli_reports_a_bad_scenario_file_without_a_traceback(tmp_path):
    path = tmp_path / "hand.json"
    path.write_text(json.dumps({"name": "hand", "waypoints": [[0, 0], [30, 0]], "landmarks": [[10, 5]],
                                "landmark_radii": [0.3], "start_pose": [0, 0, 0], "seed": None}))
    out = _cli("demo", "--scenario", str(path), "--max-steps", "5", "--out", str(tmp_path / "demo"))
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert f"{path}: seed must be an integer >= 0" in out.stderr


def test_compare_rejects_zero_runs_naming_the_option():
    out = _cli("compare", "--runs", "0")
    assert out.returncode == 2, out.stderr
    assert "argument --runs: must be >= 1, got '0'" in out.stderr


def test_victoria_park_rejects_a_negative_max_range_naming_the_option():
    out = _cli("victoria-park", "--max-range", "-3")
    assert out.returncode == 2, out.stderr
    assert "argument --max-range: must be > 0.0, got '-3'" in out.stderr


def test_bench_env_rejects_a_non_integer_step_count_naming_the_option():
    out = _cli("bench", "env", "--steps", "2.5")
    assert out.returncode == 2, out.stderr
    assert "argument --steps: expected an integer, got '2.5'" in out.stderr


def test_bench_filters_rejects_zero_rounds_naming_the_option():
    out = _cli("bench", "filters", "--rounds", "0")
    assert out.returncode == 2, out.stderr
    assert "argument --rounds: must be >= 1, got '0'" in out.stderr
