"""Where the results database lies (issue 22 sec. 3): a healthy WAL database in a read-only
directory opens for reading (it is not "damaged") and refuses writing as "not writable"; a full
disk stops a sweep with one line, keeping the rows committed before. The read-only directory
is a read-only bind mount and the full disk a small tmpfs (both need root; skipped without)."""

from __future__ import annotations

import contextlib
import subprocess

import numpy as np
import pytest

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.sweeps.store import StoreError, open_store
from sweep_helpers import run_sweep
from test_store import CONFIG, _row


def _cli(*argv):
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        return exc.code


def _mount(*args):
    out = subprocess.run(["mount", *args], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip(f"mount {' '.join(args)} is not permitted here: {out.stderr.strip()}")


@contextlib.contextmanager
def _mounted(target, *args):
    target.mkdir(exist_ok=True)
    _mount(*args, str(target))
    try:
        yield target
    finally:
        subprocess.run(["umount", "-l", str(target)], check=False)


def test_a_wal_database_in_a_read_only_directory_is_read_and_not_called_damaged(tmp_path, capsys):
    src = tmp_path / "rw"
    src.mkdir()
    with open_store(src / "r.db") as s:          # WAL mode; its -wal and -shm go when it closes
        s.add_configs({"h1": CONFIG})
        s.add_rows([_row(i) for i in range(3)])
    assert s.conn is not None
    ro = tmp_path / "ro"
    ro.mkdir()
    _mount("--bind", str(src), str(ro))
    try:
        _mount("-o", "remount,bind,ro", str(ro))
        with open_store(ro / "r.db", readonly=True) as s:
            assert len(s.rows()) == 3
        assert _cli("results", "check", "--db", str(ro / "r.db")) == 0
        assert "quick_check ok" in capsys.readouterr().out
        with pytest.raises(StoreError, match=r"is not writable \(read-only directory"):
            open_store(ro / "r.db")
    finally:
        subprocess.run(["umount", "-l", str(ro)], check=False)


def test_a_full_disk_stops_a_sweep_with_one_line_and_keeps_the_rows(tmp_path, capsys):
    argv = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "200", "--workers", "1",
            "--log-source", "tiny", "--no-progress", "--no-figures", "--log-dir", str(tmp_path / "logs"),
            "--out", str(tmp_path / "o")]
    with _mounted(tmp_path / "small", "-t", "tmpfs", "-o", "size=600k", "tmpfs") as small:
        db = small / "r.db"
        code = run_sweep([*argv, "--db", str(db)], task="synthetic")
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2
        assert len(err) == 1 and "the disk is full" in err[0] and "Traceback" not in err[0], err
        with open_store(db, readonly=True) as s:
            rows = s.rows()
            kept = len(rows)
            assert 0 < kept < 2 * 2 * 200
            assert len({(r["config_hash"], r["estimator"], r["seed"]) for r in rows}) == kept
            assert all(len(c) for c in s.curves(rows[0]["config_hash"]).values())
    print(f"a full 600 KiB disk: {kept} rows kept")
