"""``lmkf-gym sweep``: Monte-Carlo sweeps of the paper's simulation study, resumable.

    lmkf-gym sweep --preset fig4 --runs 50 [--estimators lmkf,ekf,...] [--workers N]
                   [--scheduler tcp://HOST:PORT] [--db out/sweeps.db] [--out out/sweeps]
                   [--landmarks oracle|lidar] [--unknown-association] [--clutter N] [--p-miss P]
                   [--scenario NAME|PATH.json]

Each preset (:mod:`experiments.sweeps.presets`) is a grid of cells (path, speed, noise); every
estimator runs on every cell with the seeds 0..runs-1 (paired: the same seed is the same noise
sequence for every estimator). A physics log is recorded once per path and speed
(:mod:`experiments.sweeps.log_cache`) and replayed with the noise of each seed (:mod:`experiments.sweeps.tasks`).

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
import os
import re
import sys
import time
from pathlib import Path

from lmkf_gym.experiments.cli.args import add_perception_arguments, output_dir, perception_options, scenario_arg
from lmkf_gym.experiments.sweeps import log_cache as logs_mod
from lmkf_gym.experiments.sweeps.executors import CLAIM_TTL_S, connect_scheduler, execute, git_version
from lmkf_gym.experiments.sweeps.plan import check_log_source, check_plan_size, plan_sweep, sweep_cells
from lmkf_gym.experiments.sweeps.presets import PRESETS, preset_cells
from lmkf_gym.experiments.sweeps.store import StoreError, open_store
from lmkf_gym.experiments.sweeps.tasks import parse_task_kind
from lmkf_gym.lmkf.registry import check_names, slam_estimators
from lmkf_gym.lmkf.trajectory_io import prepare_directory

_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ws|wss|ucx)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")


def check_scheduler_address(address: str) -> str:
    """``[scheme://]host:port`` with a port in 1..65535; ValueError naming the problem."""
    m = _ADDRESS.match(address.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"malformed scheduler address {address!r}; expected [tcp://]HOST:PORT, "
                         "e.g. tcp://10.0.0.5:8786")
    return address.strip() if m.group(1) else f"tcp://{address.strip()}"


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
    estimators = check_names(args.estimators, field="--estimators") if args.estimators else slam_estimators()
    kind, options = parse_task_kind(task)
    if getattr(args, "trajectories", None):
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


def _check_writable_dir(d) -> None:
    path = Path(d)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create directory {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"directory {path} is not writable")


def _write_figures(preset, store, out, estimators) -> None:
    from lmkf_gym.experiments.analysis import figures  # deferred: loads matplotlib, kept out of the parser
    for name, fig in figures.figures_for_preset(preset, store, estimators=estimators):
        path = Path(out) / f"{name}.png"
        fig.savefig(path, dpi=120)
        print(f"figure {path}")
