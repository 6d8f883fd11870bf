"""`lmkf-gym victoria-park` on the real data: estimators vs GPS, JSON, figure, bad input.

LMKF and EKF run on the first 2,500 scans (534 s of the 1,549 s run, with the CLI's default
noise settings) to keep the file within about a minute. Measured there: RMSE against GPS
LMKF 1.7 m, EKF 3.6 m, dead reckoning 120 m; after the best rigid alignment of the whole
track to GPS, LMKF 1.2 m, EKF 1.6 m, dead reckoning 38 m. Bounds:

* aligned RMSE < 2.5 m for both: the GPS's own error (local rigid fits of the odometry path
  leave 0.5 m RMS, 2-5 m jumps remain after flagging) plus the paper's ~2 m level;
* RMSE in the map frame < 5 m: EKF's frame comes from the initial heading, which GPS gives
  only to about +-0.02 rad, and each 0.01 rad costs EKF ~0.7 m RMSE on this part (measured
  1.8-5.2 m for initial headings 0.05-0.10 rad); LMKF uses the absolute derived heading;
* dead reckoning: > 20 m in both measures.

The full run (where LMKF does worse: see the README) is not tested here.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lmkf_gym.experiments.cli import main
from lmkf_gym.experiments.realdata import command as cli_vp

N_SCANS = 2500
BOUND_M = 5.0
BOUND_ALIGNED_M = 2.5


def _json_run(capsys, *argv):
    assert main(["victoria-park", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("vp")
    import io
    import contextlib
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["victoria-park", "--json", "--estimators", "dead_reckoning,lmkf,ekf",
                     "--max-scans", str(N_SCANS), "--out", str(out)]) == 0
    return json.loads(buf.getvalue()), out


def test_lmkf_and_ekf_track_gps_while_dead_reckoning_drifts(results):
    rows = {r["estimator"]: r for r in results[0]["results"]}
    assert rows["dead_reckoning"]["rmse_position_m"] > 20.0
    assert rows["dead_reckoning"]["ate_se2_m"] > 20.0
    for name in ("lmkf", "ekf"):
        assert rows[name]["ate_se2_m"] < BOUND_ALIGNED_M, rows[name]
        assert rows[name]["rmse_position_m"] < BOUND_M, rows[name]
        assert rows[name]["ate_se2_m"] <= rows[name]["rmse_position_m"]
        assert rows[name]["max_position_error_m"] >= rows[name]["rmse_position_m"]
        assert rows[name]["landmarks"] > 50


def test_json_has_the_documented_fields_and_no_nan(results):
    data, out = results
    for r in data["results"]:
        for key in ("estimator", "rmse_position_m", "max_position_error_m", "runtime_s", "landmarks"):
            assert key in r
        for key in ("rmse_position_m", "max_position_error_m", "ate_se2_m", "runtime_s"):
            assert np.isfinite(r[key])
        assert r["error"] is None
    assert (out / "victoria_park_paths.png").stat().st_size > 10_000


def test_same_run_twice_gives_the_same_numbers(capsys):
    args = ("--estimators", "lmkf,dead_reckoning", "--max-scans", "300", "--no-plot")
    a = _json_run(capsys, *args)["results"]
    b = _json_run(capsys, *args)["results"]
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("runtime_s", "realtime_factor")} for r in rows]  # noqa: E731
    assert strip(a) == strip(b)


def test_json_run_shows_progress_on_stderr_and_keeps_stdout_json(capsys):
    assert main(["victoria-park", "--json", "--estimators", "dead_reckoning,lmkf", "--max-scans", "60",
                 "--no-plot"]) == 0
    cap = capsys.readouterr()
    data = json.loads(cap.out)
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("[victoria-park]")]
    assert [ln.split()[1] for ln in lines] == ["1/2", "dead_reckoning:", "2/2", "lmkf:"], cap.err
    lm = next(r for r in data["results"] if r["estimator"] == "lmkf")
    assert f"RMSE vs GPS {lm['rmse_position_m']:.2f} m" in lines[-1]
    assert main(["victoria-park", "--json", "--estimators", "lmkf", "--max-scans", "60", "--no-plot",
                 "--no-progress"]) == 0
    assert "[victoria-park]" not in capsys.readouterr().err


def test_table_prints_paper_numbers_beside_ours(capsys):
    assert main(["victoria-park", "--estimators", "lmkf", "--max-scans", "100", "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert "1.20" in text and "3.46" in text and "45.43" in text and "lmkf" in text


def test_unknown_estimator_is_an_argparse_error_listing_the_names(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["victoria-park", "--estimators", "lmkf,nope", "--no-plot"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "nope" in err and "ekf_compass" in err and "ickf" in err and "Traceback" not in err


@pytest.mark.parametrize("argv", [["--max-scans", "0"], ["--max-scans", "x"], ["--max-range", "-1"],
                                  ["--sigma-v", "nan"], ["--max-scans", "99999"]])
def test_bad_arguments_are_argparse_errors(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["victoria-park", "--no-plot", "--estimators", "dead_reckoning", *argv])
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_missing_data_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["victoria-park", "--data", str(tmp_path), "--no-plot"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "LMKF_VICTORIA_PARK" in err and "shared/data/victoria_park" in err


def test_run_estimator_reports_a_failing_filter_instead_of_crashing():
    from lmkf_gym.lmkf.datasets import victoria_park as vp
    from lmkf_gym.lmkf.dead_reckoning import DeadReckoning

    class Broken(DeadReckoning):
        def update(self, detections):
            raise RuntimeError("boom")

    log = vp.load(max_scans=5)
    out = cli_vp.run_estimator(log, Broken(), name="broken")
    assert out.error and "boom" in out.error
    row = cli_vp.summarise(log, out)
    assert np.isnan(row["rmse_position_m"]) and row["error"]


def test_sigma_theta_measured_uses_the_heading_validation_error(capsys):
    from lmkf_gym.lmkf.datasets import victoria_park as vp
    data = _json_run(capsys, "--estimators", "dead_reckoning", "--max-scans", "50", "--no-plot",
                     "--sigma-theta-deg", "measured")
    import math
    assert data["config"]["sigma_theta_deg"] == math.degrees(vp.load(max_scans=50).meta["heading_sigma_rad"])


def test_bench_victoria_park_json_smoke(capsys):
    """`lmkf-gym bench victoria-park` on a few scans: one JSON object, a row per estimator."""
    assert main(["bench", "victoria-park", "--estimators", "lmkf,ekf", "--max-scans", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scans"] == 100 and set(out["replay"]) == {"lmkf", "ekf"}
    for r in out["replay"].values():
        assert r["seconds"] > 0 and r["realtime_factor"] > 0 and np.isfinite(r["rmse_position_m"])
    assert isinstance(out["lmkf_target_met"], bool)


def test_bench_victoria_park_leaves_the_opt_in_smoother_to_its_own_benchmark(capsys):
    """Issue 23 sec. 6: ``bench victoria-park`` (and so ``bench all``) ran isam2's whole run,
    tens of minutes; its default is now every estimator that is not ``opt_in``, and
    ``bench smoother-victoria-park`` runs isam2 beside LMKF with the time ratio and both errors."""
    import argparse

    import lmkf_gym.lmkf as lmkf
    from lmkf_gym.experiments.bench import victoria_park as bvp
    p = argparse.ArgumentParser()
    bvp.add_arguments(p)
    default = p.parse_args([]).estimators.split(",")
    assert "isam2" not in default and "lmkf" in default and "dead_reckoning" in default
    assert set(default) == {n for n in lmkf.ESTIMATORS
                            if not (lmkf.estimator_class(n).opt_in and lmkf.estimator_class(n).builds_map)}
    if "isam2" not in lmkf.ESTIMATORS:
        pytest.skip("needs the gtsam extra")
    assert main(["bench", "smoother-victoria-park", "--max-scans", "60", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scans"] == 60 and out["lmkf"]["runtime_s"] > 0 and out["isam2"]["runtime_s"] > 0
    assert out["isam2_over_lmkf"] == pytest.approx(out["isam2"]["runtime_s"] / out["lmkf"]["runtime_s"])
    assert np.isfinite(out["isam2"]["rmse_position_m"]) and np.isfinite(out["isam2"]["batch_rmse_position_m"])
    assert out["target_met"] == (out["isam2_over_lmkf"] <= 10.0)


def test_bench_all_reports_its_total_time_against_the_budget(capsys, monkeypatch):
    """``bench all`` runs the default benchmarks (not the opt-in ones) and ends with a
    ``bench_all`` line: each one's seconds, the total and whether it met the budget."""
    import types

    import lmkf_gym.experiments.bench as bench
    ran = []

    def fake(name, seconds):
        def main(args):
            ran.append(name)
            bench_clock[0] += seconds
            print(json.dumps({name: True}))
            return 0
        return types.SimpleNamespace(main=main, add_arguments=lambda p: p.add_argument("--json", action="store_true"))

    bench_clock = [0.0]
    monkeypatch.setattr(bench.time, "perf_counter", lambda: bench_clock[0])
    monkeypatch.setattr(bench, "_module", lambda name: fake(name, 100.0 if name == "victoria_park" else 10.0))
    assert main(["bench", "all", "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert ran == list(bench.BENCHMARKS) and "smoother_victoria_park" not in ran
    summary = lines[-1]["bench_all"]
    assert summary["total_s"] == 140.0 and summary["seconds"]["victoria_park"] == 100.0
    assert summary["budget_s"] == bench.BUDGET_S == 600.0 and summary["budget_met"] is True
    monkeypatch.setattr(bench, "_module", lambda name: fake(name, 200.0))
    assert main(["bench", "all"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith("budget 600 s NOT met")


def test_trajectories_load_in_evo_and_give_the_table_rmse(tmp_path, capsys):
    fi = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics as em
    from evo.core import sync

    data = _json_run(capsys, "--estimators", "lmkf,isam2", "--max-scans", "150", "--no-plot",
                     "--trajectories", str(tmp_path / "traj"))
    rows = {r["estimator"]: r for r in data["results"]}
    gps = fi.read_tum_trajectory_file(str(tmp_path / "traj" / "victoria_park_gps.tum"))
    for name in ("lmkf", "isam2"):
        est = fi.read_tum_trajectory_file(str(tmp_path / "traj" / f"victoria_park_{name}_est.tum"))
        ref, est = sync.associate_trajectories(gps, est, max_diff=1e-6)
        ape = em.APE(em.PoseRelation.translation_part)
        ape.process_data((ref, est))
        assert ape.get_statistic(em.StatisticsType.rmse) == pytest.approx(rows[name]["rmse_position_m"], abs=1e-6)
        assert (tmp_path / "traj" / f"victoria_park_{name}_map.csv").read_text().startswith("id,x,y,")
    assert np.isfinite(rows["isam2"]["batch_rmse_position_m"]) and np.isfinite(rows["isam2"]["rpe_10m_dist_m"])


def test_bad_trajectories_dir_fails_before_any_work(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["victoria-park", "--estimators", "lmkf", "--no-plot", "--trajectories", str(tmp_path / "a" / "b")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--trajectories" in err and "does not exist" in err and "running" not in err
