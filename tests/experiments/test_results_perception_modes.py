"""`lmkf-gym results` on a database holding several perception modes of the same cells.

An oracle sweep of fig3 + fig4 (synthetic task, tiny logs) is stored alone, and a copy of it beside
an oracle-unknown-ids + clutter sweep of fig4 (``sweep --unknown-association --clutter 1``) and
a lidar-unknown-ids copy of every oracle configuration (inserted through the store, with
different numbers). The paper's report and figures must be those of the oracle rows alone; the
exports must list every mode with its name.
"""

import csv
import io
import json
import shutil

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.analysis import figures, report
from lmkf_gym.experiments.analysis.dataset import Dataset, export_rows, load, perception_mode
from lmkf_gym.experiments.sweeps.store import open_store
from lmkf_gym.experiments.sweeps.tasks import config_hash, with_perception_mode
from test_sweep import run_cli

ESTIMATORS = "lmkf_nosteer,lmkf,ekf,unfs,ickf"


def _oracle_sweeps(tmp, db):
    for preset in ("fig3", "fig4"):
        assert run_cli(tmp, "--preset", preset, "--estimators", ESTIMATORS, "--runs", "3", "--workers", "1",
                       "--task", "synthetic", db=db) == 0


def _add_lidar_copy(db):
    """Every configuration again as lidar with unknown ids, its rows' RMSE x3 and NEES x5 (and a
    count of landmarks among the metrics, as perception rows have)."""
    with open_store(db) as st:
        rows, configs = st.rows(), {c["config_hash"]: json.loads(c["config_json"]) for c in st.configs()}
        new_configs, new_rows = {}, []
        for h, rec in configs.items():
            lidar = with_perception_mode(rec, "lidar", False)
            new_configs[h] = (config_hash(lidar), lidar)
        for r in rows:
            h2 = new_configs[r["config_hash"]][0]
            metrics = json.loads(r["metrics_json"])
            metrics.update(rmse_position_m=3 * r["rmse_position_m"], nees_mean=5 * r["nees_mean"], landmarks=63.0)
            row = dict(config_hash=h2, estimator=r["estimator"], seed=r["seed"], status=r["status"],
                       error=None, runtime_s=r["runtime_s"], metrics=metrics,
                       estimator_version=r["estimator_version"])
            curve = st.curves(r["config_hash"]).get(r["estimator"], {}).get(r["seed"])
            if curve is not None:
                row.update(curve=3 * curve, curve_dt_s=st.curve_dt(r["config_hash"]))
            nees = st.nees_curves(r["config_hash"], r["estimator"]).get(r["seed"])
            if nees is not None:
                row["nees_curve"] = 5 * nees
            new_rows.append(row)
        st.add_configs(dict(new_configs.values()))
        assert st.add_rows(new_rows) == len(rows)


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("modes")
    _oracle_sweeps(tmp, "oracle.db")
    # the same oracle rows (a second sweep would time its runs differently: the report's compute budget)
    shutil.copyfile(tmp / "oracle.db", tmp / "mixed.db")
    _add_lidar_copy(tmp / "mixed.db")
    assert run_cli(tmp, "--preset", "fig4", "--estimators", ESTIMATORS, "--runs", "3", "--workers", "1",
                   "--unknown-association", "--clutter", "1", "--task", "synthetic", db="mixed.db") == 0
    return tmp, tmp / "oracle.db", tmp / "mixed.db"


def test_perception_mode_names_the_source_the_association_and_nonzero_clutter_and_misses():
    assert perception_mode(dict(log_source="mujoco")) == "oracle"
    assert perception_mode(dict(log_source="mujoco", landmarks="oracle", known_association=False)) == \
        "oracle-unknown-ids"
    assert perception_mode(dict(log_source="mujoco/lidar-unknown-ids")) == "lidar-unknown-ids"
    assert perception_mode(dict(log_source="nav/oracle-unknown-ids", clutter_per_epoch=1.0, p_miss=0.1)) == \
        "oracle-unknown-ids+clutter=1+p_miss=0.1"
    assert perception_mode(dict(log_source="tiny", clutter_per_epoch=0.0, p_miss=0.25)) == "oracle+p_miss=0.25"
    # a run's "landmarks" metric (the number of landmarks) is not a landmark source
    assert perception_mode(dict(log_source="mujoco", landmarks=139.0)) == "oracle"
    # the configuration's fields win over the log source's suffix
    assert perception_mode(dict(log_source="mujoco", landmarks="lidar", known_association=False)) == \
        "lidar-unknown-ids"


def test_the_dataset_gives_every_row_its_mode_and_the_paper_mode_is_the_oracle_rows(dbs):
    _, oracle, mixed = dbs
    ds = load(mixed)
    assert ds.modes() == ["oracle", "lidar-unknown-ids", "oracle-unknown-ids+clutter=1"]
    n = len(load(oracle).rows)
    counts = {m: sum(r["perception_mode"] == m for r in ds.rows) for m in ds.modes()}
    assert counts == {"oracle": n, "lidar-unknown-ids": n, "oracle-unknown-ids+clutter=1": 15 * 5 * 3}
    assert len(ds.in_mode().rows) == n and ds.in_mode("lidar-unknown-ids").modes() == ["lidar-unknown-ids"]
    # a nav row of another mode is a nav row: not mixed into replay selections of its path
    base = dict(scenario="closed_loop", speed_mps=1.0, sigma_v_mps=0.1, estimator="lmkf", seed=0, status="ok")
    hand = Dataset([dict(base, log_source="mujoco", rmse_position_m=1.0),
                    dict(base, log_source="nav/lidar-unknown-ids", rmse_position_m=5.0)], 0)
    assert [r["rmse_position_m"] for r in hand.select(scenario="closed_loop")] == [1.0]
    assert [r["rmse_position_m"] for r in hand.select(log_source="nav/lidar-unknown-ids")] == [5.0]


def _paper_part(text):
    """RESULTS.md from the status table to the compute budget's timing table (the header counts
    the runs and the sweep list names the sweeps, both of which differ between the databases)."""
    start = text.index("## Status: what finished")
    return text[start:text.index("Sweep invocations recorded")]


@pytest.mark.slow
def test_the_paper_tables_and_figures_of_a_mixed_database_are_those_of_its_oracle_rows(dbs):
    tmp, oracle, mixed = dbs
    texts = {}
    for name, db in (("oracle", oracle), ("mixed", mixed)):
        out = tmp / name / "RESULTS.md"
        out.parent.mkdir(exist_ok=True)
        report.write_report(load(db), db=db, out=out, figures_dir=tmp / name / "figs")
        texts[name] = out.read_text()
    assert "## Fig. 4: closed loop path" in texts["oracle"] and "| 2 | 3 |" in texts["oracle"]
    # the two databases' statuses differ only where they should: nothing of fig3/fig4 changes
    assert _paper_part(texts["mixed"]) == _paper_part(texts["oracle"])
    header = texts["mixed"].splitlines()[2]
    n = len(load(oracle).rows)   # the lidar copy's, and fig4's 225 with clutter
    assert (f"{n + 225} of the runs are in other perception modes (`lidar-unknown-ids`, "
            "`oracle-unknown-ids+clutter=1`)") in header
    assert "other perception modes" not in texts["oracle"]
    # the figures plot the same points
    for preset in ("fig3", "fig4"):
        data = []
        for db in (oracle, mixed):
            with open_store(db, readonly=True) as st:
                figs = figures.figures_for_preset(preset, st)
            data.append([np.concatenate([ln.get_ydata() for ax in fig.axes for ln in ax.get_lines()])
                         for _, fig in figs])
            for _, fig in figs:
                figures.close(fig)
        assert len(data[0]) == 1 and data[0][0].size > 0
        np.testing.assert_array_equal(data[0][0], data[1][0])


def test_the_exports_list_every_mode_with_its_name(dbs):
    _, oracle, mixed = dbs
    rows = list(csv.DictReader(io.StringIO(export_rows(load(mixed), "csv"))))
    modes = {m: [r for r in rows if r["perception_mode"] == m] for m in {r["perception_mode"] for r in rows}}
    n = len(load(oracle).rows)
    assert {m: len(v) for m, v in modes.items()} == {"oracle": n, "lidar-unknown-ids": n,
                                                     "oracle-unknown-ids+clutter=1": 225}
    assert {r["log_source"] for r in modes["lidar-unknown-ids"]} == {"tiny/lidar-unknown-ids"}
    # the same run in two modes: the lidar copy's RMSE is three times the oracle's
    key = lambda r: (r["scenario"], r["speed_mps"], r["sigma_v_mps"], r["sigma_theta_deg"], r["estimator"],  # noqa: E731
                     r["seed"])
    lidar = {key(r): float(r["rmse_position_m"]) for r in modes["lidar-unknown-ids"]}
    assert all(lidar[key(r)] == pytest.approx(3 * float(r["rmse_position_m"]), rel=1e-5) for r in modes["oracle"])

    md = export_rows(load(mixed), "markdown")
    assert "| hard iron | perception | estimator |" in md
    cell = [ln for ln in md.splitlines() if ln.startswith("| closed_loop | 2 | 0.1 | 3 | 0 | - |") and "| ekf |" in ln]
    assert [ln.split(" | ")[6] for ln in cell] == ["oracle", "lidar-unknown-ids", "oracle-unknown-ids+clutter=1"]
    # one mode: the summary as before the modes existed (no column), the CSV with its mode
    md1 = export_rows(load(oracle), "markdown")
    assert "perception" not in md1 and md1.splitlines()[0].count("|") == 14
    assert {r["perception_mode"] for r in csv.DictReader(io.StringIO(export_rows(load(oracle), "csv")))} == {"oracle"}


def test_the_export_shows_the_mode_column_and_the_command_refuses_synthetic_rows(dbs, capsys):
    _, _, mixed = dbs
    assert "| lidar-unknown-ids | lmkf_nosteer |" in export_rows(load(mixed), "markdown")
    with pytest.raises(SystemExit) as exit_:
        cli.main(["results", "export", "--db", str(mixed), "--format", "markdown"])
    assert exit_.value.code == 2 and "synthetic rows" in capsys.readouterr().err


def test_the_perception_summary_keeps_its_three_modes_and_leaves_other_sweeps_rows_out(tmp_path):
    """`python -m experiments.sweeps.perception_cells` reads the perception preset's cells only: an
    unknown-id sweep with clutter on the same cell is not pooled into its unknown-id mode."""
    import dataclasses

    from lmkf_gym.experiments.sweeps.log_cache import LogKey
    from lmkf_gym.experiments.sweeps.perception_cells import MODE_LABELS, load_rows, summary
    from lmkf_gym.experiments.sweeps.presets import paper_noise
    from lmkf_gym.experiments.sweeps.tasks import config_record

    key = LogKey("mujoco", "closed_loop", 1.0, 1.0)
    modes = [("oracle", True, 0.0), ("oracle", False, 0.0), ("lidar", False, 0.0), ("oracle", False, 1.0)]
    configs, rows = {}, []
    for i, (src, known, clutter) in enumerate(modes):
        noise = dataclasses.replace(paper_noise(5.0), clutter_per_epoch=clutter)
        rec = with_perception_mode(config_record(key, "digest", 100, noise), src, known)
        h = config_hash(rec)
        configs[h] = rec
        rows += [dict(config_hash=h, estimator="ekf", seed=s, status="ok", error=None, runtime_s=0.0,
                      metrics=dict(rmse_position_m=1.0 + i)) for s in range(3)]
    with open_store(tmp_path / "p.db") as st:
        st.add_configs(configs)
        st.add_rows(rows)
    got = load_rows(tmp_path / "p.db")
    assert sorted((r["mode"], r["metrics"]["rmse_position_m"]) for r in got if r["seed"] == 0) == sorted(
        zip(MODE_LABELS.values(), (1.0, 2.0, 3.0)))
    assert {(r["mode"], r["runs"], r["rmse_position_m_mean"]) for r in summary(got)} == {
        ("oracle, known ids", 3, 1.0), ("oracle, unknown ids", 3, 2.0), ("lidar, unknown ids", 3, 3.0)}
