"""A sweep killed (SIGKILL) or interrupted (Ctrl-C) keeps every finished row, leaves no partial
or duplicate one, and the next run resumes to the same rows as an uninterrupted run."""

import os
import signal
import sqlite3
import subprocess
import time

import pytest

from sweep_helpers import helper_cmd
from test_sweep import result_rows

ARGS = ["--preset", "fig4", "--estimators", "lmkf,ekf", "--runs", "4", "--workers", "2",
        "--log-source", "tiny", "--no-progress", "--no-figures"]
N_TASKS = 15 * 2 * 4


def sweep_cmd(tmp_path, db, sleep):
    return helper_cmd(*ARGS, "--task", f"synthetic:sleep={sleep}", "--db", str(tmp_path / db),
                      "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "out"))


def n_rows(db):
    if not db.exists():
        return 0
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        return conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:  # tables not created yet
        return 0
    finally:
        conn.close()


def start_and_wait_for_rows(tmp_path, db, min_rows, timeout_s=120):
    proc = subprocess.Popen(sweep_cmd(tmp_path, db, 0.1), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t0 = time.monotonic()
    while n_rows(tmp_path / db) < min_rows:
        if proc.poll() is not None or time.monotonic() - t0 > timeout_s:
            proc.kill()
            pytest.fail(f"sweep ended or stalled before {min_rows} rows:\n{proc.communicate()[0]}")
        time.sleep(0.05)
    return proc


def check_integrity(db):
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    total, distinct = conn.execute(
        "SELECT COUNT(*), COUNT(DISTINCT config_hash || '/' || estimator || '/' || seed) FROM runs").fetchone()
    assert total == distinct
    incomplete = conn.execute("SELECT COUNT(*) FROM runs WHERE status='ok' AND (rmse_position_m IS NULL "
                              "OR metrics_json IS NULL OR runtime_s IS NULL)").fetchone()[0]
    assert incomplete == 0
    stamps = dict(((h, e, s), t) for h, e, s, t in
                  conn.execute("SELECT config_hash, estimator, seed, finished_at FROM runs"))
    conn.close()
    return total, stamps


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Rows of the same sweep run without interruption."""
    tmp = tmp_path_factory.mktemp("ref")
    out = subprocess.run(sweep_cmd(tmp, "ref.db", 0.0), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = result_rows(tmp / "ref.db")
    assert len(rows) == N_TASKS
    return rows


def test_sigkill_mid_sweep_keeps_finished_rows_and_the_rerun_completes_them(tmp_path, reference):
    db = tmp_path / "k.db"
    proc = start_and_wait_for_rows(tmp_path, "k.db", 10)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
    proc.wait(timeout=30)
    proc.stdout.close()
    kept, stamps = check_integrity(db)
    assert 10 <= kept < N_TASKS
    out = subprocess.run(sweep_cmd(tmp_path, "k.db", 0.0), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"{N_TASKS} planned, {kept} already in the database, {N_TASKS - kept} ran ok" in out.stdout
    total, stamps_after = check_integrity(db)
    assert total == N_TASKS
    assert all(stamps_after[k] == t for k, t in stamps.items())  # finished rows untouched
    assert result_rows(db) == reference


def test_ctrl_c_stops_cleanly_and_the_next_run_resumes(tmp_path, reference):
    db = tmp_path / "c.db"
    proc = start_and_wait_for_rows(tmp_path, "c.db", 10)
    proc.send_signal(signal.SIGINT)  # the parent only, as a terminal's Ctrl-C reaches it first
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "interrupted; rerun the same command to resume" in out
    kept, _ = check_integrity(db)
    assert kept < N_TASKS
    rerun = subprocess.run(sweep_cmd(tmp_path, "c.db", 0.0), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert result_rows(db) == reference


def test_sigterm_stops_cleanly_like_ctrl_c(tmp_path, reference):
    proc = start_and_wait_for_rows(tmp_path, "t.db", 10)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    kept, _ = check_integrity(tmp_path / "t.db")
    assert kept < N_TASKS


def _alive(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return "\nState:\tZ" not in f.read()
    except FileNotFoundError:
        return False


def test_workers_exit_when_the_sweep_process_is_killed(tmp_path):
    proc = start_and_wait_for_rows(tmp_path, "w.db", 5)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    workers = [int(p) for p in children]
    assert workers, "the sweep has no worker processes"
    proc.kill()  # the sweep only, not its workers
    proc.wait(timeout=30)
    proc.stdout.close()
    t0 = time.monotonic()
    while any(_alive(p) for p in workers) and time.monotonic() - t0 < 15:
        time.sleep(0.2)
    left = [p for p in workers if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"orphan workers {left} kept running"


def _snapshot(db):
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    conn.row_factory = sqlite3.Row
    try:
        return {(r["config_hash"], r["estimator"], r["seed"]): dict(r) for r in conn.execute("SELECT * FROM runs")}
    finally:
        conn.close()


def test_an_interrupted_rerun_stale_sweep_keeps_every_stale_row_until_its_rerun_replaces_it(tmp_path, reference):
    db = tmp_path / "s.db"
    out = subprocess.run(sweep_cmd(tmp_path, "s.db", 0.0), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("UPDATE runs SET estimator_version='old'")   # every row now comes from "older code"
    conn.close()
    old = _snapshot(db)
    assert len(old) == N_TASKS
    proc = subprocess.Popen(sweep_cmd(tmp_path, "s.db", 0.1) + ["--rerun-stale"], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t0 = time.monotonic()
    while sum(r["estimator_version"] != "old" for r in _snapshot(db).values()) < 10:
        if proc.poll() is not None or time.monotonic() - t0 > 120:
            proc.kill()
            pytest.fail(f"sweep ended or stalled before 10 reruns:\n{proc.communicate()[0]}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    assert f"rerunning {N_TASKS} rows of older estimator code" in text and "deleted" not in text
    total, _ = check_integrity(db)
    assert total == N_TASKS                                    # no row lost
    now = _snapshot(db)
    rerun = {k for k, r in now.items() if r["estimator_version"] != "old"}
    assert 10 <= len(rerun) < N_TASKS
    for k, r in now.items():
        if k in rerun:
            assert r["status"] == "ok" and r["finished_at"] > old[k]["finished_at"]
        else:
            assert r == old[k]                                 # not rerun yet: unchanged
    versions = {now[k]["estimator"]: now[k]["estimator_version"] for k in rerun}
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM claims").fetchone()[0] == 0   # released on the stop
    conn.close()
    # a second --rerun-stale finishes the rest, to the rows of an uninterrupted sweep
    again = subprocess.run(sweep_cmd(tmp_path, "s.db", 0.0) + ["--rerun-stale"], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert (f"rerunning {N_TASKS - len(rerun)} rows" in again.stdout
            and f"{len(rerun)} already in the database, {N_TASKS - len(rerun)} ran ok" in again.stdout)
    final = _snapshot(db)
    assert all(r["estimator_version"] == versions.get(r["estimator"], r["estimator_version"]) != "old"
               for r in final.values())
    assert all(final[k] == now[k] for k in rerun)              # the first sweep's reruns kept
    assert result_rows(db) == reference
