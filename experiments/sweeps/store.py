"""The results store of the Monte-Carlo sweeps: one SQLite file (stdlib ``sqlite3``).

Tables
------
``configs``
    one row per configuration (``config_hash``): the log (scenario, speed, wheelbase, log
    source and the digest of the log's contents) and the noise (every :class:`NoiseConfig`
    field), as columns for queries and as the canonical JSON the hash was taken of.
``runs``
    one row per (``config_hash``, ``estimator``, ``seed``), ``UNIQUE``: status (``ok`` or
    ``failed`` with the error's summary), the metrics of :meth:`lmkf.replay.RunResult.summary`
    as columns (and all of them as JSON), the replay's wall time, the code version and host.
``sweeps``
    one row per sweep invocation: preset, command line, tasks planned/skipped/ok/failed, wall
    time, summed replay time and log-recording (physics) time.
``curves``
    per-step position error ``|p_hat_k - p_k|`` (m) of one run as a float32 BLOB (only for
    presets that plot error over time, fig3); same key as ``runs``.

Durability: WAL journal, one transaction per batch of rows (conflicts on the unique key
ignored), so a rerun skips finished rows, and a process killed at any instant (SIGKILL
included) leaves every committed row intact and no partial or duplicate row (SQLite's
atomic commit). Only the sweep's main process writes; workers return rows to it.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 1

# metric columns of ``runs`` (floats; NULL when the estimator does not report one)
METRICS = ("rmse_position_m", "mae_position_m", "max_error_m", "rmse_landmarks_m", "nees_mean",
           "ms_per_step")

CONFIG_COLUMNS = ("scenario", "speed_mps", "wheelbase_m", "log_source", "log_digest", "n_steps",
                  "sigma_v_mps", "sigma_G_deg", "sigma_theta_deg", "sigma_r_m", "sigma_phi_deg",
                  "compass_bias_deg", "hard_iron_x", "hard_iron_y", "p_miss", "clutter_per_epoch")

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS configs (
    config_hash TEXT PRIMARY KEY,
    scenario TEXT NOT NULL, speed_mps REAL NOT NULL, wheelbase_m REAL NOT NULL,
    log_source TEXT NOT NULL, log_digest TEXT NOT NULL, n_steps INTEGER NOT NULL,
    sigma_v_mps REAL NOT NULL, sigma_G_deg REAL NOT NULL, sigma_theta_deg REAL NOT NULL,
    sigma_r_m REAL NOT NULL, sigma_phi_deg REAL NOT NULL, compass_bias_deg REAL NOT NULL,
    hard_iron_x REAL NOT NULL, hard_iron_y REAL NOT NULL, p_miss REAL NOT NULL,
    clutter_per_epoch REAL NOT NULL,
    config_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    config_hash TEXT NOT NULL REFERENCES configs(config_hash),
    estimator TEXT NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error TEXT,
    {", ".join(f"{m} REAL" for m in METRICS)},
    runtime_s REAL NOT NULL,
    metrics_json TEXT NOT NULL,
    code_version TEXT NOT NULL,
    estimator_version TEXT NOT NULL,
    host TEXT NOT NULL,
    finished_at REAL NOT NULL,
    UNIQUE (config_hash, estimator, seed)
);
CREATE TABLE IF NOT EXISTS curves (
    config_hash TEXT NOT NULL,
    estimator TEXT NOT NULL,
    seed INTEGER NOT NULL,
    dt_s REAL NOT NULL,
    n INTEGER NOT NULL,
    errors BLOB NOT NULL,
    UNIQUE (config_hash, estimator, seed)
);
CREATE TABLE IF NOT EXISTS sweeps (
    started_at REAL NOT NULL, finished_at REAL NOT NULL, preset TEXT NOT NULL, argv TEXT NOT NULL,
    workers TEXT NOT NULL, n_planned INTEGER NOT NULL, n_skipped INTEGER NOT NULL, n_ok INTEGER NOT NULL,
    n_failed INTEGER NOT NULL, interrupted INTEGER NOT NULL, wall_s REAL NOT NULL, replay_s REAL NOT NULL,
    log_s REAL NOT NULL, code_version TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_config ON runs (config_hash, estimator);
"""


class StoreError(ValueError):
    """The results database cannot be opened or written (the message names the file)."""


def open_store(path) -> "ResultsStore":
    """Open (creating if needed) the results database at ``path``; raise StoreError if unusable."""
    return ResultsStore(path)


class ResultsStore:
    """SQLite results store (see the module docstring). Use as a context manager or close()."""

    def __init__(self, path):
        self.path = Path(path)
        if self.path.is_dir():
            raise StoreError(f"results database {self.path} is a directory, not a file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot create the directory of the results database {self.path}: "
                             f"{exc.strerror or exc}") from exc
        try:
            self.conn = sqlite3.connect(os.fspath(self.path), timeout=30.0, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            self.conn.execute("PRAGMA foreign_keys=ON")
            self.conn.executescript(_SCHEMA)
            with self.transaction():
                self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                                  (str(SCHEMA_VERSION),))
        except sqlite3.Error as exc:
            raise StoreError(f"cannot write the results database {self.path}: {exc}") from exc
        version = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        if version is None or int(version[0]) != SCHEMA_VERSION:
            raise StoreError(f"results database {self.path} has schema version "
                             f"{version and version[0]}, expected {SCHEMA_VERSION}")
        self.conn.row_factory = sqlite3.Row

    # -- plumbing -----------------------------------------------------------------------
    def transaction(self):
        return _Transaction(self.conn)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- writing ------------------------------------------------------------------------
    def add_configs(self, configs: dict[str, dict]) -> None:
        """Register configurations ``{config_hash: record}`` (records from tasks.config_record)."""
        with self.transaction():
            for h, rec in configs.items():
                self.conn.execute(
                    f"INSERT OR IGNORE INTO configs (config_hash, {', '.join(CONFIG_COLUMNS)}, config_json) "
                    f"VALUES (?, {', '.join('?' * len(CONFIG_COLUMNS))}, ?)",
                    (h, *[rec[c] for c in CONFIG_COLUMNS], json.dumps(rec, sort_keys=True)))

    def add_rows(self, rows) -> int:
        """Insert finished rows in one transaction; rows already present are ignored.

        Each row is a dict with config_hash, estimator, seed, status, error, runtime_s,
        metrics (dict) and optionally curve (float array) and curve_dt_s. Returns the number
        of rows inserted.
        """
        host = socket.gethostname()
        now = time.time()
        inserted = 0
        with self.transaction():
            for r in rows:
                metrics = r.get("metrics") or {}
                cur = self.conn.execute(
                    f"INSERT INTO runs (config_hash, estimator, seed, status, error, "
                    f"{', '.join(METRICS)}, runtime_s, metrics_json, code_version, estimator_version, host, "
                    f"finished_at) VALUES (?, ?, ?, ?, ?, {', '.join('?' * len(METRICS))}, ?, ?, ?, ?, ?, ?) "
                    f"ON CONFLICT (config_hash, estimator, seed) DO NOTHING",
                    (r["config_hash"], r["estimator"], int(r["seed"]), r["status"], r.get("error"),
                     *[_float_or_none(metrics.get(m)) for m in METRICS], float(r["runtime_s"]),
                     json.dumps(_jsonable(metrics), sort_keys=True), r.get("code_version", "unknown"),
                     r.get("estimator_version", "unknown"), r.get("host", host), now))
                inserted += cur.rowcount
                curve = r.get("curve")
                if curve is not None and r["status"] == "ok":
                    arr = np.ascontiguousarray(curve, dtype="<f4")
                    self.conn.execute(
                        "INSERT INTO curves VALUES (?, ?, ?, ?, ?, ?) "
                        "ON CONFLICT (config_hash, estimator, seed) DO NOTHING",
                        (r["config_hash"], r["estimator"], int(r["seed"]), float(r["curve_dt_s"]),
                         int(arr.size), arr.tobytes()))
        return inserted

    def add_sweep(self, **rec) -> None:
        """Log one sweep invocation (what ran, how long) for the report's compute budget."""
        cols = ("started_at", "finished_at", "preset", "argv", "workers", "n_planned", "n_skipped", "n_ok",
                "n_failed", "interrupted", "wall_s", "replay_s", "log_s", "code_version")
        with self.transaction():
            self.conn.execute(f"INSERT INTO sweeps ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                              tuple(rec[c] for c in cols))

    def sweeps(self) -> list[dict]:
        return [dict(r) for r in self.conn.execute("SELECT * FROM sweeps ORDER BY started_at")]

    def delete_failed(self, config_hashes=None) -> int:
        """Delete failed rows (of the given configurations, or all) so that they are retried."""
        with self.transaction():
            if config_hashes is None:
                return self.conn.execute("DELETE FROM runs WHERE status='failed'").rowcount
            n = 0
            for h in config_hashes:
                n += self.conn.execute("DELETE FROM runs WHERE status='failed' AND config_hash=?",
                                       (h,)).rowcount
            return n

    def stale_keys(self, config_hashes, versions: dict[str, str]) -> set[tuple[str, str, int]]:
        """Keys of rows of these configurations run by another version of their estimator."""
        out = set()
        hs = set(config_hashes)
        for h, e, seed, v in self.conn.execute("SELECT config_hash, estimator, seed, estimator_version FROM runs"):
            if h in hs and e in versions and v != versions[e]:
                out.add((h, e, int(seed)))
        return out

    def delete_keys(self, keys) -> int:
        """Delete the rows (and curves) of these keys, in one transaction."""
        n = 0
        with self.transaction():
            for k in keys:
                n += self.conn.execute("DELETE FROM runs WHERE config_hash=? AND estimator=? AND seed=?", k).rowcount
                self.conn.execute("DELETE FROM curves WHERE config_hash=? AND estimator=? AND seed=?", k)
        return n

    # -- reading ------------------------------------------------------------------------
    def finished_keys(self, with_curves: bool = False) -> set[tuple[str, str, int]]:
        """Keys (config_hash, estimator, seed) of stored rows (with a stored curve if asked)."""
        if with_curves:
            q = ("SELECT r.config_hash, r.estimator, r.seed FROM runs r JOIN curves c USING "
                 "(config_hash, estimator, seed)")
        else:
            q = "SELECT config_hash, estimator, seed FROM runs"
        return {(h, e, int(s)) for h, e, s in self.conn.execute(q)}

    def failed_keys(self) -> set[tuple[str, str, int]]:
        return {(h, e, int(s)) for h, e, s in
                self.conn.execute("SELECT config_hash, estimator, seed FROM runs WHERE status='failed'")}

    def rows(self, where: str = "", params=()) -> list[dict]:
        """Runs joined with their configuration, as dicts (``where`` is an SQL condition)."""
        q = (f"SELECT r.*, {', '.join('c.' + c for c in CONFIG_COLUMNS)} FROM runs r "
             f"JOIN configs c USING (config_hash)")
        if where:
            q += f" WHERE {where}"
        q += " ORDER BY c.scenario, c.speed_mps, c.sigma_v_mps, c.sigma_theta_deg, r.estimator, r.seed"
        return [dict(row) for row in self.conn.execute(q, params)]

    def curves(self, config_hash: str) -> dict[str, dict[int, np.ndarray]]:
        """{estimator: {seed: per-step error array}} of one configuration; also returns dt."""
        out: dict[str, dict[int, np.ndarray]] = {}
        for row in self.conn.execute("SELECT estimator, seed, dt_s, n, errors FROM curves "
                                     "WHERE config_hash=?", (config_hash,)):
            out.setdefault(row["estimator"], {})[int(row["seed"])] = np.frombuffer(
                row["errors"], dtype="<f4", count=row["n"]).astype(float)
        return out

    def curve_dt(self, config_hash: str) -> float | None:
        row = self.conn.execute("SELECT dt_s FROM curves WHERE config_hash=? LIMIT 1",
                                (config_hash,)).fetchone()
        return None if row is None else float(row[0])

    def configs(self, where: str = "", params=()) -> list[dict]:
        q = "SELECT * FROM configs" + (f" WHERE {where}" if where else "")
        return [dict(row) for row in self.conn.execute(q, params)]

    def count(self) -> dict[str, int]:
        return {s: n for s, n in self.conn.execute("SELECT status, COUNT(*) FROM runs GROUP BY status")}


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on error) on an autocommit connection."""

    def __init__(self, conn):
        self.conn = conn

    def __enter__(self):
        self.conn.execute("BEGIN IMMEDIATE")
        return self.conn

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.conn.execute("COMMIT")
        else:
            self.conn.execute("ROLLBACK")
        return False


def _float_or_none(v):
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, float)):
            out[k] = float(v) if np.isfinite(v) else None
        elif isinstance(v, (np.integer, int, bool, np.bool_)):
            out[k] = v.item() if hasattr(v, "item") else v
        elif isinstance(v, (str, type(None))):
            out[k] = v
        elif isinstance(v, (list, tuple)) or (isinstance(v, np.ndarray) and v.size <= 8):
            out[k] = [float(x) for x in np.asarray(v, dtype=float).ravel()]
        # larger arrays (per-step series) are not stored as JSON
    return out
