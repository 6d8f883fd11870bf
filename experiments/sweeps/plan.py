"""Planning a sweep: the cells of a preset, their logs and configurations, the pending tasks.

:func:`plan_sweep` records or loads the physics log of each path and speed
(:mod:`experiments.sweeps.log_cache`), registers each cell's configuration in the store
(:mod:`experiments.sweeps.store`) and lists the tasks not finished yet, in chunks of one
configuration and one seed (:class:`Plan`); :mod:`experiments.sweeps.executors` runs them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lmkf_gym.experiments.sweeps import log_cache as logs_mod, perception_cells
from lmkf_gym.experiments.sweeps.presets import NAV_ROUTE_M, preset_cells, with_perception, with_scenario
from lmkf_gym.experiments.sweeps.tasks import Task, config_hash, config_record, estimator_version, with_perception_mode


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
                perception_cells.get_scans(log_paths[key], logs_mod.load_cached(log_paths[key]), key.scenario, key.speed_mps,
                          key.wheelbase_m)
        h = config_hash(rec)
        configs[h] = rec
        prev = per_config.get(h)
        per_config[h] = (key, c.noise, c.curve or (prev is not None and prev[2]), None, mode,
                         c.nees_curve or (prev is not None and prev[5]))
    if nav_cells:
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
