"""Running a sweep's plan: local worker processes or a dask.distributed cluster.

:func:`execute` hands the plan's chunks (:class:`~experiments.sweeps.plan.Plan`) out one at a
time, each cut down to the tasks this sweep claimed in the store (:class:`ClaimedChunks`, so that
two sweeps on one database share the work), runs them with :func:`run_local` (spawned processes,
BLAS pinned to one thread each) or :func:`run_dask`, and stores each chunk's rows as it finishes.
SIGINT and SIGTERM stop the loops between chunks (:class:`SweepInterrupted`): every finished row
is kept and a rerun resumes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

from lmkf_gym.experiments.sweeps import log_cache as logs_mod
from lmkf_gym.experiments.sweeps.plan import Plan
from lmkf_gym.experiments.sweeps.store import StoreError
from lmkf_gym.experiments.sweeps.worker import run_chunk
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.progress import progress_bar

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
            "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


class SweepInterrupted(Exception):
    """Raised after Ctrl-C once the worker processes are stopped (rows so far are stored)."""


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A dask.distributed Client on ``address`` (ValueError if dask is missing or unreachable)."""
    try:
        from distributed import Client  # optional extra: dask (lmkf-gym[dist])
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
    from distributed import as_completed as dask_completed  # optional extra: dask (lmkf-gym[dist])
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
    code_version = code_version or git_version()
    summary = Summary(plan.n_total, plan.n_skipped, log_s=plan.log_seconds)
    n_pending = sum(len(t) for _, t in plan.chunks)
    bar = progress_bar(total=n_pending, unit="run", disable=not progress or n_pending == 0, dynamic_ncols=True,
                       mininterval=0.5 if sys.stderr.isatty() else 30.0, desc="sweep")   # a log: a line per 30 s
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
