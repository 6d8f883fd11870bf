"""``lmkf-gym sweep``: Monte-Carlo sweeps of the paper's simulation study, resumable.

    lmkf-gym sweep --preset fig4 --runs 50 [--estimators lmkf,ekf,...] [--workers N]
                   [--scheduler tcp://HOST:PORT] [--db out/sweeps.db] [--out out/sweeps]
                   [--landmarks oracle|lidar] [--unknown-association] [--clutter N] [--p-miss P]
                   [--scenario NAME|PATH.json]

Each preset (:mod:`experiments.sweeps.presets`) is a grid of cells (path, speed, noise); every
estimator runs on every cell with the seeds 0..runs-1 (paired: the same seed is the same noise
sequence for every estimator). A physics log is recorded once per path and speed
(:mod:`experiments.sweeps.logs`) and replayed with the noise of each seed (:mod:`experiments.sweeps.tasks`).

Rows go to an SQLite store (:mod:`experiments.sweeps.store`) in one transaction per finished chunk,
so a rerun of the same command skips the finished rows, Ctrl-C (or SIGTERM, or SIGKILL) keeps
every finished row, and the next run resumes. Work runs in local worker processes (spawned,
BLAS pinned to one thread each) or, with ``--scheduler``, on a dask.distributed cluster.
All input is checked before any work starts.

``--landmarks``, ``--unknown-association``, ``--clutter`` and ``--p-miss`` (as in ``lmkf-gym
compare``) override every cell of the preset, ``--scenario`` puts every cell on one path; the
overridden cells are configurations of their own (another configuration hash), so they never
mix with the preset's rows in one database.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import re
import signal
import subprocess
import sys
import socket
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from lmkf_gym.experiments.cli.args import add_perception_arguments, output_dir, perception_options, scenario_arg
from lmkf_gym.experiments.sweeps import logs as logs_mod
from lmkf_gym.experiments.sweeps.presets import PRESETS, preset_cells, with_perception, with_scenario
from lmkf_gym.experiments.sweeps.store import StoreError, open_store
from lmkf_gym.experiments.sweeps.tasks import (Task, all_estimators, check_estimators, config_hash, config_record,
                                      parse_task_kind, run_chunk, with_perception_mode)

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
            "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ws|wss|ucx)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")


class SweepInterrupted(Exception):
    """Raised after Ctrl-C once the worker processes are stopped (rows so far are stored)."""


# -- input checks --------------------------------------------------------------------------
def check_scheduler_address(address: str) -> str:
    """``[scheme://]host:port`` with a port in 1..65535; ValueError naming the problem."""
    m = _ADDRESS.match(address.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"malformed scheduler address {address!r}; expected [tcp://]HOST:PORT, "
                         "e.g. tcp://10.0.0.5:8786")
    return address.strip() if m.group(1) else f"tcp://{address.strip()}"


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A dask.distributed Client on ``address`` (ValueError if dask is missing or unreachable)."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise ValueError("--scheduler needs dask.distributed: pip install 'lmkf-gym[dist]'") from exc
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"cannot reach the dask scheduler at {address}: {exc}") from exc


def git_version() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=logs_mod.ROOT,
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# -- planning ------------------------------------------------------------------------------
def sweep_cells(preset: str, perception=None, scenario=None) -> tuple:
    """The cells of ``preset`` with the perception overrides (keywords of
    :func:`experiments.sweeps.presets.with_perception`) and on ``scenario`` (a stored name or a
    scenario .json path, made absolute; :func:`~experiments.sweeps.presets.with_scenario`);
    None or all unset: the preset's cells."""
    cells = preset_cells(preset)
    if perception and any(v not in (None, False) for v in perception.values()):
        cells = with_perception(cells, **perception)
    if scenario is not None:
        cells = with_scenario(cells, logs_mod.scenario_id(scenario))
    return cells


def check_log_source(cells, source: str) -> None:
    """ValueError if a replay cell with lidar landmarks would be replayed on a non-MuJoCo log:
    its scans are MuJoCo ray casts recorded along the log's route."""
    if source != "mujoco" and any(c.kind == "replay" and c.landmarks == "lidar" for c in cells):
        raise ValueError(f"--log-source {source}: lidar cells need --log-source mujoco (the scans "
                         "are MuJoCo ray casts recorded along the log's route)")


@dataclass
class Plan:
    """Every task of a sweep, grouped in chunks of one configuration and one seed."""

    chunks: list  # [(log path, [Task, ...]), ...] in execution order (seeds outer)
    configs: dict  # config_hash -> record
    n_total: int
    n_skipped: int
    log_seconds: float  # physics time spent recording logs in this run
    n_stale: int = 0  # stored rows of another estimator version (kept unless rerun_stale)
    log_paths: dict = field(default_factory=dict)  # LogKey -> path
    #: with rerun_stale, {estimator: current estimator_version}: stale keys are claimed and their
    #: rows replaced as the reruns finish (None: stored rows of any version count as done)
    versions: dict | None = None


#: the most tasks one sweep plans (cells x runs x estimators): a planned task holds ~440 bytes
#: (measured: 200,000 tasks of fig3 raised the peak RSS by 84 MiB), so a million is ~0.5 GB;
#: a larger study runs in parts with --first-seed, each resumable on the same database
MAX_PLANNED_TASKS = 1_000_000


def check_plan_size(n_cells: int, runs: int, n_estimators: int) -> None:
    """ValueError when a sweep would plan more than :data:`MAX_PLANNED_TASKS` tasks."""
    n = int(n_cells) * int(runs) * int(n_estimators)
    if n > MAX_PLANNED_TASKS:
        part = max(1, MAX_PLANNED_TASKS // max(1, int(n_cells) * int(n_estimators)))
        raise ValueError(f"--runs {runs}: the sweep would plan {n:,} tasks ({n_cells} cells x {runs} runs x "
                         f"{n_estimators} estimators), more than {MAX_PLANNED_TASKS:,} (about 440 bytes each "
                         f"while planning); run it in parts of at most {part} runs: --runs {part} --first-seed 0, "
                         f"then --first-seed {part}, ... (each part resumes on the same --db)")


def plan_sweep(preset: str, runs: int, estimators, *, store, log_dir, source="mujoco", wheelbase_m=1.0,
               first_seed=0, retry_failed=False, rerun_stale=False, record_fn=logs_mod.record, pin_logs=False,
               nav_route_m=None, perception=None, scenario=None, log=print) -> Plan:
    """Record or load the logs of ``preset``, register its configurations, list pending tasks.

    ``perception``: keywords of :func:`experiments.sweeps.presets.with_perception` (the sweep's
    ``--landmarks``, ``--unknown-association``, ``--clutter``, ``--p-miss``) applied to every
    cell; they enter each cell's configuration record and hash (:func:`sweep_cells`).
    ``scenario``: every cell on this path (its configuration's ``scenario``; the log's digest
    covers the world's contents)."""
    all_cells = sweep_cells(preset, perception, scenario)
    check_plan_size(len(all_cells), runs, len(estimators))
    check_log_source(all_cells, source)   # before any log is recorded
    cells = [c for c in all_cells if c.kind == "replay"]
    nav_cells = [c for c in all_cells if c.kind == "nav"]
    keys = sorted({logs_mod.LogKey(source, c.scenario, c.speed_mps, wheelbase_m) for c in cells},
                  key=lambda k: (k.scenario, k.speed_mps))
    log_paths, logs_info, log_seconds = {}, {}, 0.0
    for key in keys:
        path, lg, recorded = logs_mod.get_log(key, log_dir, record_fn=record_fn, pin=pin_logs)
        log_paths[key] = path
        logs_info[key] = (logs_mod.log_digest(lg), lg.n_steps)
        rec_s = float(lg.meta.get("record_seconds", 0.0))
        log_seconds += rec_s if recorded else 0.0
        log(f"log {key.source}/{key.scenario} v={key.speed_mps:g} m/s: {lg.n_steps} steps, "
            f"{lg.duration_s:.0f} s driven, {len(lg.landmarks)} landmarks "
            f"({'recorded' if recorded else 'cached'}: {path.name}, code {lg.meta.get('code_version', '?')}, "
            f"physics {rec_s:.1f} s)", flush=True)
    # one entry per configuration; a cell asking for curves wins over the same cell without
    per_config: dict[str, tuple] = {}
    configs = {}
    for c in cells:
        key = logs_mod.LogKey(source, c.scenario, c.speed_mps, wheelbase_m)
        digest, n_steps = logs_info[key]
        mode = (c.landmarks, bool(c.known_association))
        # perception cells: their own configurations (log_source mujoco/lidar-unknown-ids, ...)
        rec = with_perception_mode(config_record(key, digest, n_steps, c.noise), *mode)
        if mode != ("oracle", True):
            if c.landmarks == "lidar":   # a MuJoCo log (check_log_source)
                from lmkf_gym.experiments.sweeps.perception import get_scans
                get_scans(log_paths[key], logs_mod.load_cached(log_paths[key]), key.scenario, key.speed_mps,
                          key.wheelbase_m)
        h = config_hash(rec)
        configs[h] = rec
        prev = per_config.get(h)
        per_config[h] = (key, c.noise, c.curve or (prev is not None and prev[2]), None, mode,
                         c.nees_curve or (prev is not None and prev[5]))
    if nav_cells:
        from lmkf_gym.experiments.sweeps.presets import NAV_ROUTE_M
        route_m = float(nav_route_m or NAV_ROUTE_M)
        sim_version = logs_mod.code_version("mujoco")
        for c in nav_cells:
            key = logs_mod.LogKey("mujoco", c.scenario, c.speed_mps, wheelbase_m)
            n_steps = int(round(route_m / c.speed_mps / c.noise.control_period_s))
            mode = (c.landmarks, bool(c.known_association))
            digest = f"nav{route_m:g}m-sim{sim_version}"
            if str(c.scenario).endswith(".json"):   # the world's contents: a changed file is another cell
                digest += f"-{logs_mod.scenario_label(c.scenario)}"
            rec = config_record(key, digest, n_steps, c.noise)
            rec = with_perception_mode(dict(rec, log_source="nav"), *mode)   # nav/lidar-unknown-ids, ...
            h = config_hash(rec)
            configs[h] = rec
            per_config[h] = (None, c.noise, False, (c.scenario, c.speed_mps, route_m), mode, False)
    store.add_configs(configs)
    if retry_failed:
        store.delete_failed(list(configs))
    from lmkf_gym.experiments.sweeps.tasks import estimator_version
    versions = {e: estimator_version(e) for e in estimators}
    stale = store.stale_keys(configs, versions)
    if stale and rerun_stale:
        # nothing is deleted here: each stale row stays until its rerun's row replaces it
        # (store.add_rows(replace_stale=True)), so an interrupted sweep loses no result
        log(f"rerunning {len(stale)} rows of older estimator code; each stored row is replaced when its "
            "rerun finishes (kept if the rerun fails or the sweep stops)")
    elif stale:
        log(f"note: {len(stale)} stored rows come from another version of their estimator's code "
            "(kept; --rerun-stale reruns them)")
    done = store.finished_keys()
    if rerun_stale:
        done -= stale   # planned as not done, with their curves
    # a curve task is finished once its curve is stored (or it failed: failed rows have none);
    # a finished row whose curve is missing is replayed again for it (same code, same numbers:
    # the row itself is kept, ON CONFLICT DO NOTHING)
    failed = store.failed_keys()
    done_curves = store.finished_keys(with_curves=True) | failed
    done_nees = store.finished_keys(with_nees_curves=True) | failed
    chunks, n_total, n_skipped = [], 0, 0
    for seed in range(first_seed, first_seed + runs):
        for h, (key, noise, curve, nav, mode, nees_curve) in per_config.items():
            tasks = []
            for est in estimators:
                n_total += 1
                k = (h, est, seed)
                if k in done and (not curve or k in done_curves) and (not nees_curve or k in done_nees):
                    n_skipped += 1
                    continue
                if nav is None:
                    tasks.append(Task(h, noise, est, seed, curve, landmarks=mode[0], known_association=mode[1],
                                      nees_curve=nees_curve))
                else:
                    tasks.append(Task(h, noise, est, seed, kind="nav", scenario=nav[0], speed_mps=nav[1],
                                      route_length_m=nav[2], landmarks=mode[0], known_association=mode[1]))
            if nav is not None:  # one episode a chunk: episodes are long
                chunks += [(None, [t]) for t in tasks]
            elif tasks:
                chunks.append((log_paths[key], tasks))
    return Plan(chunks, configs, n_total, n_skipped, log_seconds, n_stale=0 if rerun_stale else len(stale),
                log_paths=log_paths, versions=versions if rerun_stale else None)


# -- execution -----------------------------------------------------------------------------
def _init_worker(parent_pid: int | None = None):
    """Worker process set-up: one BLAS thread, Ctrl-C handled by the parent only, and exit when
    the parent is gone (a killed sweep leaves no orphan burning a core)."""
    for k in BLAS_ENV:
        os.environ[k] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        def watch():
            while True:
                time.sleep(1.0)
                if os.getppid() != parent_pid:
                    os._exit(3)
        threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _pinned_env():
    """Set the BLAS thread variables to 1 (inherited by spawned workers); returns a restorer."""
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    for k in BLAS_ENV:
        os.environ[k] = "1"

    def restore():
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return restore


class _StopFlag:
    """SIGINT / SIGTERM set a flag (the loops poll it), so the stop never lands mid-write."""

    def __init__(self):
        self.event = threading.Event()
        self.saved = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.event.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt()  # a second Ctrl-C: stop now
        self.event.set()

    def __exit__(self, *exc):
        for sig, h in self.saved.items():
            signal.signal(sig, h)
        return False

    def is_set(self) -> bool:
        return self.event.is_set()


#: a claim lasts this long unless renewed; a live sweep renews every third of it
CLAIM_TTL_S = 120.0


class ClaimedChunks:
    """The plan's chunks handed out one at a time, each cut down to the tasks this sweep
    claimed in the store (:meth:`~experiments.sweeps.store.ResultsStore.claim`), so that two
    sweeps on one database share the work instead of both doing it. Only a window of chunks
    is claimed ahead of the workers; a killed sweep's claims expire after ``ttl_s`` (at once
    when it ran on this host).

    Tasks another sweep had claimed are passed and looked at again once this sweep's own
    queue is empty: every ``poll_s`` the passed tasks are claimed anew, so a task whose owner
    died (its claim expired or its process is gone) is taken over, until each is stored or
    ``ttl_s`` has passed with the queue empty (by then a dead owner's claims have expired;
    what is still claimed belongs to a sweep that renews its claims, that is, one that runs).
    """

    def __init__(self, chunks, store, *, ttl_s: float = CLAIM_TTL_S, owner: str | None = None,
                 versions: dict | None = None, poll_s: float | None = None):
        self.pending = list(chunks)
        self.store = store
        self.versions = versions   # Plan.versions: stale rows are claimable (--rerun-stale)
        self.ttl_s = float(ttl_s)
        self.poll_s = float(poll_s) if poll_s is not None else min(2.0, self.ttl_s / 10)
        self.owner = owner or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.passed: list[tuple[str, str, int]] = []   # tasks another sweep had claimed or done
        self._passed_chunks: list = []                 # (path, tasks) of those, to look at again
        self._renewed = time.monotonic()
        self._deadline = None     # when the queue ran out: stop looking at passed tasks after it
        self._next_poll = 0.0

    def _claim(self, path, tasks):
        keys = [(t.config_hash, t.estimator, int(t.seed)) for t in tasks]
        need = {k: ("runs",) + (("curves",) if getattr(t, "curve", False) else ())
                + (("nees_curves",) if getattr(t, "nees_curve", False) else ()) for t, k in zip(tasks, keys)}
        got = set(self.store.claim(keys, self.owner, self.ttl_s, need=need, versions=self.versions))
        return [t for t, k in zip(tasks, keys) if k in got], [t for t, k in zip(tasks, keys) if k not in got]

    def next(self):
        """(log path, claimed tasks) of the next chunk with a task left to this sweep, or None
        (for now: see :attr:`waiting`)."""
        while self.pending:
            path, tasks = self.pending.pop(0)
            mine, others = self._claim(path, tasks)
            self.passed += [t.key for t in others]
            if others:
                self._passed_chunks.append((path, others))
            if mine:
                return path, mine
        if not self._passed_chunks:
            return None
        now = time.monotonic()
        if self._deadline is None:
            self._deadline = now + self.ttl_s
        if now < self._next_poll:
            return None
        self._next_poll = now + self.poll_s
        done = self.store.finished_keys()
        if self.versions is not None:   # a stale row still stored is not done
            done -= self.store.stale_keys({t.config_hash for _, ts in self._passed_chunks for t in ts},
                                          self.versions)
        out, left = None, []
        for path, tasks in self._passed_chunks:
            tasks = [t for t in tasks if t.key not in done]
            if tasks and out is None:
                mine, tasks = self._claim(path, tasks)
                if mine:                 # taken over from a sweep that is gone
                    taken = {t.key for t in mine}
                    self.passed = [k for k in self.passed if k not in taken]
                    out = (path, mine)
            if tasks:
                left.append((path, tasks))
        self._passed_chunks = left
        return out

    @property
    def waiting(self) -> bool:
        """True while passed tasks are neither stored nor past the wait (more may be taken over)."""
        return bool(self._passed_chunks) and (self._deadline is None or time.monotonic() < self._deadline)

    def heartbeat(self) -> None:
        """Renew this sweep's claims once a third of their lifetime has passed."""
        if time.monotonic() - self._renewed > self.ttl_s / 3:
            self.store.renew_claims(self.owner, self.ttl_s)
            self._renewed = time.monotonic()

    def release(self) -> None:
        self.store.release_claims(self.owner)


def run_local(feeder: ClaimedChunks, workers: int, on_rows, *, kind="replay", options=None,
              code_version="unknown", stop=None):
    """Run the feeder's chunks in ``workers`` spawned processes, at most two chunks per worker in
    flight; ``on_rows(rows)`` for each finished chunk."""
    stop = stop or _StopFlag()
    restore = _pinned_env()
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=_init_worker, initargs=(os.getpid(),))
    pending = set()

    def fill():
        while len(pending) < 2 * workers and not stop.is_set():
            nxt = feeder.next()
            if nxt is None:
                return
            path, tasks = nxt
            pending.add(ex.submit(run_chunk, None if path is None else os.fspath(path), tasks, kind, options,
                                  code_version))
    try:
        fill()
        while (pending or feeder.waiting) and not stop.is_set():
            if pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            else:           # only tasks claimed by another sweep are left: look again
                done = ()
                time.sleep(min(0.5, feeder.poll_s))
            for fut in done:
                on_rows(fut.result())
            feeder.heartbeat()
            fill()
        if stop.is_set():
            raise SweepInterrupted()
    except BaseException:   # interrupted, or the store failed (a full disk): stop the workers now
        for p in list((getattr(ex, "_processes", None) or {}).values()):
            p.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        restore()
    ex.shutdown(wait=True)


def run_dask(feeder: ClaimedChunks, client, on_rows, *, kind="replay", options=None, code_version="unknown",
             stop=None):
    """Run the feeder's chunks on a dask.distributed cluster (two chunks per worker thread in
    flight); each log is scattered once to every worker."""
    from distributed import as_completed as dask_completed

    from lmkf_gym.lmkf.log import SensorLog
    stop = stop or _StopFlag()
    scattered = {}
    window = max(4, 2 * sum(client.nthreads().values()))
    futures = []

    def submit():
        nxt = feeder.next()
        if nxt is None:
            return None
        path, tasks = nxt
        p = None if path is None else os.fspath(path)
        if p is not None and p not in scattered:
            scattered[p] = client.scatter(SensorLog.load(p), broadcast=True)
        ref = None if p is None else scattered[p]
        fut = client.submit(run_chunk, ref, tasks, kind, options, code_version, pure=False)
        futures.append(fut)
        return fut

    first = [f for f in (submit() for _ in range(window)) if f is not None]
    ac = dask_completed(first)
    while (not ac.is_empty() or feeder.waiting) and not stop.is_set():
        batch = ac.next_batch(block=False) if not ac.is_empty() else []
        if not batch:
            time.sleep(0.2)
            if ac.is_empty():     # only tasks claimed by another sweep are left: look again
                nxt = submit()
                if nxt is not None:
                    ac.add(nxt)
        for fut in batch:
            on_rows(fut.result())
            nxt = submit()
            if nxt is not None:
                ac.add(nxt)
        feeder.heartbeat()
    if stop.is_set():
        client.cancel(futures)
        raise SweepInterrupted()


@dataclass
class Summary:
    n_total: int
    n_skipped: int
    n_ok: int = 0
    n_failed: int = 0
    wall_s: float = 0.0
    replay_s: float = 0.0
    log_s: float = 0.0
    interrupted: bool = False
    errors: dict = field(default_factory=dict)  # first error per estimator
    n_by_others: int = 0      # finished meanwhile by another sweep on the same database
    n_claimed: int = 0        # still claimed by another running sweep

    @property
    def n_pending(self) -> int:
        return self.n_total - self.n_skipped - self.n_ok - self.n_failed - self.n_by_others - self.n_claimed

    def lines(self) -> list[str]:
        out = [f"tasks: {self.n_total} planned, {self.n_skipped} already in the database, "
               f"{self.n_ok} ran ok, {self.n_failed} failed"
               + (f", {self.n_pending} left (interrupted; rerun the same command to resume)"
                  if self.interrupted else ""),
               *([f"shared: {self.n_by_others} done by another sweep on this database, {self.n_claimed} "
                  "still claimed by one (rerun the same command after it ends to check)"]
                 if self.n_by_others or self.n_claimed else []),
               f"time: {self.wall_s:.1f} s wall; replays {self.replay_s:.1f} s of worker time; "
               f"physics (log recording) {self.log_s:.1f} s"]
        for est, err in self.errors.items():
            out.append(f"  failed {est}: {err}")
        return out


def execute(plan: Plan, store, *, workers=1, client=None, kind="replay", options=None, progress=True,
            code_version=None, claim_ttl_s: float = CLAIM_TTL_S) -> Summary:
    """Run the pending tasks of ``plan`` that no other sweep has claimed, and store their rows
    as they finish (claims are released at the end, or expire if this process is killed)."""
    from tqdm import tqdm
    code_version = code_version or git_version()
    summary = Summary(plan.n_total, plan.n_skipped, log_s=plan.log_seconds)
    n_pending = sum(len(t) for _, t in plan.chunks)
    bar = tqdm(total=n_pending, unit="run", disable=not progress or n_pending == 0, dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 30.0, desc="sweep")
    t0 = time.perf_counter()

    def on_rows(rows):
        store.add_rows(rows, replace_stale=plan.versions is not None)
        for r in rows:
            if r["status"] == "ok":
                summary.n_ok += 1
            else:
                summary.n_failed += 1
                summary.errors.setdefault(r["estimator"], r["error"])
            summary.replay_s += float(r["runtime_s"])
        bar.update(len(rows))
        if summary.n_failed:
            bar.set_postfix(failed=summary.n_failed, refresh=False)

    feeder = ClaimedChunks(plan.chunks, store, ttl_s=claim_ttl_s, versions=plan.versions)
    try:
        with _StopFlag() as stop:
            if n_pending and client is not None:
                run_dask(feeder, client, on_rows, kind=kind, options=options, code_version=code_version,
                         stop=stop)
            elif n_pending:
                run_local(feeder, workers, on_rows, kind=kind, options=options, code_version=code_version,
                          stop=stop)
    except (SweepInterrupted, KeyboardInterrupt):
        summary.interrupted = True
    finally:
        bar.close()
        try:
            feeder.release()
        except StoreError:   # a full disk: the claims expire after their lease
            pass
        if feeder.passed:
            done = store.finished_keys()
            if plan.versions is not None:   # a stale row still stored is not done
                done -= store.stale_keys(plan.configs, plan.versions)
            summary.n_by_others = sum(k in done for k in feeder.passed)
            summary.n_claimed = len(feeder.passed) - summary.n_by_others
        summary.wall_s = time.perf_counter() - t0
    return summary


# -- CLI -----------------------------------------------------------------------------------
#: the seeds of a sweep are below this: the store keeps them as SQLite INTEGERs (signed 64 bit)
SEED_LIMIT = 2 ** 63


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="Monte-Carlo sweeps of the paper's simulation study (figs. 3-7)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", required=True, help=f"one of {', '.join(PRESETS)}")
    p.add_argument("--runs", type=int, default=50, help="noise seeds per cell (default 50)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--estimators", default=None,
                   help="comma-separated estimators (default: every one of lmkf.ESTIMATORS that builds a map)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    g.add_argument("--scheduler", default=None, help="dask.distributed scheduler address tcp://HOST:PORT")
    p.add_argument("--db", default="out/sweeps.db", help="SQLite results database (default out/sweeps.db)")
    p.add_argument("--out", type=output_dir, default="out/sweeps", help="directory for figures (default out/sweeps)")
    p.add_argument("--log-dir", type=output_dir, default="out/logs", help="cache of recorded physics logs (default out/logs)")
    p.add_argument("--log-source", default="mujoco", choices=logs_mod.SOURCES,
                   help="physics of the logs: mujoco (default), kinematic (Bailey's eq. 1 simulator), "
                        "tiny (a small kinematic test loop)")
    add_perception_arguments(p, per_cell=True)   # the same options and checks as compare
    p.add_argument("--scenario", type=scenario_arg, default=None,
                   help="run every cell on this path: a stored scenario name or a scenario .json path "
                        "(default: each cell's own; not with --log-source tiny)")
    p.add_argument("--wheelbase", type=float, default=1.0, help="wheelbase D in m (default 1.0)")
    p.add_argument("--nav-route-m", type=float, default=None,
                   help="route length of the nav preset's episodes in m (default 200)")
    p.add_argument("--pin-logs", action="store_true",
                   help="reuse the newest cached physics logs even if the simulator changed since")
    p.add_argument("--retry-failed", action="store_true", help="rerun rows stored as failed")
    p.add_argument("--rerun-stale", action="store_true",
                   help="rerun rows made by another version of their estimator's code (each old row "
                        "stays until its rerun's row replaces it; kept if the rerun fails)")
    p.add_argument("--no-figures", action="store_true", help="do not write the preset's figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--trajectories", default=None, metavar="DIR",
                   help="write the estimated and true trajectories (TUM) and final maps (CSV) of the runs "
                        "this sweep executes into DIR, as {config_hash}_{estimator}_seed{seed}_* "
                        "(lmkf.trajectory_io; checked before any work)")
    p.add_argument("--trajectory-seeds", type=int, default=1, metavar="N",
                   help="with --trajectories: only the first N seeds of each cell (default 1)")
    p.set_defaults(func=main)


def main(args, *, task: str = "replay", claim_ttl_s: float = CLAIM_TTL_S) -> int:
    """The ``sweep`` command. ``task`` is not a CLI option: the synthetic stand-in task
    (``"synthetic[:sleep=S,fail=NAME]"``) is for the test suite only, and writes only into a
    database of its own (``meta.content``)."""
    # 1. everything is checked before any work starts
    if args.preset not in PRESETS:
        raise ValueError(f"unknown preset {args.preset!r}; valid choices: {', '.join(PRESETS)}")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.first_seed < 0:
        raise ValueError(f"--first-seed must be >= 0, got {args.first_seed}")
    if args.first_seed + args.runs > SEED_LIMIT:
        raise ValueError(f"--first-seed {args.first_seed} with --runs {args.runs}: every run's seed must be below "
                         f"2**63 (the store keeps seeds as SQLite integers); valid: 0 .. {SEED_LIMIT - args.runs}")
    estimators = check_estimators(args.estimators.split(",") if args.estimators else all_estimators())
    kind, options = parse_task_kind(task)
    if getattr(args, "trajectories", None):
        from lmkf_gym.lmkf.trajectory_io import prepare_directory
        if args.trajectory_seeds < 1:
            raise ValueError(f"--trajectory-seeds must be >= 1, got {args.trajectory_seeds}")
        options = dict(options, trajectories=str(prepare_directory(args.trajectories).resolve()),
                       trajectory_seed_below=args.first_seed + args.trajectory_seeds)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if args.nav_route_m is not None and not args.nav_route_m > 0:
        raise ValueError(f"--nav-route-m must be > 0, got {args.nav_route_m}")
    if not args.wheelbase > 0:
        raise ValueError(f"--wheelbase must be > 0, got {args.wheelbase}")
    perception = perception_options(args)
    on_scenario = getattr(args, "scenario", None)
    if on_scenario is not None and args.log_source == "tiny":
        raise ValueError("--scenario: --log-source tiny drives its own fixed test loop; use mujoco or kinematic")
    cells = sweep_cells(args.preset, perception, on_scenario)
    check_plan_size(len(cells), args.runs, len(estimators))
    overridden = cells != preset_cells(args.preset)
    check_log_source(cells, args.log_source)   # before the database is opened
    for scenario in sorted({c.scenario for c in cells}):
        if args.log_source != "tiny":
            logs_mod.check_scenario(args.log_source, scenario)
    address = check_scheduler_address(args.scheduler) if args.scheduler else None
    for d in (args.out, args.log_dir):
        _check_writable_dir(d)
    try:
        store = open_store(args.db)
        try:
            store.require_content("synthetic" if kind == "synthetic" else "real")
        except StoreError:
            store.close()
            raise
    except StoreError as exc:
        raise ValueError(str(exc)) from None
    if any(c.kind == "nav" for c in cells):
        _check_nav_available()
    client = connect_scheduler(address) if address else None

    try:
        with store:
            plan = plan_sweep(args.preset, args.runs, estimators, store=store, log_dir=args.log_dir,
                              source=args.log_source, wheelbase_m=args.wheelbase, first_seed=args.first_seed,
                              retry_failed=args.retry_failed, rerun_stale=args.rerun_stale,
                              pin_logs=args.pin_logs, nav_route_m=args.nav_route_m, perception=perception,
                              scenario=on_scenario)
            where = f"dask at {address}" if client else f"{workers} local worker process(es)"
            print(f"sweep {args.preset}: {len(plan.configs)} configurations x {len(estimators)} estimators x "
                  f"{args.runs} runs = {plan.n_total} tasks; {plan.n_skipped} already stored; "
                  f"running {plan.n_total - plan.n_skipped} on {where}; db {args.db}", flush=True)
            started = time.time()
            summary = execute(plan, store, workers=workers, client=client, kind=kind, options=options,
                              progress=not args.no_progress, claim_ttl_s=claim_ttl_s)
            store.add_sweep(started_at=started, finished_at=time.time(), preset=args.preset,
                            argv=" ".join(sys.argv[1:]) if sys.argv else "", workers=where,
                            n_planned=plan.n_total, n_skipped=plan.n_skipped, n_ok=summary.n_ok,
                            n_failed=summary.n_failed, interrupted=int(summary.interrupted),
                            wall_s=summary.wall_s, replay_s=summary.replay_s, log_s=summary.log_s,
                            code_version=git_version())
            for line in summary.lines():
                print(line)
            if overridden and not args.no_figures:
                print("figures: not written (the preset's figures select cells by the preset's paths, speed "
                      "and noise, not by landmark source, association, clutter or misses)")
            elif not args.no_figures and not summary.interrupted:
                _write_figures(args.preset, store, args.out, estimators)
    finally:
        if client is not None:
            client.close()
    if summary.interrupted:
        return 130
    return 1 if summary.n_failed else 0


def _check_nav_available() -> None:
    try:
        from lmkf_gym.envs.car_nav import CarSlamNavEnv  # noqa: F401
        from lmkf_gym.experiments.navigation.episode import run_episode  # noqa: F401
    except ImportError as exc:
        raise ValueError(f"the nav preset needs the closed-loop navigation task (envs.SlamObservation); "
                         f"not available: {exc}") from None


def _check_writable_dir(d) -> None:
    path = Path(d)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create directory {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"directory {path} is not writable")


def _write_figures(preset, store, out, estimators) -> None:
    try:
        from lmkf_gym.experiments.analysis import figures
    except ImportError:
        return
    for name, fig in figures.figures_for_preset(preset, store, estimators=estimators):
        path = Path(out) / f"{name}.png"
        fig.savefig(path, dpi=120)
        print(f"figure {path}")
