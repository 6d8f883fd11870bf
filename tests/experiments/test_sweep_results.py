"""`lmkf-gym results`: paired ratios, export, figures and the report, on a tiny real sweep."""

import csv
import io
import math

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.analysis import figures
from lmkf_gym.experiments.analysis.dataset import load, paired_ratio
from sweep_helpers import run_sweep
from test_sweep import run_cli


def test_paired_ratio_is_the_ratio_of_means_over_common_seeds_with_an_interval_around_it():
    num = {0: 2.0, 1: 4.0, 2: 6.0, 3: 100.0}
    den = {0: 1.0, 1: 2.0, 2: 3.0}
    r = paired_ratio(num, den)
    assert r.n == 3 and r.ratio == pytest.approx(2.0)
    assert r.lo == pytest.approx(2.0) and r.hi == pytest.approx(2.0)  # every pair has ratio 2
    noisy = paired_ratio({i: 2.0 + 0.5 * math.sin(i) for i in range(30)}, {i: 1.0 for i in range(30)})
    assert noisy.lo < noisy.ratio < noisy.hi
    assert noisy.ratio == pytest.approx(np.mean([2.0 + 0.5 * math.sin(i) for i in range(30)]))


def test_pairing_matters_the_interval_is_tighter_than_for_shuffled_pairs():
    rng = np.random.default_rng(0)
    common = rng.lognormal(0, 0.5, 40)  # a hard seed is hard for both filters
    num = {i: 3 * c * rng.lognormal(0, 0.05) for i, c in enumerate(common)}
    den = {i: c for i, c in enumerate(common)}
    paired = paired_ratio(num, den)
    shuffled = paired_ratio(num, dict(zip(rng.permutation(40).tolist(), den.values())))
    assert paired.hi - paired.lo < 0.5 * (shuffled.hi - shuffled.lo)


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("res")
    assert run_cli(tmp, "--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "3", "--workers", "2") == 0
    return tmp / "r.db"


def test_csv_export_has_one_line_per_run_with_metrics(tiny_db, capsys):
    assert cli.main(["results", "export", "--db", str(tiny_db), "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 2 * 2 * 3
    assert {r["estimator"] for r in rows} == {"lmkf", "ekf"}
    assert all(float(r["rmse_position_m"]) > 0 and r["status"] == "ok" for r in rows)


def test_markdown_export_summarises_each_cell_and_estimator(tiny_db, capsys):
    assert cli.main(["results", "export", "--db", str(tiny_db), "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith("| closed_loop") or ln.startswith("| open_loop")]
    assert len(lines) == 4 and all("| 3 | 0 |" in ln for ln in lines)


def test_export_of_a_missing_database_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["results", "export", "--db", str(tmp_path / "none.db")])
    assert exc.value.code == 2
    assert "does not exist" in capsys.readouterr().err


def test_fig3_plots_one_line_per_estimator_per_path(tiny_db):
    from lmkf_gym.experiments.sweeps.store import open_store
    with open_store(tiny_db) as s:
        ds = load(tiny_db)
        curves = figures.fig3_curves(s, ds)
    assert set(curves) == {"closed_loop", "open_loop"}
    fig = figures.fig3_rmse_over_time(curves)
    assert [len(ax.get_lines()) for ax in fig.axes] == [2, 2]
    figures.close(fig)


def test_the_report_states_verdicts_run_counts_and_writes_its_figures(tiny_db, tmp_path):
    out = tmp_path / "RESULTS.md"
    assert cli.main(["results", "report", "--db", str(tiny_db), "--out", str(out), "--figures",
                     str(tmp_path / "figs"), "--csv", str(tmp_path / "rows.csv")]) == 0
    text = out.read_text()
    assert "## The paper's claims" in text and "not measured" in text  # tiny logs: no fig4/5 cells
    assert "## Fig. 3" in text and (tmp_path / "figs" / "fig3_rmse_over_time.png").stat().st_size > 1000
    assert (tmp_path / "rows.csv").read_text().count("\n") == 1 + 12
    assert "| closed_loop |" in (tmp_path / "sweep_summary.md").read_text()


def test_the_report_refuses_to_overwrite_a_row_export_listing_runs_its_database_lacks(tiny_db, tmp_path, capsys):
    rows = tmp_path / "rows.csv.gz"
    argv = ["results", "report", "--db", str(tiny_db), "--out", str(tmp_path / "RESULTS.md"), "--figures",
            str(tmp_path / "figs"), "--csv", str(rows)]
    assert cli.main(argv) == 0
    assert cli.main(argv) == 0            # the same database again: every listed run is still there
    import gzip
    text = gzip.open(rows, "rt").read()
    first = text.splitlines()[1].split(",")
    first[9] = "999"                      # a run (seed 999) the tiny database does not hold
    study = text + ",".join(first) + "\n"
    with gzip.open(rows, "wt") as f:
        f.write(study)
    (tmp_path / "RESULTS.md").unlink()
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"--csv {rows} holds 13 runs, 1 of which are not in the rows this report of {tiny_db} uses" in err and "--force" in err
    assert gzip.open(rows, "rt").read() == study and not (tmp_path / "RESULTS.md").exists()  # nothing written
    assert cli.main([*argv, "--force"]) == 0
    assert gzip.open(rows, "rt").read() == text


def test_navigation_rows_do_not_mix_with_replay_rows_of_the_same_path_and_noise():
    from lmkf_gym.experiments.analysis.dataset import Dataset
    base = dict(scenario="closed_loop", speed_mps=1.0, wheelbase_m=1.0, sigma_v_mps=0.1, sigma_G_deg=1.0,
                sigma_theta_deg=1.0, sigma_r_m=0.1, sigma_phi_deg=1.0, compass_bias_deg=0.0, hard_iron_x=0.0,
                hard_iron_y=0.0, p_miss=0.0, clutter_per_epoch=0.0, estimator="lmkf", seed=0, status="ok")
    ds = Dataset([dict(base, log_source="mujoco", rmse_position_m=1.0),
                  dict(base, log_source="nav", rmse_position_m=5.0)], 0)
    assert ds.values("rmse_position_m", "lmkf", scenario="closed_loop") == {0: 1.0}
    assert ds.values("rmse_position_m", "lmkf", log_source="nav") == {0: 5.0}


def test_the_all_preset_writes_every_figure_with_bias_and_nav_cells_kept_apart(tmp_path):
    argv = ["--preset", "all", "--runs", "1", "--estimators", "lmkf",
            "--log-source", "tiny", "--workers", "2", "--no-progress", "--db", str(tmp_path / "r.db"),
            "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "out")]
    assert run_sweep(argv, task="synthetic") == 0
    names = {p.stem for p in (tmp_path / "out").glob("*.png")}
    assert names == {"fig3_rmse_over_time", "fig4_closed_loop_rmse", "fig5_open_loop_rmse", "fig6_rmse_spread",
                     "fig7_speed_noise", "compass_bias", "nav_closed_loop"}


# -- the step-by-step NEES test and the import of a row export --------------------------------
def test_stepwise_nees_averages_over_runs_at_each_step_and_counts_the_steps_inside_the_band():
    from lmkf_gym.experiments.analysis.dataset import stepwise_nees
    from lmkf_gym.lmkf.metrics import nees_bounds
    # N = 2 runs: band chi2(4)/2 = [0.24, 5.57]; step 0 undefined (NaN in one run) is left out;
    # the run averages of steps 1-3 are 1, 2 and 100: two of three inside, one above
    t = stepwise_nees({0: np.array([np.nan, 1.0, 3.0, 100.0]), 1: np.array([0.0, 1.0, 1.0, 100.0])})
    lo, hi = nees_bounds(2, 2)
    assert (t.n_runs, t.n_steps, t.lower, t.upper) == (2, 3, lo, hi)
    assert t.fraction_inside == pytest.approx(2 / 3) and t.fraction_above == pytest.approx(1 / 3)
    assert t.time_average == pytest.approx((1 + 2 + 100) / 3)
    # an infinite NEES (singular covariance, non-zero error) is outside, not dropped
    t = stepwise_nees({0: np.array([1.0, np.inf]), 1: np.array([2.0, 2.0])})
    assert t.n_steps == 2 and t.fraction_inside == 0.5 and t.fraction_above == 0.5
    assert stepwise_nees({}) is None
    with pytest.raises(ValueError, match="different lengths"):
        stepwise_nees({0: np.ones(3), 1: np.ones(4)})


def test_stepwise_nees_of_consistent_runs_is_about_95_percent_inside():
    from lmkf_gym.experiments.analysis.dataset import stepwise_nees
    rng = np.random.default_rng(0)
    ok = stepwise_nees({i: rng.chisquare(2, 4000) for i in range(50)})
    assert 0.93 < ok.fraction_inside < 0.97 and ok.time_average == pytest.approx(2.0, abs=0.02)
    # covariance too small by a factor of two: every NEES doubles, almost no step inside
    bad = stepwise_nees({i: 2 * rng.chisquare(2, 4000) for i in range(50)})
    assert bad.fraction_inside < 0.05 and bad.fraction_above > 0.95


def test_a_row_export_imports_back_into_an_equal_database(tmp_path, capsys):
    from lmkf_gym.experiments import cli
    from lmkf_gym.experiments.analysis.dataset import export_rows, import_rows, load
    argv = ["sweep", "--db", str(tmp_path / "a.db"), "--log-dir", str(tmp_path / "logs"), "--out",
            str(tmp_path / "out"), "--log-source", "tiny", "--no-progress", "--no-figures", "--preset", "fig3",
            "--estimators", "lmkf,ekf", "--runs", "2", "--workers", "1"]
    assert cli.main(argv) == 0
    text = export_rows(load(tmp_path / "a.db"), "csv")
    (tmp_path / "rows.csv").write_text(text)
    # every metric reads back as the stored float, bit for bit (a rebuilt report is the same)
    stored = {(r["config_hash"], r["estimator"], r["seed"]): r for r in load(tmp_path / "a.db").rows}
    for r in csv.DictReader(io.StringIO(text)):
        s = stored[(r["config_hash"], r["estimator"], int(r["seed"]))]
        assert float(r["rmse_position_m"]) == s["rmse_position_m"] and float(r["nees_mean"]) == s["nees_mean"]
    counts = import_rows(tmp_path / "rows.csv", tmp_path / "b.db", tmp_path / "logs", presets=("fig3",),
                         source="tiny")
    assert counts == dict(imported=8, already_present=0, unmatched=0, other_logs={})
    assert export_rows(load(tmp_path / "b.db"), "csv") == text
    assert import_rows(tmp_path / "rows.csv", tmp_path / "b.db", tmp_path / "logs", presets=("fig3",),
                       source="tiny")["already_present"] == 8
    # rows of a configuration the presets do not make are left out, not mixed in
    other = import_rows(tmp_path / "rows.csv", tmp_path / "c.db", tmp_path / "logs", presets=("fig4",),
                        source="tiny")
    assert other == dict(imported=0, already_present=0, unmatched=8, other_logs={})
    # rows made on a physics log the log directory does not hold (another simulator or MuJoCo
    # release records another log): counted per log and named by the command
    first = load(tmp_path / "a.db").rows[0]
    moved_text = text.replace(first["log_digest"], "0123456789abcdef")
    for h in {r["config_hash"] for r in load(tmp_path / "a.db").rows}:  # the hash covers the digest
        moved_text = moved_text.replace(h, h[::-1])
    (tmp_path / "moved.csv").write_text(moved_text)
    moved = import_rows(tmp_path / "moved.csv", tmp_path / "d.db", tmp_path / "logs", presets=("fig3",),
                        source="tiny")
    assert moved["imported"] == 0 and moved["unmatched"] == 8
    assert sum(moved["other_logs"].values()) == 8
    assert all(key[-1] == "0123456789abcdef" for key in moved["other_logs"])
    capsys.readouterr()
    assert cli.main(["results", "import", "--csv", str(tmp_path / "moved.csv"), "--db", str(tmp_path / "e.db"),
                     "--log-dir", str(tmp_path / "logs")]) == 0
    printed = capsys.readouterr().out
    # the command's presets replay mujoco logs only: tiny rows are of other configurations, not
    # rows of a path it replays made on another log
    assert "0 rows imported, 0 already present, 8 of other configurations left out" in printed
    assert "made on physics logs" not in printed
    # the smoother table of a database without isam2 rows: a clear error, not an empty table
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["results", "smoother", "--db", str(tmp_path / "a.db")])
    assert exit_info.value.code == 2
    assert "holds no isam2 rows" in capsys.readouterr().err


@pytest.mark.slow
def test_report_grades_against_the_papers_lmkf_tests_consistency_step_by_step_and_links_other_pages(tmp_path):
    from lmkf_gym.experiments.analysis import report
    argv = ["sweep", "--db", str(tmp_path / "r.db"), "--log-dir", str(tmp_path / "logs"), "--out",
            str(tmp_path / "out"), "--log-source", "tiny", "--no-progress", "--no-figures", "--preset", "fig4",
            "--estimators", "lmkf,lmkf_nosteer,ekf", "--runs", "3", "--workers", "1"]
    assert cli.main(argv) == 0
    (tmp_path / "docs" / "results").mkdir(parents=True)
    notes = tmp_path / "docs" / "results" / "notes.md"
    notes.write_text("## Summary (hand-written)\n\n- a note\n")
    (tmp_path / "docs" / "results" / "policy_results.md").write_text("# Policies on the estimate\n\ntext\n")
    out = tmp_path / "RESULTS.md"
    report.write_report(load(tmp_path / "r.db"), db=tmp_path / "r.db", out=out, figures_dir=tmp_path / "figs",
                        notes=notes)
    text = out.read_text()
    assert "nothing is typed in by hand" not in text and "The summary is the one hand-written part" in text
    assert "- a note" in text
    assert "- [Policies on the estimate](docs/results/policy_results.md)" in text
    assert "| claim (paper) | measured, paper's LMKF (`lmkf_nosteer`) |" in text
    # the step-by-step test: one row per closed-loop cell of the grid, N = 3 runs for each estimator
    assert "closed_loop, % of steps inside the band" in text and "| LMKF (N=3) | LMKF (paper, no G) (N=3) | EKF (N=3) |" in text


def test_an_export_of_a_sweep_with_overrides_imports_with_the_same_options(tmp_path, capsys):
    """`results import` takes the sweep's --preset and perception options: the rows of a sweep
    run with --unknown-association match only configurations built with it."""
    from lmkf_gym.experiments import cli
    from lmkf_gym.experiments.analysis.dataset import export_rows, import_rows, load
    argv = ["sweep", "--db", str(tmp_path / "a.db"), "--log-dir", str(tmp_path / "logs"), "--out",
            str(tmp_path / "out"), "--log-source", "tiny", "--no-progress", "--no-figures", "--preset", "fig3",
            "--estimators", "lmkf,ekf", "--runs", "2", "--workers", "1", "--unknown-association"]
    assert cli.main(argv) == 0
    text = export_rows(load(tmp_path / "a.db"), "csv")
    (tmp_path / "rows.csv").write_text(text)
    plain = import_rows(tmp_path / "rows.csv", tmp_path / "b.db", tmp_path / "logs", presets=("fig3",), source="tiny")
    assert plain["imported"] == 0 and plain["unmatched"] == 8
    counts = import_rows(tmp_path / "rows.csv", tmp_path / "c.db", tmp_path / "logs", presets=("fig3",), source="tiny",
                         perception={"unknown_association": True})
    assert counts == dict(imported=8, already_present=0, unmatched=0, other_logs={})
    assert export_rows(load(tmp_path / "c.db"), "csv") == text
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["results", "import", "--csv", str(tmp_path / "rows.csv"), "--db", str(tmp_path / "d.db"),
                  "--preset", "fig99"])
    assert exit_info.value.code == 2 and "unknown preset 'fig99'" in capsys.readouterr().err


def test_the_committed_cluttered_nav_export_rebuilds_its_database(tmp_path, capsys, monkeypatch):
    """docs/results/nav_clutter_rows.csv.gz (3,600 episodes) imports with the options its sweep
    ran with, and `results nav` prints its table again (e.g. LMKF 82 % at 2 m/s, 5 deg)."""
    import pathlib

    from lmkf_gym.experiments import cli
    repo = pathlib.Path(__file__).resolve().parents[2]
    monkeypatch.chdir(repo)
    db = str(tmp_path / "nav.db")
    assert cli.main(["results", "import", "--csv", "docs/results/nav_clutter_rows.csv.gz", "--db", db,
                     "--preset", "nav", "--landmarks", "lidar",
                     "--scenario", "docs/results/scenarios/cluttered_1.json"]) == 0
    assert "3600 rows imported, 0 already present, 0 of other configurations left out" in capsys.readouterr().out
    assert cli.main(["results", "nav", "--db", db]) == 0
    table = capsys.readouterr().out
    assert "`docs/results/scenarios/cluttered_1.json`" in table
    assert "| 2 | 5 | 82 / 0.45 / 101 |" in table


def test_the_committed_perception_export_rebuilds_its_database(tmp_path, capsys, monkeypatch):
    """docs/results/perception_rows.csv.gz (10,800 replays) imports with --preset perception on
    the committed physics logs it was made on (docs/results/logs/)."""
    import pathlib

    from lmkf_gym.experiments import cli
    monkeypatch.chdir(pathlib.Path(__file__).resolve().parents[2])
    assert cli.main(["results", "import", "--csv", "docs/results/perception_rows.csv.gz", "--db",
                     str(tmp_path / "p.db"), "--log-dir", "docs/results/logs", "--preset", "perception"]) == 0
    assert "10800 rows imported, 0 already present, 0 of other configurations left out" in capsys.readouterr().out


def test_the_committed_study_export_rebuilds_its_whole_database(tmp_path, capsys, monkeypatch):
    """docs/results/sweep_rows.csv.gz (figs. 3-7, compass bias: 28,000 replays; nav: 3,600
    episodes) imports whole on the committed logs it was made on (docs/results/study_logs/)."""
    import pathlib

    from lmkf_gym.experiments import cli
    monkeypatch.chdir(pathlib.Path(__file__).resolve().parents[2])
    # the defaults: --csv docs/results/sweep_rows.csv.gz --log-dir docs/results/study_logs
    assert cli.main(["results", "import", "--db", str(tmp_path / "s.db")]) == 0
    assert "31600 rows imported, 0 already present, 0 of other configurations left out" in capsys.readouterr().out
    # and its export is the committed file again, byte for byte
    import gzip
    assert cli.main(["results", "export", "--db", str(tmp_path / "s.db"), "--out", str(tmp_path / "re.csv")]) == 0
    assert (tmp_path / "re.csv").read_bytes() == gzip.open("docs/results/sweep_rows.csv.gz").read()


def _export_digests(name):
    import gzip
    import pathlib
    path = pathlib.Path(__file__).resolve().parents[2] / "docs/results" / name
    with gzip.open(path, "rt") as f:
        return {(r["scenario"], float(r["speed_mps"])): r["log_digest"] for r in csv.DictReader(f)
                if r["log_source"] == "mujoco"}


@pytest.mark.slow
@pytest.mark.parametrize("scenario,speed", [("closed_loop", 1.0), ("closed_loop", 3.0), ("open_loop", 1.0),
                                            ("open_loop", 3.0)])
def test_a_log_recorded_now_has_the_digest_the_perception_and_smoother_exports_name(scenario, speed):
    """The physics log of each path and speed of the perception / smoother studies, recorded
    again here, is bit for bit the one their exports were made on (on any x86-64 CPU: the
    bearings use the C library's atan2, not numpy's AVX-512 kernel, envs/sensors.py)."""
    from lmkf_gym.experiments.sweeps import log_cache as logs
    digest = logs.log_digest(logs.record(logs.LogKey("mujoco", scenario, speed)))
    assert digest == _export_digests("perception_rows.csv.gz")[(scenario, speed)]
    assert digest == _export_digests("smoother_rows.csv.gz")[(scenario, speed)]


def test_report_and_export_refuse_a_database_of_synthetic_rows(tmp_path, capsys):
    """A two-replay sweep of the synthetic stand-in task (invented metrics) yields no RESULTS.md
    that calls its rows finished replays, and no export: both commands stop, naming why."""
    db = tmp_path / "syn.db"
    assert run_sweep(["--preset", "fig3", "--runs", "1", "--estimators", "lmkf", "--log-source", "tiny",
                      "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"), "--no-progress",
                      "--no-figures", "--workers", "1", "--db", str(db)], task="synthetic") == 0
    out = tmp_path / "RESULTS.md"
    with pytest.raises(SystemExit) as exit_:
        cli.main(["results", "report", "--db", str(db), "--out", str(out), "--figures", str(tmp_path / "f"),
                  "--csv", str(tmp_path / "rows.csv.gz")])
    assert exit_.value.code == 2 and "holds the test suite's synthetic rows" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "rows.csv.gz").exists()
    for fmt in ("csv", "markdown"):
        with pytest.raises(SystemExit) as exit_:
            cli.main(["results", "export", "--db", str(db), "--format", fmt])
        captured = capsys.readouterr()
        assert exit_.value.code == 2
        assert "synthetic rows" in captured.err and captured.out == ""
