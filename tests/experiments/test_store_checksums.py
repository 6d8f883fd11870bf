"""Row checksums in the results store (issue 22 sec. 3): bytes changed inside row payloads pass
SQLite's own checks (quick_check, integrity_check) but not the checksum; every read that feeds a
report, figure or export refuses them naming the rows, ``results check`` lists them, and the
salvage leaves only them out. Databases written before the checksums read as "unverified"."""

from __future__ import annotations

import sqlite3
import struct

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.sweeps.store import ChecksumError, check_store, open_store, salvage_store
from test_store import CONFIG, _row


def _cli(*argv):
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        return exc.code


def _curve(i):
    return np.arange(50, dtype="<f4") + 1000.0 * i     # bytes unique to row i


def _fill(db, n=40):
    with open_store(db) as s:
        s.add_configs({"h1": CONFIG})
        s.add_rows([_row(i, rmse=1.0 + i / 1000, curve=_curve(i), curve_dt_s=0.1, nees_curve=_curve(i))
                    for i in range(n)])


def _patch(db, old: bytes, new: bytes, count: int = 1) -> None:
    data = open(db, "rb").read()
    assert data.count(old) == count, data.count(old)
    open(db, "wb").write(data.replace(old, new))


def _sqlite_says_ok(db) -> bool:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return [r[0] for r in conn.execute("PRAGMA integrity_check")] == ["ok"]
    finally:
        conn.close()


@pytest.fixture
def changed(tmp_path):
    """40 rows with curves; then the curve of seed 3 and the stored RMSE of seed 7 changed in the
    file (the same number of bytes: SQLite's page structure stays valid)."""
    db = tmp_path / "r.db"
    _fill(db)
    _patch(db, _curve(3)[10:14].tobytes(), np.full(4, 7.5, "<f4").tobytes(), count=2)   # curve + NEES curve
    _patch(db, struct.pack(">d", 1.007), struct.pack(">d", 0.25))
    assert _sqlite_says_ok(db)
    return db


def test_changed_payload_bytes_are_refused_by_every_read_naming_the_rows(changed):
    with open_store(changed, readonly=True) as s:        # opens: quick_check passes
        with pytest.raises(ChecksumError, match=r"1 of 40 runs row\(s\) fail their checksum.*\('h1', 'lmkf', 7\)"):
            s.rows()
        with pytest.raises(ChecksumError, match=r"curves row\(s\) fail.*\('h1', 'lmkf', 3\)"):
            s.curves("h1")
        with pytest.raises(ChecksumError, match=r"nees_curves row\(s\) fail.*\('h1', 'lmkf', 3\)"):
            s.nees_curves("h1", "lmkf")
        assert len(s.configs()) == 1                       # the rest reads as before


def test_results_check_names_the_rows_and_the_salvage_leaves_only_them_out(changed, tmp_path, capsys):
    assert _cli("results", "check", "--db", str(changed)) == 1
    out = capsys.readouterr().out
    assert "runs checksums: 39 verified, 1 FAIL" in out and "checksum fails: runs ('h1', 'lmkf', 7)" in out
    assert "checksum fails: curves ('h1', 'lmkf', 3)" in out
    new = tmp_path / "salvaged.db"
    copied = salvage_store(changed, new)
    # the run of seed 7 and its curves, and the curves of seed 3; nothing else
    assert (copied["runs"], copied["curves"], copied["nees_curves"]) == (39, 38, 38)
    assert _cli("results", "check", "--db", str(new)) == 0
    with open_store(new, readonly=True) as s:
        assert sorted(r["seed"] for r in s.rows()) == [i for i in range(40) if i != 7]
        assert sorted(s.curves("h1")["lmkf"]) == [i for i in range(40) if i not in (3, 7)]


def test_a_database_written_before_the_checksums_reads_as_unverified(tmp_path, capsys):
    db = tmp_path / "old.db"
    _fill(db, n=5)
    conn = sqlite3.connect(db)
    for table in ("configs", "runs", "curves", "nees_curves", "sweeps"):   # the schema before the checksums
        conn.execute(f"ALTER TABLE {table} DROP COLUMN checksum")
    conn.commit()
    conn.close()
    with open_store(db, readonly=True) as s:
        assert len(s.rows()) == 5 and len(s.curves("h1")["lmkf"]) == 5
    assert _cli("results", "check", "--db", str(db)) == 0
    assert "runs checksums: 0 verified, 5 unverified (written before row checksums)" in capsys.readouterr().out
    with open_store(db) as s:                      # opened for writing: the column is added
        s.add_rows([_row(9, curve=_curve(9), curve_dt_s=0.1)])
    rep = check_store(db)["checksums"]
    assert (rep["runs"]["verified"], rep["runs"]["unverified"]) == (1, 5)
    assert (rep["curves"]["verified"], rep["curves"]["unverified"]) == (1, 5)


def test_the_rows_a_report_reads_carry_no_checksum_column(tmp_path):
    db = tmp_path / "r.db"
    _fill(db, n=2)
    with open_store(db, readonly=True) as s:
        assert all("checksum" not in r for r in s.rows() + s.configs())


def test_a_changed_sweep_record_is_refused_by_the_report_s_read(tmp_path):
    db = tmp_path / "r.db"
    _fill(db, n=2)
    rec = dict(started_at=1.0, finished_at=2.0, preset="fig4", argv="sweep --preset fig4", workers="1",
               n_planned=2, n_skipped=0, n_ok=2, n_failed=0, interrupted=0, wall_s=1.0, replay_s=0.5,
               log_s=0.0, code_version="abc")
    with open_store(db) as s:
        s.add_sweep(**rec)
        assert s.sweeps()[0]["replay_s"] == 0.5 and "checksum" not in s.sweeps()[0]
    _patch(db, b"sweep --preset fig4", b"sweep --preset fig7")
    with open_store(db, readonly=True) as s, pytest.raises(ChecksumError, match=r"sweeps row\(s\) fail.*\(1.0, 'fig4'\)"):
        s.sweeps()
