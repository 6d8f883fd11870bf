"""The benchmarks' targets as table rows (experiments.bench.checks) and ``bench all --markdown``."""

from __future__ import annotations

import math
import subprocess
import types

import pytest

from lmkf_gym.experiments import bench
from lmkf_gym.experiments.bench import env as bench_env, filters, perception, sim, victoria_park
from lmkf_gym.experiments.bench.checks import Check, markdown_table


def test_a_check_passes_on_its_side_of_the_target_and_says_nothing_without_one():
    assert Check("b", "ratio", 0.7, 0.7).passed is True
    assert Check("b", "ratio", 0.69, 0.7).passed is False
    assert Check("b", "time", 190.0, 200.0, op="<=").passed is True
    assert Check("b", "time", 201.0, 200.0, op="<=").passed is False
    assert Check("b", "speed", 5.0).passed is None
    assert Check("b", "ratio", math.nan, 0.7).passed is None
    with pytest.raises(ValueError, match="Check.op must be one of >=, <="):
        Check("b", "ratio", 1.0, 1.0, op="<")


def test_a_row_shows_target_measured_and_verdict():
    assert Check("sim", "env vs physics", 0.853, 0.7).row() == "| `sim` | env vs physics | >= 0.70 | 0.85 | pass |"
    row = Check("filters", "EKF over LMKF", 3.5, 3.0, op="<=", unit="x").row()
    assert row == "| `filters` | EKF over LMKF | <= 3.00x | 3.50x | **fails** |"
    assert Check("p", "extraction", 213.4, 200.0, op="<=", unit="us", digits=0).row().endswith(
        "| <= 200 us | 213 us | **fails** |")
    assert Check("v", "isam2", 12.0, unit="x", digits=0).row() == "| `v` | isam2 | reported | 12x | - |"


def test_each_benchmark_reads_its_targets_from_its_json_result():
    s = sim.checks({"ratio_to_physics_bound": 0.65, "realtime_factor": 450.0})
    assert [(c.target, c.passed) for c in s] == [(0.7, False), (300.0, True)]
    e = bench_env.checks({"raw_steps_per_s": 5000, "slam_steps_per_s": 2600, "lmkf_ratio_to_raw": 0.52})
    assert [(c.target, c.passed) for c in e] == [(0.5, True)]
    out = {"scaling": {"lmkf": {"predict_us": {"50": 1.0, "139": 1.1, "2000": 2.5}}},
           "lmkf_update_speedup_vs_dense_kf": 25.0,
           "replay": {"lmkf": {"cpu_seconds": 1.0, "realtime_factor": 6000.0, "x_lmkf": 1.0},
                      "ekf": {"cpu_seconds": 2.0, "realtime_factor": 3000.0, "x_lmkf": 2.0},
                      "unfs": {"cpu_seconds": 9.0, "realtime_factor": 700.0, "x_lmkf": 9.0},
                      "ckf": {"cpu_seconds": 3.0, "realtime_factor": 2000.0, "x_lmkf": 3.0}}}
    f = {c.what: c for c in filters.checks(out)}
    assert f["LMKF predict, 2000 over 50 landmarks (flat: <= 2)"].passed is False   # 2.5x
    assert f["LMKF update vs dense filterpy KF update, 139 landmarks"].passed is True
    assert f["EKF over LMKF, whole closed-loop replay (CPU time)"].measured == 2.0
    assert f["unfs over EKF, whole replay (CPU time)"].passed is False            # 4.5x
    assert f["ckf over LMKF, whole replay (CPU time)"].passed is None             # reported only
    v = victoria_park.checks({"span_s": 1548.6, "replay": {"lmkf": {"realtime_factor": 250.0},
                                                           "isam2": {"realtime_factor": 3.0}}})
    assert [(c.target, c.passed) for c in v] == [(100.0, True), (None, None)]
    world = {"scenario": "closed_loop", "extract_cpu_us_median": 210.0}
    p = perception.checks({"worlds": [world], "env": {"lidar_to_oracle_cpu": 0.75, "lidar_to_oracle": 0.65}})
    assert [c.passed for c in p] == [False, True, False]


def test_bench_all_markdown_is_one_table_of_every_benchmarks_checks(monkeypatch, capsys):
    """Each benchmark runs as ``lmkf-gym bench NAME --json`` in a process of its own (faked here):
    its last JSON line goes to its ``checks``; an argument error is a 'not run' row."""
    outputs = {"sim": (0, 'progress line\n{"value": 2.0}\n', ""),
               "filters": (0, '{"value": 0.5}\n', ""),
               "victoria-park": (2, "", "usage: ...\nlmkf-gym bench victoria-park: error: data not found: DIR. Pass it\n"),
               "perception": (0, '{"value": 1.5}\n', "")}
    calls = []

    def fake_run(argv, capture_output, text):
        calls.append(argv[-3:])
        code, out, err = outputs[argv[-2]]
        return subprocess.CompletedProcess(argv, code, out, err)

    def fake_module(name):
        if name == "env":
            return None   # not installed: skipped
        return types.SimpleNamespace(checks=lambda r, n=name.replace("_", "-"): [Check(n, "value", r["value"], 1.0)])
    monkeypatch.setattr(bench, "_module", fake_module)
    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    assert bench._run_all(types.SimpleNamespace(json=False, markdown=True)) == 2
    assert calls == [["bench", n, "--json"] for n in ("sim", "filters", "victoria-park", "perception")]
    out = capsys.readouterr().out
    assert out.startswith("Measured 20") and "CPUs, load average" in out and "MuJoCo" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("| `")]
    assert rows == ["| `sim` | value | >= 1.00 | 2.00 | pass |", "| `filters` | value | >= 1.00 | 0.50 | **fails** |",
                    "| `perception` | value | >= 1.00 | 1.50 | pass |",
                    "| `all` | total time of the benchmarks above (wall) | <= 600 s | 0 s | pass |",
                    "| `victoria-park` | not run: data not found: DIR | | | - |"]
    assert "progress line" not in out


def test_markdown_table_lists_benchmarks_that_did_not_run():
    text = markdown_table([], missing=[("victoria-park", "no data")])
    assert text.splitlines()[2] == "| benchmark | what is compared | target | measured | |"
    assert text.splitlines()[-1] == "| `victoria-park` | not run: no data | | | - |"
