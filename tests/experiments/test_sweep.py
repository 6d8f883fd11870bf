"""`lmkf-gym sweep`: presets, input checks, resume, failed tasks, pinned BLAS, real replays.

Fast: tiny kinematic logs (``--log-source tiny``, ~500 steps), 2-3 seeds, 1-2 estimators;
the scheduler tests use the synthetic stand-in task (through ``sweep_helpers``: not a CLI option).
"""

import json
import math
import sqlite3

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.sweeps.presets import preset_cells
from lmkf_gym.experiments.sweeps.store import open_store
from lmkf_gym.experiments.sweeps.command import check_scheduler_address
from sweep_helpers import run_sweep, split_task


def run_cli(tmp_path, *args, db="r.db"):
    """The sweep command; ``--task SPEC`` (not a CLI option) goes through the test helper."""
    args, task = split_task(args)
    argv = ["sweep", "--db", str(tmp_path / db), "--log-dir", str(tmp_path / "logs"),
            "--out", str(tmp_path / "out"), "--log-source", "tiny", "--no-progress", "--no-figures", *args]
    if task != "replay":
        return run_sweep(argv[1:], task=task)
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def result_rows(db_path):
    """Stored rows without timings: (scenario, speed, sigma, estimator, seed, status, metrics)."""
    with open_store(db_path) as s:
        rows = s.rows()
    out = []
    for r in rows:
        m = json.loads(r["metrics_json"])
        m = {k: v for k, v in m.items() if k not in ("ms_per_step", "runtime_s", "task_cpu_s")}  # timings
        out.append((r["scenario"], r["speed_mps"], r["sigma_theta_deg"], r["sigma_v_mps"], r["estimator"],
                    r["seed"], r["status"], json.dumps(m, sort_keys=True)))
    return sorted(out)


# -- presets --------------------------------------------------------------------------------
def test_fig4_and_fig5_are_three_speeds_by_five_noise_levels_with_sigma_G_equal_sigma_theta():
    for name, path in (("fig4", "closed_loop"), ("fig5", "open_loop")):
        cells = preset_cells(name)
        assert len(cells) == 15
        assert {c.scenario for c in cells} == {path}
        assert {c.speed_mps for c in cells} == {1.0, 2.0, 3.0}
        assert sorted({round(c.sigma_deg, 9) for c in cells}) == [1.0, 2.0, 3.0, 4.0, 5.0]
        assert all(c.noise.sigma_G_rad == c.noise.sigma_theta_rad for c in cells)
        assert all(c.noise.sigma_v_mps == 0.1 for c in cells)


def test_fig6_reuses_the_cells_of_fig4_and_fig5_and_all_has_each_cell_once():
    assert set(preset_cells("fig6")) == set(preset_cells("fig4")) | set(preset_cells("fig5"))
    everything = preset_cells("all")
    assert len(everything) == len(set(everything))
    assert set(preset_cells("fig7")) <= set(everything)


def test_fig7_varies_sigma_v_at_two_metres_per_second_and_fig3_keeps_curves():
    cells = preset_cells("fig7")
    assert len(cells) == 2 * 4 * 5
    assert {c.speed_mps for c in cells} == {2.0}
    assert sorted({c.noise.sigma_v_mps for c in cells}) == [0.1, 0.2, 0.3, 0.4]
    fig3 = preset_cells("fig3")
    assert all(c.curve and c.noise.sigma_v_mps == 0.2 and math.isclose(c.sigma_deg, 2.0) for c in fig3)


# -- bad input: a clear error before any work ------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["--preset", "fig99"], "unknown preset 'fig99'; valid choices: fig3"),
    (["--preset", "fig4", "--estimators", "lmkf,kalman"], "unknown estimator(s) 'kalman'; valid choices: lmkf"),
    (["--preset", "fig4", "--scheduler", "tcp://localhost"], "malformed scheduler address"),
    (["--preset", "fig4", "--scheduler", "localhost:99999"], "malformed scheduler address"),
    (["--preset", "fig4", "--runs", "0"], "--runs must be >= 1"),
])
def test_bad_input_is_a_clear_error_before_any_work(tmp_path, capsys, args, message):
    assert run_cli(tmp_path, *args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
    assert not (tmp_path / "r.db").exists()


def test_an_unwritable_database_path_is_a_clear_error_before_any_work(tmp_path, capsys):
    (tmp_path / "blocker").write_text("a file, not a directory")
    code = run_cli(tmp_path, "--preset", "fig4", "--runs", "1", db="blocker/r.db")
    assert code == 2
    assert "results database" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_scheduler_addresses_get_a_scheme_and_are_otherwise_kept():
    assert check_scheduler_address("10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert check_scheduler_address("tls://sched.example:8786") == "tls://sched.example:8786"
    with pytest.raises(ValueError, match="malformed"):
        check_scheduler_address("http//x:1")


# -- running ---------------------------------------------------------------------------------
def test_a_rerun_skips_finished_rows_and_adds_only_the_new_seeds(tmp_path, capsys):
    common = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--task", "synthetic", "--workers", "2"]
    assert run_cli(tmp_path, *common, "--runs", "2") == 0
    first = result_rows(tmp_path / "r.db")
    assert len(first) == 2 * 2 * 2  # paths x estimators x seeds
    capsys.readouterr()
    assert run_cli(tmp_path, *common, "--runs", "3") == 0
    out = capsys.readouterr().out
    assert "12 planned, 8 already in the database, 4 ran ok, 0 failed" in out
    second = result_rows(tmp_path / "r.db")
    assert set(first) <= set(second) and len(second) == 12


def test_grid_cells_keep_per_step_nees_and_a_row_stored_without_it_is_replayed_once_for_it(tmp_path, capsys):
    assert all(c.nees_curve for c in preset_cells("fig4") + preset_cells("fig5"))
    assert not any(c.nees_curve for c in preset_cells("fig3"))
    common = ["--preset", "fig4", "--estimators", "lmkf", "--runs", "1", "--workers", "1"]
    assert run_cli(tmp_path, *common) == 0
    with open_store(tmp_path / "r.db") as s:
        keys = s.finished_keys(with_nees_curves=True)
        assert keys == s.finished_keys() and len(keys) == 15
        h, _, _ = sorted(keys)[0]
        (cfg,) = s.configs("config_hash=?", (h,))
        (nees,) = s.nees_curves(h, "lmkf").values()
        assert nees.size == cfg["n_steps"] and np.isfinite(nees[1:]).all()
        s.conn.execute("DELETE FROM nees_curves WHERE config_hash=?", (h,))
    capsys.readouterr()
    assert run_cli(tmp_path, *common) == 0
    assert "15 planned, 14 already in the database, 1 ran ok" in capsys.readouterr().out
    assert run_cli(tmp_path, *common) == 0
    assert "15 planned, 15 already in the database, 0 ran ok" in capsys.readouterr().out


def test_a_crashing_task_is_a_failed_row_and_the_sweep_goes_on(tmp_path, capsys):
    code = run_cli(tmp_path, "--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "2",
                   "--task", "synthetic:fail=ekf", "--workers", "1")
    assert code == 1
    out = capsys.readouterr().out
    assert "4 ran ok, 4 failed" in out and "synthetic failure of ekf" in out
    with open_store(tmp_path / "r.db") as s:
        failed = s.rows("r.status='failed'")
        assert {r["estimator"] for r in failed} == {"ekf"} and len(failed) == 4
        assert all("RuntimeError: synthetic failure of ekf" in r["error"] for r in failed)
        assert all(r["rmse_position_m"] is None for r in failed)
        assert len(s.rows("r.status='ok'")) == 4


def test_worker_processes_run_with_one_blas_thread(tmp_path):
    assert run_cli(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "2", "--task", "synthetic",
                   "--workers", "2") == 0
    with open_store(tmp_path / "r.db") as s:
        values = {json.loads(r["metrics_json"])["omp_num_threads"] for r in s.rows()}
    assert values == {"1"}


def test_real_replays_are_reproducible_across_worker_counts_and_paired_across_estimators(tmp_path):
    common = ["--preset", "fig3", "--estimators", "lmkf,lmkf_nosteer", "--runs", "2"]
    assert run_cli(tmp_path, *common, "--workers", "2", db="a.db") == 0
    assert run_cli(tmp_path, *common, "--workers", "1", db="b.db") == 0
    a, b = result_rows(tmp_path / "a.db"), result_rows(tmp_path / "b.db")
    assert a == b and len(a) == 8 and all(r[6] == "ok" for r in a)
    rmse = {(r[0], r[4], r[5]): json.loads(r[7])["rmse_position_m"] for r in a}
    # different seeds give different noise, different estimators different results
    assert rmse[("closed_loop", "lmkf", 0)] != rmse[("closed_loop", "lmkf", 1)]
    assert rmse[("closed_loop", "lmkf", 0)] != rmse[("closed_loop", "lmkf_nosteer", 0)]
    with open_store(tmp_path / "a.db") as s:
        (cfg,) = [c for c in s.configs() if c["scenario"] == "closed_loop"]
        curves = s.curves(cfg["config_hash"])
    assert set(curves) == {"lmkf", "lmkf_nosteer"}
    assert all(len(c) == cfg["n_steps"] for per_seed in curves.values() for c in per_seed.values())


def test_rows_record_the_estimator_code_version(tmp_path):
    assert run_cli(tmp_path, "--preset", "fig3", "--estimators", "lmkf", "--runs", "1", "--workers", "1") == 0
    conn = sqlite3.connect(tmp_path / "r.db")
    versions = {v for (v,) in conn.execute("SELECT estimator_version FROM runs")}
    conn.close()
    assert len(versions) == 1 and len(versions.pop()) == 12


def test_rows_of_changed_estimator_code_are_reported_and_rerun_on_request(tmp_path, capsys):
    common = ["--preset", "fig3", "--estimators", "lmkf", "--runs", "2", "--task", "synthetic", "--workers", "1"]
    assert run_cli(tmp_path, *common) == 0
    conn = sqlite3.connect(tmp_path / "r.db")
    with conn:
        conn.execute("UPDATE runs SET estimator_version='old' WHERE seed=0")
    conn.close()
    capsys.readouterr()
    before = _runs(tmp_path / "r.db")
    assert run_cli(tmp_path, *common) == 0   # without --rerun-stale: reported, skipped, kept unchanged
    out = capsys.readouterr().out
    assert "note: 2 stored rows come from another version" in out and "4 already in the database" in out
    assert _runs(tmp_path / "r.db") == before
    assert run_cli(tmp_path, *common, "--rerun-stale") == 0
    out = capsys.readouterr().out
    assert "rerunning 2 rows of older estimator code; each stored row is replaced" in out and "2 ran ok" in out
    conn = sqlite3.connect(tmp_path / "r.db")
    assert {v for (v,) in conn.execute("SELECT estimator_version FROM runs")} != {"old"}
    assert conn.execute("SELECT COUNT(*) FROM runs WHERE estimator_version='old'").fetchone()[0] == 0
    conn.close()


def _runs(db):
    """{key: the whole stored row} of every run, with its curve."""
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    rows = {(r["config_hash"], r["estimator"], r["seed"]): dict(r) for r in conn.execute(
        "SELECT r.*, c.errors FROM runs r LEFT JOIN curves c USING (config_hash, estimator, seed)")}
    conn.close()
    return rows


def test_a_failed_rerun_of_a_stale_row_keeps_the_old_row(tmp_path, capsys):
    """--rerun-stale: a rerun that fails stores nothing; the old ok row stays (still stale, so the
    next --rerun-stale retries it); the failure is counted and the exit status is 1."""
    common = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "2", "--workers", "1"]
    assert run_cli(tmp_path, *common, "--task", "synthetic") == 0
    conn = sqlite3.connect(tmp_path / "r.db")
    with conn:
        conn.execute("UPDATE runs SET estimator_version='old' WHERE seed=0")
    conn.close()
    before = _runs(tmp_path / "r.db")
    capsys.readouterr()
    assert run_cli(tmp_path, *common, "--task", "synthetic:fail=lmkf", "--rerun-stale") == 1
    out = capsys.readouterr().out
    assert "rerunning 4 rows" in out and "2 ran ok, 2 failed" in out and "failed lmkf: RuntimeError" in out
    after = _runs(tmp_path / "r.db")
    assert set(after) == set(before)
    for k, r in after.items():
        if k[1] == "lmkf" or k[2] == 1:
            assert r == before[k]                          # the failed reruns' rows and current rows: unchanged
        else:
            assert r["status"] == "ok" and r["estimator_version"] not in ("old", "unknown")
            assert r["finished_at"] > before[k]["finished_at"] and r["errors"] is not None
    assert run_cli(tmp_path, *common, "--task", "synthetic", "--rerun-stale") == 0
    assert "rerunning 2 rows" in capsys.readouterr().out
    assert all(r["estimator_version"] != "old" for r in _runs(tmp_path / "r.db").values())


def test_the_nav_preset_drives_episodes_on_the_estimate_and_stores_their_outcome(tmp_path):
    code = run_cli(tmp_path, "--preset", "nav", "--estimators", "lmkf", "--runs", "1", "--workers", "2",
                   "--nav-route-m", "15")
    assert code == 0
    with open_store(tmp_path / "r.db") as s:
        rows = s.rows()
    assert len(rows) == 9 and all(r["status"] == "ok" and r["log_source"] == "nav" for r in rows)
    for r in rows:
        m = json.loads(r["metrics_json"])
        assert m["route_length_m"] == pytest.approx(15.0, abs=0.5)
        if m["success"]:
            assert m["time_to_goal_s"] == pytest.approx(15.0 / r["speed_mps"], rel=0.5)
    assert sum(json.loads(r["metrics_json"])["success"] for r in rows) >= 6


def test_replay_task_seeds_unfs_with_the_run_seed(monkeypatch):
    """UnFS's own draws (sampling, resampling) change with the run as the noise does (its
    ``uses_rng`` capability); the other estimators have no seed field."""
    import sys

    from lmkf_gym.experiments.sweeps.tasks import Task, replay_task
    from lmkf_gym.envs.kinematic import simulate_log
    from lmkf_gym.lmkf.noise import NoiseConfig

    replay_mod = sys.modules["lmkf_gym.lmkf.replay"]
    built = []
    real_build = replay_mod.build

    def spy(name, *a, **k):
        est = real_build(name, *a, **k)
        built.append((name, getattr(est.config, "seed", None)))
        return est

    monkeypatch.setattr(replay_mod, "build", spy)
    log = simulate_log(np.array([[5.0, 2.0], [8.0, -3.0]]), lambda pose, dt: (1.0, 0.0), 40)
    for est, seed in [("unfs", 3), ("unfs", 4), ("lmkf", 3), ("lmkf_nosteer", 3)]:
        row = replay_task(log, Task("h", NoiseConfig(), est, seed))
        assert np.isfinite(row["metrics"]["rmse_position_m"])
    assert built == [("unfs", 3), ("unfs", 4), ("lmkf", None), ("lmkf_nosteer", None)]


def test_trajectories_of_the_first_seeds_are_written_and_match_the_rows(tmp_path):
    from lmkf_gym.lmkf import trajectory_io as T
    from lmkf_gym.lmkf import metrics as M

    d = tmp_path / "traj"
    assert run_cli(tmp_path, "--preset", "fig3", "--estimators", "lmkf,isam2", "--runs", "2", "--workers", "1",
                   "--trajectories", str(d)) == 0
    files = sorted(p.name for p in d.iterdir())
    assert len(files) == 2 * 2 * 3 + 2 and all("_seed0_" in f for f in files)   # isam2: + _smoothed
    with open_store(tmp_path / "r.db") as s:
        rows = {(r["config_hash"], r["estimator"]): json.loads(r["metrics_json"]) for r in s.rows() if r["seed"] == 0}
    for (h, est), m in rows.items():
        _, ref = T.read_tum(d / f"{h}_{est}_seed0_gt.tum")
        _, pose = T.read_tum(d / f"{h}_{est}_seed0_est.tum")
        assert M.ate(pose, ref, "se2").rmse == pytest.approx(m["ate_se2_m"], abs=1e-6)
    assert {e for _, e in rows} == {"lmkf", "isam2"}


def test_bad_trajectories_arguments_fail_before_any_work(tmp_path, capsys):
    assert run_cli(tmp_path, "--preset", "fig3", "--runs", "1", "--trajectories", str(tmp_path / "x" / "y")) == 2
    assert "does not exist" in capsys.readouterr().err
    assert run_cli(tmp_path, "--preset", "fig3", "--runs", "1", "--trajectories", str(tmp_path),
                   "--trajectory-seeds", "0") == 2
    assert not (tmp_path / "r.db").exists()


@pytest.mark.slow
def test_smoother_preset_with_isam2_and_the_report_section(tmp_path):
    from lmkf_gym.experiments.analysis import dataset, report

    cells = preset_cells("smoother")
    assert {(c.scenario, c.speed_mps, round(c.sigma_deg, 6)) for c in cells} == {
        (s, v, sig) for s in ("closed_loop", "open_loop") for v in (1.0, 3.0) for sig in (1.0, 3.0, 5.0)}
    assert run_cli(tmp_path, "--preset", "smoother", "--estimators", "lmkf,isam2", "--runs", "2",
                   "--workers", "1") == 0
    ds = dataset.load(tmp_path / "r.db")
    text = "\n".join(report.smoother_section(ds))
    assert text.count("(2 paired runs)") == 12
    rows = [line for line in text.splitlines() if line.startswith("| iSAM2 (smoother) |")]
    assert len(rows) == 12 and all(r.split("|")[3].strip() == "1.00" for r in rows)  # itself / itself
    batch = [float(line.split("|")[3]) for line in text.splitlines() if line.startswith("| isam2 batch optimum |")]
    assert len(batch) == 12 and np.median(batch) < 1.0    # the smoothed optimum beats the causal estimate
    # the one-table summary (lmkf-gym results smoother): a row per cell, LMKF's ratio to isam2's
    # causal RMSE recomputed here from the stored rows
    summary = report.smoother_summary(ds)
    assert len(summary) == 2 + 12
    first = [c.strip() for c in summary[2].split("|")[1:-1]]
    assert first[:4] == ["closed loop", "1", "1", "2"]
    cond = dict(scenario="closed_loop", speed_mps=1.0)
    cell = [r for r in ds.rows if all(r[k] == v for k, v in cond.items())
            and abs(r["sigma_theta_deg"] - 1.0) < 1e-9 and r["status"] == "ok"]
    mean = {e: np.mean([r["rmse_position_m"] for r in cell if r["estimator"] == e]) for e in ("lmkf", "isam2")}
    assert first[4] == f"{mean['isam2']:.3f}"
    assert first[6].split(" [")[0] == f"{mean['lmkf'] / mean['isam2']:.2f}"
    from lmkf_gym.experiments import cli
    assert cli.main(["results", "smoother", "--db", str(tmp_path / "r.db")]) == 0


def test_the_log_code_version_is_that_of_the_simulator_files_not_of_the_checkout():
    """code_version(source) names the files that make a source's logs; every one exists (a
    wrong root once made the list empty, so the version was HEAD and changed at every commit)."""
    import subprocess

    from lmkf_gym.experiments.sweeps import log_cache as logs

    for source, paths in logs._CODE.items():
        missing = [p for p in paths if not (logs.ROOT / p).exists()]
        assert not missing, (source, missing)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=logs.ROOT, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    want = subprocess.run(["git", "log", "-1", "--format=%h", "--", *logs._CODE["mujoco"]], cwd=logs.ROOT,
                          capture_output=True, text=True).stdout.strip()
    assert want and logs.code_version("mujoco") == want
