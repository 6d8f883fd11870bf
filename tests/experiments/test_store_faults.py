"""Store faults (issue 12 sec. 2 and 4): damaged pages are noticed before anything is read or
written, read commands open the file read-only, two sweeps on one database share the work, and
a claim left by a killed sweep does not block the rerun. (SIGKILL mid-sweep: test_sweep_interrupt.)"""

from __future__ import annotations

import hashlib
import os
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.sweeps.store import DamagedStoreError, StoreError, open_store
from sweep_helpers import helper_cmd, run_sweep
from test_store import CONFIG, _row

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PAGE = 4096


def _cli(*argv):
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        return exc.code


def _digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture
def filled(tmp_path):
    """A database of 200 rows (with curves) spread over ~30 pages."""
    db = tmp_path / "r.db"
    with open_store(db) as s:
        s.add_configs({"h1": CONFIG})
        s.add_rows([_row(i, est=e, curve=np.linspace(0, 1, 50), curve_dt_s=0.1)
                    for i in range(100) for e in ("lmkf", "ekf")])
    return db


def _leaf_pages(db):
    """{table: [(page number, cells), ...]} of the table b-tree leaves (SQLite's dbstat)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    out = {}
    for name, page, cells in conn.execute("SELECT name, pageno, ncell FROM dbstat WHERE pagetype='leaf' "
                                          "ORDER BY pageno"):
        out.setdefault(name, []).append((page, cells))
    conn.close()
    return out


def _damage(db):
    """Three 1 KiB blocks of garbage over the headers of two leaves of ``runs`` and one of
    ``curves``; returns the number of runs rows on the damaged pages."""
    leaves = _leaf_pages(db)
    targets = leaves["runs"][1:3] + leaves["curves"][1:2]
    rng = np.random.default_rng(1)
    with open(db, "r+b") as f:
        for page, _ in targets:
            f.seek((page - 1) * PAGE)
            f.write(rng.bytes(1024))
    return sum(cells for _, cells in targets[:2])


def test_a_damaged_database_is_refused_on_open_naming_the_file_and_the_way_out(filled):
    _damage(filled)
    before = _digest(filled)
    for readonly in (False, True):
        with pytest.raises(DamagedStoreError, match=rf"{filled} is damaged .*results check --db {filled}"):
            open_store(filled, readonly=readonly)
    assert _digest(filled) == before          # nothing written into the damaged file


def test_sweep_export_and_report_stop_on_a_damaged_database(filled, tmp_path, capsys):
    _damage(filled)
    before = _digest(filled)
    code = run_sweep(["--preset", "fig3", "--runs", "1", "--estimators", "lmkf", "--log-source", "tiny",
                      "--db", str(filled), "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"),
                      "--no-progress", "--no-figures"])
    assert code == 2 and "is damaged" in capsys.readouterr().err
    for action in (["export", "--format", "csv"], ["report", "--out", str(tmp_path / "R.md")]):
        assert _cli("results", *action, "--db", str(filled)) == 2
        err = capsys.readouterr().err
        assert "is damaged" in err and "Traceback" not in err and "results check" in err
    assert _digest(filled) == before


def test_garbage_at_random_offsets_is_caught_by_the_check_in_most_cases(filled, tmp_path):
    """SQLite keeps no page checksums: garbage that lands only in row payloads (not in a page
    header, cell pointer or record header) is not detectable. Measured: how often it is."""
    data = filled.read_bytes()
    rng = np.random.default_rng(7)
    caught, trials = 0, 50
    for i in range(trials):
        p = tmp_path / f"d{i}.db"
        buf = bytearray(data)
        for _ in range(3):
            off = int(rng.integers(PAGE, len(buf) - 1024))
            buf[off:off + 1024] = rng.bytes(1024)
        p.write_bytes(bytes(buf))
        try:
            open_store(p, readonly=True).close()
        except DamagedStoreError:
            caught += 1
    print(f"quick_check caught {caught} of {trials} databases with three 1 KiB blocks of garbage")
    assert caught >= 45


def test_results_check_lists_what_is_readable_and_salvage_keeps_it(filled, tmp_path, capsys):
    assert _cli("results", "check", "--db", str(filled)) == 0
    assert "quick_check ok" in capsys.readouterr().out
    n_hit = _damage(filled)
    new = tmp_path / "saved.db"
    assert _cli("results", "check", "--db", str(filled), "--salvage", str(new)) == 1
    out = capsys.readouterr().out
    assert "DAMAGED" in out and "runs:" in out and f"salvaged into {new}" in out
    with open_store(new, readonly=True) as s:          # a sound database again
        kept = s.finished_keys()
    assert len(kept) == 200 - n_hit                     # exactly the rows of the damaged pages are lost
    assert all(e in ("lmkf", "ekf") and 0 <= seed < 100 for _, e, seed in kept)


def test_a_file_that_is_not_a_database_is_named_on_read(tmp_path, capsys):
    junk = tmp_path / "notes.txt"
    junk.write_text("hello " * 1000)
    assert _cli("results", "export", "--db", str(junk)) == 2
    err = capsys.readouterr().err
    assert "notes.txt is not an SQLite results database" in err and "cannot write" not in err


def test_read_commands_open_the_database_read_only(filled, tmp_path, capsys):
    before = _digest(filled)
    assert _cli("results", "export", "--db", str(filled), "--format", "csv") == 0
    assert "lmkf" in capsys.readouterr().out
    assert _digest(filled) == before
    wal = tmp_path / "r.db-wal"        # SQLite's reader may create the WAL index files, never content
    assert not wal.exists() or wal.stat().st_size == 0
    with open_store(filled, readonly=True) as s:
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            s.conn.execute("DELETE FROM runs")
    if os.geteuid() == 0:
        return  # root writes through file permissions: the chmod part below would prove nothing
    os.chmod(filled, 0o444)
    os.chmod(tmp_path, 0o555)
    try:
        assert _cli("results", "export", "--db", str(filled), "--format", "csv") == 0
    finally:
        os.chmod(tmp_path, 0o755)
        os.chmod(filled, 0o644)


def test_synthetic_rows_never_go_into_a_database_of_real_rows(filled, tmp_path, capsys):
    argv = ["--preset", "fig3", "--runs", "1", "--estimators", "lmkf", "--log-source", "tiny",
            "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"), "--no-progress", "--no-figures"]
    assert run_sweep([*argv, "--db", str(filled)], task="synthetic") == 2      # real rows: refused
    assert "holds real rows; synthetic rows may not be written" in capsys.readouterr().err
    own = tmp_path / "synthetic.db"
    assert run_sweep([*argv, "--db", str(own)], task="synthetic") == 0          # its own database
    assert _cli("sweep", *argv, "--db", str(own)) == 2                          # and real ones stay out
    assert "holds synthetic rows" in capsys.readouterr().err


def test_the_cli_has_no_task_option():
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["sweep", "--preset", "fig3", "--task", "synthetic"])


def test_a_live_claim_is_respected_and_an_expired_one_is_taken_over(tmp_path, capsys):
    argv = ["--preset", "fig3", "--runs", "2", "--estimators", "lmkf", "--log-source", "tiny",
            "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"), "--no-progress",
            "--no-figures", "--workers", "1", "--db", str(tmp_path / "c.db")]
    assert run_sweep([*argv, "--runs", "1"], task="synthetic") == 0      # creates configs
    with open_store(tmp_path / "c.db") as s:
        h = sorted(c["config_hash"] for c in s.configs())
        live = s.claim([(h[0], "lmkf", 1)], "otherhost:1:live", ttl_s=600)
        dead = s.claim([(h[1], "lmkf", 1)], "otherhost:2:gone", ttl_s=0.2)
    assert len(live) == len(dead) == 1
    time.sleep(0.3)
    capsys.readouterr()
    # with its own queue empty the sweep looks at the passed task for one claim lifetime (1 s)
    assert run_sweep(argv, task="synthetic", claim_ttl_s=1.0) == 0
    out = capsys.readouterr().out
    assert "1 ran ok" in out and "1 still claimed by one" in out
    with open_store(tmp_path / "c.db") as s:
        assert (h[1], "lmkf", 1) in s.finished_keys() and (h[0], "lmkf", 1) not in s.finished_keys()
        assert [tuple(r) for r in s.conn.execute("SELECT owner FROM claims")] == [("otherhost:1:live",)]


def _open_at(args):
    path, start = args
    while time.time() < start:
        pass
    try:
        open_store(path).close()
        return "ok"
    except StoreError as exc:
        return str(exc)


def test_processes_that_create_one_database_at_the_same_moment_all_open_it(tmp_path):
    """Switching a new file to WAL needs an exclusive lock and SQLite refuses it at once
    ("database is locked") instead of waiting; the store retries (seen in CI as a flaky
    two-sweep test). Without the retry about one trial in three fails here."""
    import multiprocessing as mp
    results = []
    with mp.get_context("fork").Pool(4) as pool:
        for trial in range(15):
            start = time.time() + 0.2
            results += pool.map(_open_at, [(str(tmp_path / f"s{trial}.db"), start)] * 4)
    assert results == ["ok"] * len(results), [r for r in results if r != "ok"][:3]


@pytest.mark.slow
def test_two_sweeps_on_one_database_share_the_work(tmp_path):
    args = ["--preset", "fig4", "--estimators", "lmkf,ekf", "--runs", "4", "--workers", "1",
            "--log-source", "tiny", "--no-progress", "--no-figures", "--task", "synthetic:sleep=0.05",
            "--db", str(tmp_path / "s.db"), "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o")]
    n_tasks = 15 * 2 * 4
    procs = [subprocess.Popen(helper_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    ran = [int(o.split(" ran ok")[0].rsplit(", ", 1)[1]) for o in outs]
    assert sum(ran) == n_tasks and min(ran) > 0, outs       # every task once, both did some
    print(f"two concurrent sweeps of {n_tasks} tasks ran {ran[0]} and {ran[1]}")
    conn = sqlite3.connect(tmp_path / "s.db")
    total, distinct = conn.execute("SELECT COUNT(*), COUNT(DISTINCT config_hash||estimator||seed) "
                                   "FROM runs").fetchone()
    assert total == distinct == n_tasks
    assert conn.execute("SELECT COUNT(*) FROM claims").fetchone()[0] == 0
    conn.close()


def test_a_claim_of_a_dead_process_on_this_host_is_freed_at_once(tmp_path):
    import socket
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_owner = f"{socket.gethostname()}:{int(gone.stdout)}:x"
    live_owner = f"{socket.gethostname()}:{os.getpid()}:y"      # this test process: alive
    with open_store(tmp_path / "d.db") as s:
        s.add_configs({"h1": CONFIG})
        assert s.claim([("h1", "lmkf", 0)], dead_owner, ttl_s=600) == [("h1", "lmkf", 0)]
        assert s.claim([("h1", "lmkf", 1)], live_owner, ttl_s=600) == [("h1", "lmkf", 1)]
        got = s.claim([("h1", "lmkf", 0), ("h1", "lmkf", 1)], "otherhost:9:z", ttl_s=600)
    assert got == [("h1", "lmkf", 0)]          # the dead owner's claim went, the live one's stays
