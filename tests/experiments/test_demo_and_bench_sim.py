"""Smoke tests of ``lmkf-gym demo`` and ``lmkf-gym bench sim`` (short runs; not timed)."""

import json

from lmkf_gym.experiments.cli import main


def test_demo_prints_summary_and_writes_png(tmp_path, capsys):
    assert main(["demo", "--scenario", "open_loop", "--max-steps", "120", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for word in ("distance driven", "landmarks seen", "detections", "env steps/s", "real time"):
        assert word in out
    png = tmp_path / "demo_open_loop.png"
    assert png.exists() and png.read_bytes()[:4] == b"\x89PNG"


def test_bench_sim_json_has_exactly_the_issue_keys(capsys):
    assert main(["bench", "sim", "--json", "--steps", "60", "--rounds", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"mj_steps_per_s", "env_steps_per_s", "ratio_to_physics_bound", "realtime_factor"}
    assert all(v > 0 for v in result.values())
    assert abs(result["realtime_factor"] - 0.1 * result["env_steps_per_s"]) < 1e-9 * result["env_steps_per_s"]
