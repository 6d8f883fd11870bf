"""The SQLite results store: unique rows, atomic batches, curves, unusable paths."""

import sqlite3

import numpy as np
import pytest

from lmkf_gym.experiments.sweeps.store import StoreError, open_store

CONFIG = dict(scenario="tiny", speed_mps=2.0, wheelbase_m=1.0, log_source="tiny", log_digest="d",
              n_steps=10, sigma_v_mps=0.1, sigma_G_deg=1.0, sigma_theta_deg=1.0, sigma_r_m=0.1,
              sigma_phi_deg=1.0, compass_bias_deg=0.0, hard_iron_x=0.0, hard_iron_y=0.0, p_miss=0.0,
              clutter_per_epoch=0.0)


def _row(seed, est="lmkf", rmse=1.0, status="ok", **kw):
    return dict(config_hash="h1", estimator=est, seed=seed, status=status, error=None if status == "ok" else "E",
                runtime_s=0.1, metrics=dict(rmse_position_m=rmse, nees_mean=2.0), **kw)


@pytest.fixture
def store(tmp_path):
    s = open_store(tmp_path / "r.db")
    s.add_configs({"h1": CONFIG})
    yield s
    s.close()


def test_a_row_is_stored_once_and_a_rerun_does_not_overwrite_it(store):
    assert store.add_rows([_row(0, rmse=1.0), _row(1)]) == 2
    assert store.add_rows([_row(0, rmse=99.0), _row(2)]) == 1
    rows = store.rows()
    assert [(r["seed"], r["rmse_position_m"]) for r in rows] == [(0, 1.0), (1, 1.0), (2, 1.0)]
    assert store.finished_keys() == {("h1", "lmkf", 0), ("h1", "lmkf", 1), ("h1", "lmkf", 2)}


def test_the_database_rejects_a_duplicate_key_even_outside_the_store(store):
    store.add_rows([_row(0)])
    conn = sqlite3.connect(store.path)
    with pytest.raises(sqlite3.IntegrityError):
        conn.execute("INSERT INTO runs (config_hash, estimator, seed, status, runtime_s, metrics_json, "
                     "code_version, estimator_version, host, finished_at) "
                     "VALUES ('h1', 'lmkf', 0, 'ok', 0, '{}', 'x', 'x', 'x', 0)")
    conn.close()


def test_a_batch_that_fails_midway_leaves_no_row_of_it(store):
    bad = dict(_row(5), status="unknown-status")  # violates the CHECK constraint
    with pytest.raises(sqlite3.IntegrityError):
        store.add_rows([_row(3), _row(4), bad])
    assert store.finished_keys() == set()


def test_curves_round_trip_as_float32_and_count_as_finished(store):
    curve = np.linspace(0, 1, 7)
    store.add_rows([_row(0, curve=curve, curve_dt_s=0.1), _row(1)])
    got = store.curves("h1")
    np.testing.assert_allclose(got["lmkf"][0], curve.astype(np.float32))
    assert store.curve_dt("h1") == pytest.approx(0.1)
    assert store.finished_keys(with_curves=True) == {("h1", "lmkf", 0)}


def test_nees_curves_round_trip_keep_nan_and_are_deleted_with_their_row(store):
    nees = np.array([np.nan, 1.5, 2.5, 0.25])
    store.add_rows([_row(0, nees_curve=nees), _row(1)])
    got = store.nees_curves("h1", "lmkf")
    assert set(got) == {0}
    np.testing.assert_array_equal(got[0], nees.astype(np.float32))
    assert store.finished_keys(with_nees_curves=True) == {("h1", "lmkf", 0)}
    store.delete_keys([("h1", "lmkf", 0)])
    assert store.nees_curves("h1", "lmkf") == {}


def test_failed_rows_are_kept_with_their_error_and_can_be_deleted_for_a_retry(store):
    store.add_rows([_row(0, status="failed"), _row(1)])
    assert store.count() == {"failed": 1, "ok": 1}
    assert store.failed_keys() == {("h1", "lmkf", 0)}
    assert store.rows("r.status='failed'")[0]["error"] == "E"
    assert store.delete_failed(["h1"]) == 1
    assert store.count() == {"ok": 1}


def test_a_database_under_a_regular_file_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(StoreError, match="cannot create the directory"):
        open_store(blocker / "r.db")


def test_a_file_that_is_not_sqlite_is_a_clear_error(tmp_path):
    p = tmp_path / "junk.db"
    p.write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError, match="junk.db is not an SQLite results database"):
        open_store(p)
    with pytest.raises(StoreError, match="junk.db is not an SQLite results database"):
        open_store(p, readonly=True)


def test_the_store_uses_a_write_ahead_log(store):
    assert store.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_max_position_error_is_read_under_its_new_name_from_old_and_new_rows(store, tmp_path):
    """Rows written before the rename carry ``mae_position_m``; both come back as
    ``max_position_error_m`` (the schema keeps its columns, so old databases stay readable)."""
    old = dict(_row(0), metrics=dict(rmse_position_m=1.0, mae_position_m=2.5, max_error_m=2.5))
    new = dict(_row(1), metrics=dict(rmse_position_m=1.0, max_position_error_m=3.5))
    store.add_rows([old, new])
    rows = {r["seed"]: r for r in store.rows()}
    assert rows[0]["max_position_error_m"] == 2.5 and rows[1]["max_position_error_m"] == 3.5
    assert "mae_position_m" not in rows[0] and "mae_position_m" not in rows[1]
    from lmkf_gym.experiments.analysis.dataset import load
    ds = load(store.path)
    assert sorted(r["max_position_error_m"] for r in ds.rows) == [2.5, 3.5]
    assert all("mae_position_m" not in r for r in ds.rows)


# -- stale rows (sweep --rerun-stale): kept until their rerun replaces them ----------------------
def _stored(store, seed):
    (r,) = store.rows("r.seed=?", (seed,))
    return r["status"], r["rmse_position_m"], r["estimator_version"]


def test_a_stale_row_is_replaced_with_its_curves_only_when_asked(store):
    store.add_rows([_row(0, rmse=1.0, estimator_version="old", curve=np.ones(3), curve_dt_s=0.1,
                         nees_curve=np.ones(4))])
    new = _row(0, rmse=2.0, estimator_version="new", curve=np.full(5, 2.0), curve_dt_s=0.1,
               nees_curve=np.full(6, 3.0))
    assert store.add_rows([new]) == 0                       # a plain sweep keeps the stale row
    assert _stored(store, 0) == ("ok", 1.0, "old")
    assert store.add_rows([new], replace_stale=True) == 1
    assert _stored(store, 0) == ("ok", 2.0, "new")
    np.testing.assert_array_equal(store.curves("h1")["lmkf"][0], np.full(5, 2.0, np.float32))
    np.testing.assert_array_equal(store.nees_curves("h1", "lmkf")[0], np.full(6, 3.0, np.float32))
    # a second row of the current version is still ignored (a curve-only replay keeps the row)
    assert store.add_rows([dict(new, metrics=dict(rmse_position_m=9.0))], replace_stale=True) == 0
    assert _stored(store, 0) == ("ok", 2.0, "new")


def test_a_failed_rerun_keeps_the_old_ok_row_but_replaces_an_old_failed_one(store):
    store.add_rows([_row(0, estimator_version="old"), _row(1, status="failed", estimator_version="old")])
    store.claim([("h1", "lmkf", 0), ("h1", "lmkf", 1)], "me", 600, versions={"lmkf": "new"})
    fails = [_row(s, rmse=3.0, status="failed", estimator_version="new") for s in (0, 1)]
    assert store.add_rows(fails, replace_stale=True) == 1
    assert _stored(store, 0) == ("ok", 1.0, "old")          # kept, still stale
    assert _stored(store, 1) == ("failed", 3.0, "new")
    assert store.claimed_by_others("other") == set()        # both claims released
    assert store.stale_keys(["h1"], {"lmkf": "new"}) == {("h1", "lmkf", 0)}


def test_a_batch_replacing_stale_rows_that_fails_midway_keeps_the_old_rows(store):
    store.add_rows([_row(0, rmse=1.0, estimator_version="old", curve=np.ones(3), curve_dt_s=0.1)])
    bad = dict(_row(5), status="unknown-status")
    with pytest.raises(sqlite3.IntegrityError):
        store.add_rows([_row(0, rmse=2.0, estimator_version="new"), bad], replace_stale=True)
    assert _stored(store, 0) == ("ok", 1.0, "old") and set(store.curves("h1")["lmkf"]) == {0}


def test_a_stale_key_is_claimable_with_versions_and_still_claimed_once(store):
    store.add_rows([_row(0, estimator_version="old"), _row(1, estimator_version="new", curve=np.ones(2),
                                                           curve_dt_s=0.1)])
    keys = [("h1", "lmkf", 0), ("h1", "lmkf", 1)]
    assert store.claim(keys, "a", 600) == []                             # stored, whatever the version
    need = {k: ("runs", "curves") for k in keys}
    assert store.claim(keys, "a", 600, need=need, versions={"lmkf": "new"}) == [("h1", "lmkf", 0)]
    assert store.claim(keys, "b", 600, need=need, versions={"lmkf": "new"}) == []   # a's claim holds
    assert store.claim(keys, "a", 600, versions={"ekf": "x"}) == []   # versions of other estimators only
    assert store.claim(keys, "a", 600, versions={"lmkf": "new"}) == [("h1", "lmkf", 0)]   # a renews its own
