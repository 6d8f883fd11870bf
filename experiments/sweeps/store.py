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
``nees_curves``
    per-step NEES of the (x, y) estimate of one run as a float32 BLOB (NaN where undefined),
    for the step-by-step consistency test (figs. 4 and 5 cells); same key as ``runs``.

``claims``
    tasks a running sweep has taken (``owner``, ``expires_at``): two sweeps on one database
    share the work; a live sweep renews its claims, a killed one's expire after ``ttl_s``.

Row checksums: every row of ``configs``, ``runs``, ``curves``, ``nees_curves`` and ``sweeps`` carries a
``checksum``, the SHA-256 (32 hex digits) of its table, column names and stored values (the
rowid and the checksum itself left out; :func:`row_checksum`), written in the transaction that
inserts the row. SQLite checks its pages' structure, not their contents: bytes changed inside
a row's payload pass ``PRAGMA quick_check`` but not the checksum. Every read that feeds a report,
figure or export (:meth:`ResultsStore.rows`, :meth:`~ResultsStore.configs`,
:meth:`~ResultsStore.curves`, :meth:`~ResultsStore.nees_curves`, :meth:`~ResultsStore.sweeps`)
verifies the rows it reads and
raises :class:`ChecksumError` naming the rows that fail; ``results check`` lists them and its
salvage leaves only them out. Rows of a database written before the checksums (the column is
added, empty, when such a file is opened for writing) are *unverified*: read as before and
counted as such by ``results check``; ``results import`` of a CSV export writes them anew with
checksums.

Integrity: opening runs ``PRAGMA quick_check``; a damaged file raises
:class:`DamagedStoreError` (nothing is written), and :func:`check_store` /
:func:`salvage_store` (``lmkf-gym results check --db PATH [--salvage NEW.db]``) list and copy
what is still readable. Readers open the file read-only (``mode=ro``). A database holds either
real rows or the test suite's synthetic ones (``meta.content``), never both.

Durability: WAL journal, one transaction per batch of rows (conflicts on the unique key
ignored), so a rerun skips finished rows, and a process killed at any instant (SIGKILL
included) leaves every committed row intact and no partial or duplicate row (SQLite's
atomic commit). Only the sweep's main process writes; workers return rows to it.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import socket
import sqlite3
import time
import urllib.parse
from pathlib import Path

import numpy as np

from lmkf_gym.lmkf.metrics import upgrade_keys

SCHEMA_VERSION = 1

# metric columns of ``runs`` (floats; NULL when the estimator does not report one). The maximum
# position error, ``max_position_error_m`` in rows, lives in the columns ``mae_position_m`` and
# ``max_error_m`` of the schema (its names before the rename): databases written before it stay
# readable, and :meth:`ResultsStore.rows` returns it under its new name.
METRICS = ("rmse_position_m", "mae_position_m", "max_error_m", "rmse_landmarks_m", "nees_mean",
           "ms_per_step")
_MAX_ERROR_COLUMNS = ("mae_position_m", "max_error_m")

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
    config_json TEXT NOT NULL,
    checksum TEXT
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
    checksum TEXT,
    UNIQUE (config_hash, estimator, seed)
);
CREATE TABLE IF NOT EXISTS curves (
    config_hash TEXT NOT NULL,
    estimator TEXT NOT NULL,
    seed INTEGER NOT NULL,
    dt_s REAL NOT NULL,
    n INTEGER NOT NULL,
    errors BLOB NOT NULL,
    checksum TEXT,
    UNIQUE (config_hash, estimator, seed)
);
CREATE TABLE IF NOT EXISTS nees_curves (
    config_hash TEXT NOT NULL,
    estimator TEXT NOT NULL,
    seed INTEGER NOT NULL,
    n INTEGER NOT NULL,
    nees BLOB NOT NULL,
    checksum TEXT,
    UNIQUE (config_hash, estimator, seed)
);
CREATE TABLE IF NOT EXISTS sweeps (
    started_at REAL NOT NULL, finished_at REAL NOT NULL, preset TEXT NOT NULL, argv TEXT NOT NULL,
    workers TEXT NOT NULL, n_planned INTEGER NOT NULL, n_skipped INTEGER NOT NULL, n_ok INTEGER NOT NULL,
    n_failed INTEGER NOT NULL, interrupted INTEGER NOT NULL, wall_s REAL NOT NULL, replay_s REAL NOT NULL,
    log_s REAL NOT NULL, code_version TEXT NOT NULL, checksum TEXT
);
CREATE TABLE IF NOT EXISTS claims (
    config_hash TEXT NOT NULL, estimator TEXT NOT NULL, seed INTEGER NOT NULL,
    owner TEXT NOT NULL, expires_at REAL NOT NULL,
    PRIMARY KEY (config_hash, estimator, seed)
);
CREATE INDEX IF NOT EXISTS runs_by_config ON runs (config_hash, estimator);
"""

#: tables a salvage copies, in an order that keeps foreign keys satisfied
TABLES = ("meta", "configs", "runs", "curves", "nees_curves", "sweeps")
#: what a database holds (``meta.content``): real results or the test suite's synthetic rows
CONTENTS = ("real", "synthetic")


class StoreError(ValueError):
    """The results database cannot be opened, read or written (the message names the file)."""


class DamagedStoreError(StoreError):
    """The results database fails ``PRAGMA quick_check``; the message says how to recover."""


class ChecksumError(DamagedStoreError):
    """Rows whose stored values no longer match their checksum; the message names them."""


#: tables whose rows carry a checksum, and the columns that name a row in messages
CHECKSUM_TABLES = {"configs": ("config_hash",), "runs": ("config_hash", "estimator", "seed"),
                   "curves": ("config_hash", "estimator", "seed"),
                   "nees_curves": ("config_hash", "estimator", "seed"), "sweeps": ("started_at", "preset")}


def row_checksum(table: str, names, values) -> str:
    """SHA-256 (32 hex digits) of a row: the table, then each column's name, type and value as
    SQLite returns it (floats by their exact hex form), the ``checksum`` column left out."""
    h = hashlib.sha256(table.encode() + b"\0")
    for name, v in zip(names, values):
        if name == "checksum":
            continue
        if v is None:
            b = b"N"
        elif isinstance(v, int):
            b = b"I" + str(v).encode()
        elif isinstance(v, float):
            b = b"F" + v.hex().encode()
        elif isinstance(v, str):
            b = b"S" + v.encode("utf-8", "surrogatepass")
        else:
            b = b"B" + bytes(v)
        h.update(name.encode() + b"\0" + str(len(b)).encode() + b":" + b)
    return h.hexdigest()[:32]


def _bad_rows_message(path, table: str, bad: list, n_checked: int) -> str:
    shown = "; ".join(str(tuple(k)) for k in bad[:5]) + (" ..." if len(bad) > 5 else "")
    return (f"results database {path}: {len(bad)} of {n_checked} {table} row(s) fail their checksum (their "
            f"stored values were changed after they were written): {shown}. {_recovery_hint(path)}")


def open_store(path, *, readonly: bool = False, check: bool = True) -> "ResultsStore":
    """Open the results database at ``path`` (created if needed unless ``readonly``).

    Raises StoreError if it is unusable and DamagedStoreError if it fails the integrity check
    (``check=False`` skips it: only for a file this process has just checked).
    """
    return ResultsStore(path, readonly=readonly, check=check)


def _connect(path: Path, readonly: bool, timeout: float = 30.0):
    """A connection to ``path``: read-only (``mode=ro``) if asked, and then ``immutable=1`` in a
    directory this process cannot write (a WAL database needs its ``-shm`` file beside it
    otherwise, and SQLite says "unable to open database file"); nobody can be writing it there,
    unless a write-ahead log was left beside it, which cannot be read without write access
    (StoreError saying so). For writing, a read-only file or directory is a StoreError too."""
    path = Path(path)
    where = path.resolve().parent
    if readonly:
        query = "?mode=ro"
        if not os.access(where, os.W_OK):
            wal = path.with_name(path.name + "-wal")
            if wal.exists() and wal.stat().st_size > 0:
                raise StoreError(f"results database {path} is not writable here (directory {where} is read-only) "
                                 f"and has an unmerged write-ahead log ({wal.name}) that SQLite cannot read "
                                 "without write access: copy the directory somewhere writable and read it there")
            query += "&immutable=1"
        uri = "file:" + urllib.parse.quote(os.fspath(path.resolve())) + query
        return sqlite3.connect(uri, uri=True, timeout=timeout, isolation_level=None)
    if not os.access(where, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        what = "file" if os.access(where, os.W_OK) else f"directory {where}"
        raise StoreError(f"results database {path} is not writable (read-only {what}); read commands "
                         "(results report/export/check) open it read-only")
    return sqlite3.connect(os.fspath(path), timeout=timeout, isolation_level=None)


def _enable_wal(conn, timeout: float = 30.0) -> None:
    """``PRAGMA journal_mode=WAL``, retried while another process holds the file.

    Switching a new database from the rollback journal to WAL needs an exclusive lock, and
    SQLite answers "database is locked" at once instead of calling the busy handler, so two
    sweeps that create one database at the same moment would otherwise fail (CI saw it).
    """
    deadline = time.monotonic() + timeout
    delay = 0.005
    while True:
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                raise
            if time.monotonic() > deadline:
                raise
        time.sleep(delay * (0.5 + random.random()))
        delay = min(2 * delay, 0.5)


def _quick_check(conn, limit: int = 5) -> list[str]:
    """Problems ``PRAGMA quick_check`` reports (empty when the file is sound)."""
    try:
        out = [r[0] for r in conn.execute(f"PRAGMA quick_check({int(limit)})")]
    except sqlite3.DatabaseError as exc:
        return [str(exc)]
    if out == ["ok"]:
        return []
    lines = [ln.strip() for r in out for ln in r.splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("*** in database")]


def _recovery_hint(path) -> str:
    return (f"`lmkf-gym results check --db {path}` lists what is still readable, and "
            f"`lmkf-gym results check --db {path} --salvage NEW.db` copies the readable rows to a new "
            "database (rerun the sweep on NEW.db to redo the lost ones)")


class ResultsStore:
    """SQLite results store (see the module docstring). Use as a context manager or close()."""

    def __init__(self, path, *, readonly: bool = False, check: bool = True):
        self.path = Path(path)
        self.readonly = bool(readonly)
        verb = "read" if readonly else "write"
        if self.path.is_dir():
            raise StoreError(f"results database {self.path} is a directory, not a file")
        if readonly and not self.path.exists():
            raise StoreError(f"results database {self.path} does not exist (run lmkf-gym sweep first)")
        if not readonly:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"cannot create the directory of the results database {self.path}: "
                                 f"{exc.strerror or exc}") from exc
        try:
            self.conn = _connect(self.path, readonly)
            if check:
                problems = _quick_check(self.conn)
                if problems == ["file is not a database"]:
                    raise StoreError(f"{self.path} is not an SQLite results database (or its first page "
                                     f"is damaged: {_recovery_hint(self.path)})")
                if problems:
                    raise DamagedStoreError(
                        f"results database {self.path} is damaged (PRAGMA quick_check: "
                        f"{'; '.join(problems[:3])}); it was left unchanged. {_recovery_hint(self.path)}")
            if not readonly:
                _enable_wal(self.conn)
                self.conn.execute("PRAGMA synchronous=NORMAL")
                self.conn.execute("PRAGMA foreign_keys=ON")
                self.conn.executescript(_SCHEMA)
                self._add_checksum_columns()
                with self.transaction():
                    self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                                      (str(SCHEMA_VERSION),))
            version = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except StoreError:
            self._close_quietly()
            raise
        except sqlite3.Error as exc:
            self._close_quietly()
            if readonly and "no such table" in str(exc):
                raise StoreError(f"{self.path} is an SQLite file but not a results database ({exc})") from exc
            raise StoreError(f"cannot {verb} the results database {self.path}: {exc}") from exc
        if version is None or int(version[0]) != SCHEMA_VERSION:
            self._close_quietly()
            raise StoreError(f"results database {self.path} has schema version "
                             f"{version and version[0]}, expected {SCHEMA_VERSION}")
        self.conn.row_factory = sqlite3.Row

    def _add_checksum_columns(self) -> None:
        """A database written before the row checksums gets the (empty) column: its old rows
        stay unverified, new rows are checksummed."""
        for table in CHECKSUM_TABLES:
            cols = [r[1] for r in self.conn.execute(f"PRAGMA table_info({table})")]
            if "checksum" not in cols:
                self.conn.execute(f"ALTER TABLE {table} ADD COLUMN checksum TEXT")

    def _seal(self, table: str, rowid: int) -> None:
        """Write the checksum of the row just inserted (inside the caller's transaction), from
        the values as SQLite stored them."""
        cur = self.conn.execute(f"SELECT * FROM {table} WHERE rowid=?", (rowid,))
        names = [d[0] for d in cur.description]
        self.conn.execute(f"UPDATE {table} SET checksum=? WHERE rowid=?",
                          (row_checksum(table, names, cur.fetchone()), rowid))

    def _verified(self, table: str, cursor) -> list:
        """The rows of ``cursor`` (a ``SELECT *``-style query of ``table``'s own columns, plus
        any joined columns after them), each checked against its checksum; ChecksumError
        naming the rows that fail. Rows without a checksum (written before them) pass."""
        names = [d[0] for d in cursor.description]
        own = self._columns(table)
        n = len(own)
        if names[:n] != own:
            raise RuntimeError(f"query of {table} does not start with its columns")  # a caller's bug
        rows = cursor.fetchall()
        if "checksum" not in own:
            return rows
        ic = own.index("checksum")
        key_idx = [own.index(k) for k in CHECKSUM_TABLES[table]]
        bad = [tuple(r[i] for i in key_idx) for r in rows
               if r[ic] is not None and r[ic] != row_checksum(table, own, tuple(r)[:n])]
        if bad:
            raise ChecksumError(_bad_rows_message(self.path, table, bad, len(rows)))
        return rows

    def _columns(self, table: str) -> list[str]:
        cache = self.__dict__.setdefault("_column_cache", {})
        if table not in cache:
            cache[table] = [r[1] for r in self.conn.execute(f"PRAGMA table_info({table})")]
        return cache[table]

    def _close_quietly(self) -> None:
        conn = getattr(self, "conn", None)
        if conn is not None:
            conn.close()

    # -- plumbing -----------------------------------------------------------------------
    def transaction(self):
        return _Transaction(self.conn, self.path)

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
                cur = self.conn.execute(
                    f"INSERT OR IGNORE INTO configs (config_hash, {', '.join(CONFIG_COLUMNS)}, config_json) "
                    f"VALUES (?, {', '.join('?' * len(CONFIG_COLUMNS))}, ?)",
                    (h, *[rec[c] for c in CONFIG_COLUMNS], json.dumps(rec, sort_keys=True)))
                if cur.rowcount:
                    self._seal("configs", cur.lastrowid)

    def add_rows(self, rows, *, replace_stale: bool = False) -> int:
        """Insert finished rows in one transaction; rows already present are ignored.

        Each row is a dict with config_hash, estimator, seed, status, error, runtime_s,
        metrics (dict) and optionally curve (float array) and curve_dt_s, and nees_curve (float
        array). Returns the number of rows inserted (replacements included).

        ``replace_stale`` (``sweep --rerun-stale``): a row whose key is stored with another
        ``estimator_version`` replaces the stored row and its curve and NEES curve, in this same
        transaction, so the old row stays until its rerun is committed (an interrupted sweep
        loses nothing). A *failed* rerun of a stored ``ok`` row is not stored: the old row is
        kept (still stale, so the next ``--rerun-stale`` retries it); the failure is only
        counted and printed by the sweep. A row of the same version is still ignored (a
        curve-only replay of a finished row keeps the row).
        """
        host = socket.gethostname()
        now = time.time()
        inserted = 0
        with self.transaction():
            for r in rows:
                metrics = r.get("metrics") or {}
                key = (r["config_hash"], r["estimator"], int(r["seed"]))
                if replace_stale:
                    old = self.conn.execute("SELECT status, estimator_version FROM runs WHERE config_hash=? "
                                            "AND estimator=? AND seed=?", key).fetchone()
                    if old is not None and old[1] != r.get("estimator_version", "unknown"):
                        if old[0] == "ok" and r["status"] != "ok":
                            self.conn.execute("DELETE FROM claims WHERE config_hash=? AND estimator=? AND seed=?",
                                              key)
                            continue
                        self._delete_key(key)
                cur = self.conn.execute(
                    f"INSERT INTO runs (config_hash, estimator, seed, status, error, "
                    f"{', '.join(METRICS)}, runtime_s, metrics_json, code_version, estimator_version, host, "
                    f"finished_at) VALUES (?, ?, ?, ?, ?, {', '.join('?' * len(METRICS))}, ?, ?, ?, ?, ?, ?) "
                    f"ON CONFLICT (config_hash, estimator, seed) DO NOTHING",
                    (r["config_hash"], r["estimator"], int(r["seed"]), r["status"], r.get("error"),
                     *[_float_or_none(_column_value(metrics, m)) for m in METRICS], float(r["runtime_s"]),
                     json.dumps(_jsonable(metrics), sort_keys=True), r.get("code_version", "unknown"),
                     r.get("estimator_version", "unknown"), r.get("host", host), now))
                inserted += cur.rowcount
                if cur.rowcount:
                    self._seal("runs", cur.lastrowid)
                self.conn.execute("DELETE FROM claims WHERE config_hash=? AND estimator=? AND seed=?",
                                  (r["config_hash"], r["estimator"], int(r["seed"])))
                curve = r.get("curve")
                if curve is not None and r["status"] == "ok":
                    arr = np.ascontiguousarray(curve, dtype="<f4")
                    cur = self.conn.execute(
                        "INSERT INTO curves (config_hash, estimator, seed, dt_s, n, errors) VALUES "
                        "(?, ?, ?, ?, ?, ?) ON CONFLICT (config_hash, estimator, seed) DO NOTHING",
                        (r["config_hash"], r["estimator"], int(r["seed"]), float(r["curve_dt_s"]),
                         int(arr.size), arr.tobytes()))
                    if cur.rowcount:
                        self._seal("curves", cur.lastrowid)
                nees = r.get("nees_curve")
                if nees is not None and r["status"] == "ok":
                    arr = np.ascontiguousarray(nees, dtype="<f4")
                    cur = self.conn.execute(
                        "INSERT INTO nees_curves (config_hash, estimator, seed, n, nees) VALUES (?, ?, ?, ?, ?) "
                        "ON CONFLICT (config_hash, estimator, seed) DO NOTHING",
                        (r["config_hash"], r["estimator"], int(r["seed"]), int(arr.size), arr.tobytes()))
                    if cur.rowcount:
                        self._seal("nees_curves", cur.lastrowid)
        return inserted

    # -- what the database holds ----------------------------------------------------------
    def content(self) -> str | None:
        """'real' or 'synthetic' (``meta.content``); None for an empty database without the mark
        (a database with rows but no mark predates it and holds real rows)."""
        row = self.conn.execute("SELECT value FROM meta WHERE key='content'").fetchone()
        if row is not None:
            return row[0]
        return "real" if self.conn.execute("SELECT 1 FROM runs LIMIT 1").fetchone() else None

    def require_content(self, content: str) -> None:
        """Mark the database as holding ``content`` rows, or StoreError if it holds the other kind.

        The test suite's synthetic task writes invented metrics under the same keys as real
        rows; it may only write into a database of its own.
        """
        if content not in CONTENTS:
            raise ValueError(f"content must be one of {list(CONTENTS)}, got {content!r}")
        with self.transaction():
            have = self.content()
            if have is None:
                self.conn.execute("INSERT OR REPLACE INTO meta VALUES ('content', ?)", (content,))
            elif have != content:
                raise StoreError(f"results database {self.path} holds {have} rows; {content} rows "
                                 "may not be written into it (use a database of their own)")
            elif self.conn.execute("SELECT 1 FROM meta WHERE key='content'").fetchone() is None:
                self.conn.execute("INSERT INTO meta VALUES ('content', ?)", (content,))

    # -- claims (concurrent sweeps share the work) ------------------------------------------
    def claim(self, keys, owner: str, ttl_s: float, need=None, versions=None) -> list[tuple[str, str, int]]:
        """Claim the keys that are neither stored nor claimed by another live owner.

        In one ``BEGIN IMMEDIATE`` transaction (so two sweeps never claim the same key):
        expired claims are dropped, then each free key is claimed by ``owner`` until
        now + ``ttl_s``. Returns the keys claimed (in the order given). ``need`` ({key: tables})
        names, for a task that also stores a curve, the tables that must all hold the key for
        it to count as stored (default: ``runs`` only), so a row whose curve is missing is
        claimed and replayed for it. ``versions`` ({estimator: estimator_version}, ``sweep
        --rerun-stale``): a row of one of these estimators counts as stored only if it has
        that version, so a stale key is claimable (and replaced by :meth:`add_rows` with
        ``replace_stale``) while its old row stays stored.
        """
        need = need or {}
        versions = versions or {}
        now = time.time()
        got = []
        with self.transaction():
            self.conn.execute("DELETE FROM claims WHERE expires_at < ?", (now,))
            for (other,) in self.conn.execute("SELECT DISTINCT owner FROM claims").fetchall():
                if _owner_is_dead(other):       # killed on this host: no need to wait for expiry
                    self.conn.execute("DELETE FROM claims WHERE owner=?", (other,))
            for h, e, seed in keys:
                k = (h, e, int(seed))
                tables = need.get(k, ("runs",))
                stale = False
                if e in versions:
                    row = self.conn.execute("SELECT estimator_version FROM runs WHERE config_hash=? AND "
                                            "estimator=? AND seed=?", k).fetchone()
                    stale = row is not None and row[0] != versions[e]   # not stored for this sweep
                if not stale and all(self.conn.execute(f"SELECT 1 FROM {t} WHERE config_hash=? AND estimator=? AND seed=?",
                                         k).fetchone() for t in tables if t in ("runs", "curves", "nees_curves")):
                    continue
                cur = self.conn.execute(
                    "INSERT INTO claims VALUES (?, ?, ?, ?, ?) ON CONFLICT (config_hash, estimator, seed) "
                    "DO UPDATE SET expires_at=excluded.expires_at WHERE owner=excluded.owner",
                    (*k, owner, now + ttl_s))
                if cur.rowcount:
                    got.append(k)
        return got

    def renew_claims(self, owner: str, ttl_s: float) -> int:
        """Extend every claim of ``owner`` to now + ``ttl_s`` (a live sweep's heartbeat)."""
        with self.transaction():
            return self.conn.execute("UPDATE claims SET expires_at=? WHERE owner=?",
                                     (time.time() + ttl_s, owner)).rowcount

    def release_claims(self, owner: str) -> int:
        """Drop every claim of ``owner`` (its sweep stops; the tasks are free again)."""
        with self.transaction():
            return self.conn.execute("DELETE FROM claims WHERE owner=?", (owner,)).rowcount

    def claimed_by_others(self, owner: str) -> set[tuple[str, str, int]]:
        """Keys under a live claim of another owner."""
        return {(h, e, int(s)) for h, e, s in self.conn.execute(
            "SELECT config_hash, estimator, seed FROM claims WHERE owner<>? AND expires_at>=?",
            (owner, time.time()))}

    def add_sweep(self, **rec) -> None:
        """Log one sweep invocation (what ran, how long) for the report's compute budget."""
        cols = ("started_at", "finished_at", "preset", "argv", "workers", "n_planned", "n_skipped", "n_ok",
                "n_failed", "interrupted", "wall_s", "replay_s", "log_s", "code_version")
        with self.transaction():
            cur = self.conn.execute(f"INSERT INTO sweeps ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                                    tuple(rec[c] for c in cols))
            self._seal("sweeps", cur.lastrowid)

    def sweeps(self) -> list[dict]:
        return [_without_checksum(r) for r in
                self._verified("sweeps", self.conn.execute("SELECT * FROM sweeps ORDER BY started_at"))]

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
        with self.transaction():
            return sum(self._delete_key(k) for k in keys)

    def _delete_key(self, k) -> int:
        """Delete one key's row, curve and NEES curve (inside the caller's transaction)."""
        n = self.conn.execute("DELETE FROM runs WHERE config_hash=? AND estimator=? AND seed=?", k).rowcount
        self.conn.execute("DELETE FROM curves WHERE config_hash=? AND estimator=? AND seed=?", k)
        self.conn.execute("DELETE FROM nees_curves WHERE config_hash=? AND estimator=? AND seed=?", k)
        return n

    # -- reading ------------------------------------------------------------------------
    def finished_keys(self, with_curves: bool = False, with_nees_curves: bool = False) -> set[tuple[str, str, int]]:
        """Keys (config_hash, estimator, seed) of stored rows (with a stored curve, or NEES
        curve, if asked)."""
        if with_curves or with_nees_curves:
            q = ("SELECT r.config_hash, r.estimator, r.seed FROM runs r JOIN "
                 f"{'curves' if with_curves else 'nees_curves'} c USING (config_hash, estimator, seed)")
        else:
            q = "SELECT config_hash, estimator, seed FROM runs"
        return {(h, e, int(s)) for h, e, s in self.conn.execute(q)}

    def failed_keys(self) -> set[tuple[str, str, int]]:
        return {(h, e, int(s)) for h, e, s in
                self.conn.execute("SELECT config_hash, estimator, seed FROM runs WHERE status='failed'")}

    def rows(self, where: str = "", params=()) -> list[dict]:
        """Runs joined with their configuration, as dicts (``where`` is an SQL condition)."""
        self.configs()      # verifies the configurations the rows are joined with
        q = (f"SELECT r.*, {', '.join('c.' + c + ' AS ' + c for c in CONFIG_COLUMNS)} FROM runs r "
             f"JOIN configs c USING (config_hash)")
        if where:
            q += f" WHERE {where}"
        q += " ORDER BY c.scenario, c.speed_mps, c.sigma_v_mps, c.sigma_theta_deg, r.estimator, r.seed"

        return [upgrade_keys(_without_checksum(row)) for row in self._verified("runs", self.conn.execute(q, params))]

    def curves(self, config_hash: str) -> dict[str, dict[int, np.ndarray]]:
        """{estimator: {seed: per-step error array}} of one configuration; also returns dt."""
        out: dict[str, dict[int, np.ndarray]] = {}
        for row in self._verified("curves", self.conn.execute("SELECT * FROM curves WHERE config_hash=?",
                                                               (config_hash,))):
            out.setdefault(row["estimator"], {})[int(row["seed"])] = np.frombuffer(
                row["errors"], dtype="<f4", count=row["n"]).astype(float)
        return out

    def nees_curves(self, config_hash: str, estimator: str) -> dict[int, np.ndarray]:
        """{seed: per-step NEES} of one configuration and estimator (empty if none stored)."""
        return {int(row["seed"]): np.frombuffer(row["nees"], dtype="<f4", count=row["n"]).astype(float)
                for row in self._verified("nees_curves", self.conn.execute(
                    "SELECT * FROM nees_curves WHERE config_hash=? AND estimator=?", (config_hash, estimator)))}

    def curve_dt(self, config_hash: str) -> float | None:
        rows = self._verified("curves", self.conn.execute("SELECT * FROM curves WHERE config_hash=? LIMIT 1",
                                                          (config_hash,)))
        return None if not rows else float(rows[0]["dt_s"])

    def configs(self, where: str = "", params=()) -> list[dict]:
        q = "SELECT * FROM configs" + (f" WHERE {where}" if where else "")

        return [upgrade_keys(_without_checksum(row)) for row in self._verified("configs", self.conn.execute(q, params))]

    def verify(self, tables=tuple(CHECKSUM_TABLES)) -> None:
        """Check every row of ``tables`` against its checksum (ChecksumError naming those that fail)."""
        for table in tables:
            self._verified(table, self.conn.execute(f"SELECT * FROM {table}"))

    def count(self) -> dict[str, int]:
        return {s: n for s, n in self.conn.execute("SELECT status, COUNT(*) FROM runs GROUP BY status")}


def _without_checksum(row) -> dict:
    d = dict(row)
    d.pop("checksum", None)
    return d


def _owner_is_dead(owner: str) -> bool:
    """True when ``owner`` ('host:pid:nonce') is a process of this host that no longer runs."""
    parts = owner.split(":")
    if len(parts) < 3 or ":".join(parts[:-2]) != socket.gethostname() or not parts[-2].isdigit():
        return False
    pid = int(parts[-2])
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] == "Z"   # a zombie: killed, not yet reaped
    except OSError:
        return False


# -- damaged files ---------------------------------------------------------------------------
def _readable_rows(conn, table: str):
    """(rows readable, rowids unreadable) of ``table``, read row by row by rowid so that one
    damaged page loses only its own rows."""
    try:
        top = conn.execute(f"SELECT max(rowid) FROM {table}").fetchone()[0] or 0
    except sqlite3.DatabaseError:
        top = None
    rows, bad = [], []
    rowid, misses, errors = 0, 0, 0
    while True:
        rowid += 1
        if top is not None and rowid > top:
            break
        # without max(rowid) (its path is damaged): probe until 1,000 rowids in a row are absent
        if top is None and (misses >= 1000 or errors >= 10_000):
            break
        try:
            row = conn.execute(f"SELECT rowid, * FROM {table} WHERE rowid=?", (rowid,)).fetchone()
        except sqlite3.DatabaseError:
            bad.append(rowid)
            misses, errors = 0, errors + 1
            continue
        errors = 0
        if row is None:
            misses += 1
        else:
            misses = 0
            rows.append(row)
    return rows, bad


def check_store(path) -> dict:
    """What of the database at ``path`` is readable (read-only; works on a damaged file).

    Returns ``{"problems": [quick_check messages], "tables": {table: (readable, unreadable
    rowids)}, "runs": {(estimator, status): readable rows}, "checksums": {table: {"verified": n,
    "unverified": n, "bad": [row keys whose checksum fails]}}}`` (unverified: rows written before
    the checksums).
    """
    path = Path(path)
    if not path.is_file():
        raise StoreError(f"results database {path} does not exist or is not a file")
    try:
        conn = _connect(path, readonly=True)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot read the results database {path}: {exc}") from exc
    try:
        problems = _quick_check(conn, limit=20)
        if problems == ["file is not a database"]:
            raise StoreError(f"{path} is not an SQLite database, or its first page is damaged: nothing "
                             "in it can be read")
        tables, runs, sums = {}, {}, {}
        try:
            present = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: the table list is unreadable ({exc}); nothing can be salvaged") from exc
        for table in TABLES:
            if table not in present:
                continue
            rows, bad = _readable_rows(conn, table)
            tables[table] = (len(rows), bad)
            if table in CHECKSUM_TABLES:
                names = [d[0] for d in conn.execute(f"SELECT rowid, * FROM {table} LIMIT 0").description]
                sums[table] = _checksum_report(table, names, rows)
            if table == "runs":
                names = [d[0] for d in conn.execute("SELECT * FROM runs LIMIT 0").description]
                ie, ist = names.index("estimator") + 1, names.index("status") + 1
                for row in rows:
                    runs[(row[ie], row[ist])] = runs.get((row[ie], row[ist]), 0) + 1
        return {"problems": problems, "tables": tables, "runs": runs, "checksums": sums}
    finally:
        conn.close()


def _checksum_status(table: str, names, row) -> str:
    """'verified', 'unverified' (no checksum stored) or 'bad' for a row read as ``rowid, *``."""
    if "checksum" not in names:
        return "unverified"
    stored = row[names.index("checksum")]
    if stored is None:
        return "unverified"
    return "verified" if stored == row_checksum(table, names[1:], tuple(row)[1:]) else "bad"


def _checksum_report(table: str, names, rows) -> dict:
    out = {"verified": 0, "unverified": 0, "bad": []}
    key_idx = [names.index(k) for k in CHECKSUM_TABLES[table]]
    for row in rows:
        status = _checksum_status(table, names, row)
        if status == "bad":
            out["bad"].append(tuple(row[i] for i in key_idx))
        else:
            out[status] += 1
    return out


def salvage_store(path, new_path) -> dict[str, int]:
    """Copy every readable row of the database at ``path`` into a new database ``new_path``.

    Returns rows copied per table. ``new_path`` must not exist. The damaged file is only read.
    Rows that fail their checksum are left out (and so are the curves of a run left out); rows
    without one (written before the checksums) are copied as they are, still unverified.
    """
    path, new_path = Path(path), Path(new_path)
    if new_path.exists():
        raise StoreError(f"{new_path} exists; salvage writes into a new file")
    report = check_store(path)
    dropped = set(report["checksums"].get("runs", {}).get("bad", []))   # their curves go too
    src = _connect(path, readonly=True)
    copied = {}
    try:
        with ResultsStore(new_path) as dst:
            dst.conn.execute("PRAGMA foreign_keys=OFF")
            with dst.transaction():
                for table in TABLES:
                    if table not in report["tables"]:
                        continue
                    rows, _ = _readable_rows(src, table)
                    names = [d[0] for d in src.execute(f"SELECT rowid, * FROM {table} LIMIT 0").description]
                    cols = names[1:]
                    q = (f"INSERT OR IGNORE INTO {table} ({', '.join(cols)}) "
                         f"VALUES ({', '.join('?' * len(cols))})")
                    n = 0
                    for row in rows:
                        if table in CHECKSUM_TABLES and _checksum_status(table, names, row) == "bad":
                            continue
                        if table in ("curves", "nees_curves") and tuple(row[names.index(c)] for c in
                                                                        CHECKSUM_TABLES[table]) in dropped:
                            continue
                        n += dst.conn.execute(q, tuple(row[1:])).rowcount
                    copied[table] = n
    finally:
        src.close()
    return copied


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on error) on an autocommit connection.
    A full disk (SQLITE_FULL) becomes a one-line StoreError; the transaction is rolled back and
    every row committed before it stays."""

    def __init__(self, conn, path=None):
        self.conn = conn
        self.path = path

    def __enter__(self):
        try:
            self.conn.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise _disk_full(self.path, exc) or exc
        return self.conn

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.conn.execute("COMMIT")
                return False
            except sqlite3.OperationalError as err:
                exc = err
        self._rollback()
        full = _disk_full(self.path, exc) if isinstance(exc, sqlite3.OperationalError) else None
        if full is not None:
            raise full from exc
        if exc_type is None:
            raise exc
        return False

    def _rollback(self):
        if self.conn.in_transaction:
            try:
                self.conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass


def _disk_full(path, exc) -> StoreError | None:
    """The StoreError of a full disk, or None for another error."""
    if "full" not in str(exc):
        return None
    return StoreError(f"results database {path}: the disk is full ({exc}); the rows committed before "
                      "stay, nothing partial was written: free space and rerun the same command to resume")


def _column_value(metrics: dict, column: str):
    """The value of a metric column: the maximum error columns take ``max_position_error_m``
    (or, from rows written before the rename, the old key)."""
    if column in _MAX_ERROR_COLUMNS:
        value = metrics.get("max_position_error_m")
        return value if value is not None else metrics.get(column, metrics.get("mae_position_m"))
    return metrics.get(column)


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
