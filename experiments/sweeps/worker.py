"""The worker's entry point: run a chunk of a sweep's tasks on one log.

:func:`run_chunk` picks each task's function (a replay, :func:`experiments.sweeps.tasks.replay_task`;
a perception cell, :func:`experiments.sweeps.perception_cells.perception_task`; a closed-loop episode,
:func:`experiments.sweeps.tasks.nav_task`); an exception becomes a ``failed`` row with the
error's summary, so one crash never stops a sweep.
"""

from __future__ import annotations

import os
import time
import traceback

from lmkf_gym.experiments.sweeps.log_cache import load_cached
from lmkf_gym.experiments.sweeps.perception_cells import perception_task
from lmkf_gym.experiments.sweeps.tasks import estimator_version, nav_task, replay_task, synthetic_task
from lmkf_gym.lmkf.log import SensorLog


def error_summary(exc: BaseException) -> str:
    """'Type: message (at file:line in function)' of an exception, at most 500 characters."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"[:500]


def _safe_version(name: str) -> str:
    try:
        return estimator_version(name)
    except Exception:  # noqa: BLE001 - unknown in tests with synthetic estimators
        return "unknown"


def run_chunk(log_ref, tasks, kind: str = "replay", options=None, code_version: str = "unknown"):
    """Worker entry: run ``tasks`` on one log (a path, loaded once per process, or a SensorLog).

    Returns one row per task (dicts for :meth:`experiments.sweeps.store.ResultsStore.add_rows`).
    """
    options = options or {}
    rows = []
    try:
        log = log_ref if (log_ref is None or isinstance(log_ref, SensorLog)) else load_cached(log_ref)
        load_error = None
    except Exception as exc:  # noqa: BLE001 - stored as failed rows
        log, load_error = None, error_summary(exc)
    for task in tasks:
        base = dict(config_hash=task.config_hash, estimator=task.estimator, seed=int(task.seed),
                    code_version=code_version, estimator_version=_safe_version(task.estimator))
        t0 = time.perf_counter()
        c0 = time.process_time()
        if load_error is not None:
            rows.append(dict(base, status="failed", error=load_error, runtime_s=0.0, metrics={}))
            continue
        fn = synthetic_task if kind == "synthetic" else nav_task if task.kind == "nav" else replay_task
        try:
            perceived = task.landmarks != "oracle" or not task.known_association
            if kind != "synthetic" and task.kind != "nav" and perceived:
                out = perception_task(log, task, log_ref, **options)
            else:
                out = fn(log, task, **options)
            # CPU seconds of the task in this process: the compute budget without contention
            out["metrics"]["task_cpu_s"] = time.process_time() - c0
            rows.append(dict(base, status="ok", error=None, **out))
        except Exception as exc:  # noqa: BLE001 - a crash is a failed row; the sweep goes on
            rows.append(dict(base, status="failed", error=error_summary(exc),
                             runtime_s=time.perf_counter() - t0, metrics={}))
    return rows
