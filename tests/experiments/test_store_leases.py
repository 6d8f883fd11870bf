"""Claims are leases (issue 22 sec. 3): a sweep that outlives a killed sweep on the same
database takes over the tasks the dead one had claimed, instead of ending "still claimed"."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import time

import pytest

from sweep_helpers import helper_cmd


def _count(db, q):
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return conn.execute(q).fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def _wait(pred, timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.slow
def test_a_sweep_takes_over_the_tasks_of_a_sweep_killed_with_sigkill(tmp_path):
    db = tmp_path / "s.db"
    args = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "30", "--log-source", "tiny",
            "--no-progress", "--no-figures", "--task", "synthetic:sleep=0.2", "--db", str(db),
            "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o")]
    env = dict(os.environ, LMKF_TEST_CLAIM_TTL_S="6")
    a = subprocess.Popen(helper_cmd(*args, "--workers", "2"), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    b = None
    try:
        assert _wait(lambda: _count(db, "SELECT COUNT(*) FROM runs") >= 2), "sweep A stored no row"
        b = subprocess.Popen(helper_cmd(*args, "--workers", "1"), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, env=env)
        # B's first claim: it has passed the window A had claimed ahead of its workers
        assert _wait(lambda: b.poll() is not None
                     or _count(db, f"SELECT COUNT(*) FROM claims WHERE owner LIKE '%:{b.pid}:%'") > 0)
        assert b.poll() is None, b.communicate()[0]
        assert _count(db, f"SELECT COUNT(*) FROM claims WHERE owner LIKE '%:{a.pid}:%'") > 0
        os.killpg(a.pid, signal.SIGKILL)          # A and its workers, mid-sweep
        a.wait(timeout=30)
        out = b.communicate(timeout=300)[0]
    finally:
        for p in (a, b):
            if p is not None and p.poll() is None:
                p.kill()
    assert b.returncode == 0, out
    assert not re.search(r"[1-9]\d* still claimed", out), out     # the summary says "0 still claimed" or nothing
    n_tasks = 2 * 2 * 30      # fig3: 2 cells, 2 estimators, 30 seeds
    assert _count(db, "SELECT COUNT(*) FROM runs") == n_tasks, out
    assert _count(db, "SELECT COUNT(DISTINCT config_hash || estimator || seed) FROM runs") == n_tasks
    assert _count(db, "SELECT COUNT(*) FROM claims") == 0

