"""lmkf-gym compare: the CLI on a short route, its JSON, figures, determinism and bad input."""

import json

import numpy as np

import pytest

from lmkf_gym.experiments.cli import main

SHORT = ["--scenario", "open_loop", "--route-length", "35", "--speed", "3"]
KEYS = {"estimator", "success_rate", "rmse_position_m", "max_position_error_m", "rmse_landmarks_m", "nees_mean",
        "ms_per_step"}


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_compare_runs_1_json_on_a_short_route(tmp_path, capsys):
    res = _json(capsys, ["compare", *SHORT, "--estimators", "lmkf,ekf_compass", "--runs", "1", "--json",
                         "--no-progress", "--out", str(tmp_path)])
    assert set(res) == {"results", "config"}
    assert [r["estimator"] for r in res["results"]] == ["lmkf", "ekf_compass"]
    for r, d in zip(res["results"], res["config"]["details"]):
        assert set(r) == KEYS  # exactly the keys
        assert r["success_rate"] == 1.0  # 35 m with the paper's noise: both reach the goal
        # seed 0 (the env's seed streams of 2026-12-25, envs.seeding) measures RMSE 0.058 m (LMKF),
        # 0.054 m (EKF+compass), maximum 0.12 m, landmark RMSE 0.23 / 0.16 m, mean NEES 0.98 and
        # 1.16 (one 35 m run: over seeds 0-7 the mean NEES spreads 1.0-5.3): an estimate twice
        # as far off fails the RMSE bound, a covariance wrong by a factor of two (NEES 0.5 or 2)
        # the NEES bounds
        assert 0.03 < r["rmse_position_m"] < 0.1 and r["rmse_position_m"] <= r["max_position_error_m"] < 0.2
        assert 0.05 < r["rmse_landmarks_m"] < 0.3
        assert 0.6 < r["nees_mean"] < 1.9
        assert r["ms_per_step"] > 0
        assert d["estimator"] == r["estimator"] and d["collisions"] == 0
        lo, hi = d["nees_bounds_95"]
        assert 0 < lo < 2 < hi
    cfg = res["config"]
    assert cfg["runs"] == 1 and cfg["seed"] == 0 and cfg["route_length_m"] == pytest.approx(35.0)
    assert cfg["noise"]["sigma_theta_rad"] == pytest.approx(0.0174533, rel=1e-4)
    for path in cfg["figures"]:
        assert (tmp_path / path.split("/")[-1]).stat().st_size > 10_000


def test_same_seed_same_numbers_and_runs_are_paired(capsys):
    argv = ["compare", *SHORT, "--route-length", "20", "--estimators", "lmkf", "--runs", "2", "--seed", "7",
            "--json", "--no-progress", "--no-figures"]
    a = _json(capsys, argv)["results"][0]
    b = _json(capsys, argv)["results"][0]
    drop = ("ms_per_step",)
    assert {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}
    c = _json(capsys, argv[:-5] + ["--seed", "8", "--json", "--no-progress", "--no-figures"])["results"][0]
    assert c["rmse_position_m"] != a["rmse_position_m"]


def test_run_i_uses_the_same_noise_seed_for_every_estimator(monkeypatch, capsys):
    import lmkf_gym.experiments.navigation.compare as compare
    from lmkf_gym.envs.car_nav import CarSlamNavEnv

    calls = []
    real = compare.run_episode

    def spy(name, scenario, noise, seed, speed, **kw):
        calls.append((name, seed))
        return real(name, scenario, noise, seed, speed, **kw)

    monkeypatch.setattr(compare, "run_episode", spy)
    main(["compare", *SHORT, "--route-length", "8", "--estimators", "lmkf,ekf", "--runs", "2", "--seed", "5",
          "--json", "--no-progress", "--no-figures"])
    capsys.readouterr()
    assert sorted(calls) == [("ekf", 5), ("ekf", 6), ("lmkf", 5), ("lmkf", 6)]
    # the same seed gives every estimator the same readings (noise drawn by the env, not the filter)
    obs = [CarSlamNavEnv(name, "open_loop", route_length_m=8).reset(seed=5)[0] for name in ("lmkf", "ekf")]
    assert obs[0]["speed"] == obs[1]["speed"] and obs[0]["steering"] == obs[1]["steering"]


@pytest.mark.parametrize("argv,message", [
    (["--estimators", "lmkf,kalman9000"], "unknown estimator(s) 'kalman9000'; valid choices: lmkf, lmkf_corr"),
    (["--runs", "0"], "must be >= 1"),
    (["--runs", "two"], "expected an integer"),
    (["--speed", "-1"], "must be > 0.0"),
    (["--scenario", "moon"], "unknown scenario 'moon'; valid: closed_loop, open_loop or a .json path"),
    (["--sigma-theta-deg", "nan"], "finite"),
])
def test_bad_arguments_exit_2_without_traceback(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["compare", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_speed_above_the_car_limit_is_an_argparse_style_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", *SHORT, "--speed", "9", "--estimators", "lmkf", "--runs", "1", "--no-progress",
              "--no-figures"])
    assert exc.value.code == 2
    assert "speed limit" in capsys.readouterr().err


def test_trajectories_are_written_per_estimator_and_run_and_load_in_evo(tmp_path, capsys):
    fi = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics as em

    d = tmp_path / "traj"
    res = _json(capsys, ["compare", *SHORT, "--route-length", "20", "--estimators", "lmkf,isam2", "--runs", "2",
                         "--json", "--no-progress", "--no-figures", "--trajectories", str(d)])
    details = {r["estimator"]: r for r in res["config"]["details"]}
    for name in ("lmkf", "isam2"):
        rmse = []
        for i in range(2):
            stem = d / f"{name}_run{i}_seed{i}"
            ref = fi.read_tum_trajectory_file(str(stem) + "_gt.tum")
            est = fi.read_tum_trajectory_file(str(stem) + "_est.tum")
            ape = em.APE(em.PoseRelation.translation_part)
            ape.process_data((ref, est))
            rmse.append(ape.get_statistic(em.StatisticsType.rmse))
            assert (tmp_path / "traj" / f"{name}_run{i}_seed{i}_map.csv").exists()
        # the table's position RMSE is the mean over runs of evo's APE without alignment
        assert sum(rmse) / 2 == pytest.approx(details[name]["ate_none_m"], abs=1e-6)
        assert details[name]["ate_se2_m"] <= details[name]["ate_none_m"] + 1e-12
    assert "no heading state" in (d / "lmkf_run0_seed0_est.tum").read_text().splitlines()[1]
    assert (d / "isam2_run0_seed0_smoothed.tum").exists() and details["isam2"]["batch_rmse_position_m"] > 0


def test_unwritable_trajectories_dir_is_a_clear_error_before_any_run(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exc:
        main(["compare", *SHORT, "--estimators", "lmkf", "--runs", "1", "--no-progress", "--no-figures",
              "--trajectories", str(tmp_path / "file")])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert "--trajectories" in captured.err and "not a directory" in captured.err and captured.out == ""


def test_error_figure_mean_is_over_all_runs_and_run_ends_are_marked():
    from lmkf_gym.experiments.navigation.compare import figure_errors, mean_while_all_run

    crash = np.array([1.0, 2.0, 9.0])       # the worst run ends early (a crash)
    good = np.array([1.0, 0.0, 1.0, 0.5, 0.5])
    np.testing.assert_allclose(mean_while_all_run([crash, good]), [1.0, 1.0, 5.0])  # never drops to the survivor
    runs = [dict(t=0.1 * np.arange(3), error=crash, collision=True, success=False),
            dict(t=0.1 * np.arange(5), error=good, collision=False, success=True)]
    fig = figure_errors({"ekf": runs})
    ax = fig.axes[0]
    thick = [ln for ln in ax.lines if ln.get_linewidth() == 1.5 and ln.get_marker() in (None, "None", "")]
    assert len(thick) == 1 and len(thick[0].get_xdata()) == 3
    markers = {ln.get_marker() for ln in ax.lines if len(ln.get_xdata()) == 1}
    assert {"x", "o"} <= markers


def test_the_table_marks_undefined_values_with_a_dash_not_nan():
    """A row where no run reached the goal has no time to goal: '-' in the table, not 'nan';
    an infinite NEES (a singular covariance) stays 'inf'."""
    import math

    from lmkf_gym.experiments.navigation.compare import format_table
    row = dict(estimator="unfs", success_rate=0.0, runs=2, collisions=1, missed=1, estimator_failures=0,
               time_to_goal_s=math.nan, cross_track_m=1.91, rmse_position_m=4.843, max_position_error_m=13.12,
               ate_se2_m=3.136, rpe_10m_m=1.006, rmse_landmarks_m=4.116, nees_mean=math.inf,
               nees_bounds_95=(0.24, 5.57), ms_per_step=0.244)
    table = format_table([row, dict(row, estimator="lmkf", success_rate=1.0, time_to_goal_s=444.6, nees_mean=2.88)])
    unfs, lmkf = table.splitlines()[2:]
    assert "nan" not in table and unfs.split()[4] == "-" and "inf [0.24, 5.57]" in unfs
    assert lmkf.split()[4] == "444.6" and "2.88 [0.24, 5.57]" in lmkf


def test_compare_defaults_to_the_lookahead_that_measures_the_estimator_and_make_demo_uses_it():
    """Issue 26: with Bailey's 1 m the compass-free filters crash for a controller reason, and
    `make demo` quietly added --at-waypoint 5; now the default is the demo's, and the demo adds nothing."""
    import pathlib

    from lmkf_gym.experiments.cli import build_parser
    from lmkf_gym.experiments.navigation.compare import AT_WAYPOINT_M

    args = build_parser().parse_args(["compare", "--runs", "10", "--speed", "3"])  # the README's example
    assert args.at_waypoint == AT_WAYPOINT_M == 5.0
    makefile = (pathlib.Path(__file__).resolve().parents[2] / "Makefile").read_text()
    demo = next(line for line in makefile.splitlines() if "lmkf-gym compare" in line)
    assert "--at-waypoint" not in demo
