"""The perception cells of the sweeps: unknown ids, and landmarks from the lidar.

A cell of the ``perception`` preset (:mod:`experiments.sweeps.presets`) has a landmark source
and an association mode:

``oracle`` + known ids
    the ordinary replay (:func:`experiments.sweeps.tasks.replay_task`);
``oracle`` + unknown ids
    the same noisy log (same seed, same numbers), the filter with ``known_association=False``
    (gated nearest neighbour on the NIS, Bailey's gates);
``lidar`` + unknown ids
    the same odometry and compass noise, the detections from the tree extractor on the noisy
    recorded scans (:func:`envs.lidar_log.lidar_log`), the filter assuming the detection
    noise measured for the extractor (:func:`lmkf.perception.lidar_detection_sigmas`).

Every run is wrapped in :class:`lmkf.perception.audit.AuditedEstimator`; its row adds
``misassociation_rate``, ``false_fused`` (false detections fused into a mapped landmark) and
``map_to_true`` (landmarks in the map / true landmarks detected at least once). The clean
scans of a log are recorded once beside it (``<log dir>/scans/<log>.npz``) by driving the same route
again with the lidar on; the true poses are checked equal to the log's, so the runs stay
paired with the oracle ones.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sqlite3
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.cli.args import output_dir
from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.sweeps.log_cache import RECORD_NOISE, LogKey
from lmkf_gym.experiments.sweeps.presets import preset_cells as cells_of
from lmkf_gym.experiments.sweeps.store import open_store
from lmkf_gym.experiments.sweeps.tasks import config_record, replay_row, run_spec, with_perception_mode
from lmkf_gym.lmkf.perception import lidar_detection_sigmas
from lmkf_gym.lmkf.perception.audit import AuditedEstimator
from lmkf_gym.lmkf.replay import build_estimator, replay

_SCANS: dict[str, tuple] = {}


def scans_path(log_path) -> Path:
    """``<log dir>/scans/<log name>.npz`` (a folder of its own: the log cache globs its .npz)."""
    p = Path(log_path)
    return p.parent / "scans" / p.name


def record_scans(log, scenario: str, speed_mps: float, wheelbase_m: float = 1.0):
    """(scan_steps, scans): drive the log's route again (waypoint follower on the true pose, the
    recording of :func:`experiments.sweeps.log_cache.record`) with the lidar on, keep the clean scan
    of every observation epoch, and check the true poses against the log's."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs.car_sensors import CarSensorsEnv
    import lmkf_gym.models as models

    scn = models.load_scenario(scenario)
    driver = WaypointFollower(scn.waypoints, speed_mps)
    env = CarSensorsEnv(scenario, RECORD_NOISE, wheelbase_m=wheelbase_m, lidar=True, max_detections=256)
    _, info = env.reset(seed=0)
    obs_steps = set(np.asarray(log.obs_steps).tolist())
    steps, scans = [], []
    try:
        for k in range(log.n_steps):
            rd = env.clean_readings
            if not np.allclose(rd.pose, log.true_pose[k], atol=1e-9, rtol=0):
                raise RuntimeError(f"re-driving {scenario!r} at {speed_mps} m/s departs from the log at step {k}")
            if k in obs_steps:
                steps.append(k)
                scans.append(rd.scan.copy())
            if k + 1 >= log.n_steps:
                break
            a = driver.act(info["true_pose"], env.dt)
            _, _, _, _, info = env.step(np.asarray(a, dtype=float))
    finally:
        env.close()
    return np.array(steps, dtype=np.int64), np.array(scans, dtype=float)


def get_scans(log_path, log, scenario: str, speed_mps: float, wheelbase_m: float = 1.0):
    """The cached clean scans of a log (recorded beside it on first use)."""
    p = scans_path(log_path)
    if not p.exists():
        t0 = time.perf_counter()
        steps, scans = record_scans(log, scenario, speed_mps, wheelbase_m)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = os.fspath(p) + ".tmp.npz"
        np.savez_compressed(tmp, scan_steps=steps, scans=scans, record_seconds=time.perf_counter() - t0)
        os.replace(tmp, p)
    return load_scans(p)


def load_scans(path):
    key = os.fspath(path)
    if key not in _SCANS:
        with np.load(key) as f:
            _SCANS[key] = (f["scan_steps"], f["scans"])
    return _SCANS[key]


def perception_task(log, task, log_ref, *, trajectories=None, trajectory_seed_below=None) -> dict:
    """One run of a perception cell (see the module docstring): a row of metrics, with the
    curves and trajectories the task asks for (:func:`experiments.sweeps.tasks.replay_row`)."""
    # deferred: the envs package loads gymnasium and mujoco, kept out of the command's parser
    from lmkf_gym.envs.lidar_log import lidar_log
    from lmkf_gym.envs.sensor_noise import with_noise
    base, overrides = run_spec(task)
    t0 = time.perf_counter()
    noisy = with_noise(log, task.noise, int(task.seed))
    overrides = dict(overrides, known_association=bool(task.known_association))
    if task.landmarks == "lidar":
        steps, scans = load_scans(scans_path(log_ref))
        noisy = lidar_log(noisy, steps, scans, task.noise, int(task.seed))
        overrides.update(lidar_detection_sigmas(task.noise))
    est = AuditedEstimator(build_estimator(base, noisy, task.noise, overrides))
    result = replay(noisy, est)
    runtime = time.perf_counter() - t0
    metrics = dict(result.summary())
    seen = np.unique(noisy.det_id[noisy.det_id >= 0]).shape[0]
    metrics.update(misassociation_rate=est.misassociation_rate, false_fused=float(est.audit["false_fused"]),
                   attributed=float(est.audit["attributed"]), true_seen=float(seen),
                   map_to_true=float(result.metrics["landmarks"]) / seen if seen else float("nan"),
                   detections=float(noisy.det_id.shape[0]),
                   false_detections=float(np.sum(noisy.det_id < 0)))
    return replay_row(noisy, task, result, metrics, runtime, trajectories=trajectories,
                      trajectory_seed_below=trajectory_seed_below)


# -- summary and figure ---------------------------------------------------------------------
MODE_LABELS = {"mujoco": "oracle, known ids", "mujoco/oracle-unknown-ids": "oracle, unknown ids",
               "mujoco/lidar-unknown-ids": "lidar, unknown ids"}
SUMMARY_KEYS = ("rmse_position_m", "rmse_landmarks_m", "nees_mean", "misassociation_rate", "map_to_true",
                "false_fused", "detections")


#: the configuration columns that place a stored configuration on a cell (with its mode, log_source)
_CELL_COLUMNS = ("scenario", "speed_mps", "log_source", "sigma_v_mps", "sigma_G_deg", "sigma_theta_deg", "sigma_r_m",
                 "sigma_phi_deg", "compass_bias_deg", "hard_iron_x", "hard_iron_y", "p_miss", "clutter_per_epoch")


def _cell_keys(cells) -> set:
    """The :data:`_CELL_COLUMNS` values a sweep stores for each of ``cells`` (mujoco logs)."""
    keys = set()
    for c in cells:
        rec = config_record(LogKey("mujoco", c.scenario, c.speed_mps, 1.0), "", 0, c.noise)
        rec = with_perception_mode(rec, c.landmarks, c.known_association)
        keys.add(tuple(rec[k] for k in _CELL_COLUMNS))
    return keys


def load_rows(db_path, preset_cells=None) -> list[dict]:
    """Finished runs of the perception cells in a sweep database: one dict per run with the
    cell (scenario, speed, sigma_theta_deg, mode) and its metrics.

    Only the configurations of ``preset_cells`` (default: the ``perception`` preset's) count, each
    in its own mode: rows of other sweeps in the same database (other noise, or ``sweep
    --unknown-association --clutter 1`` on the same cells) are left out, not pooled."""
    wanted = _cell_keys(cells_of("perception") if preset_cells is None else preset_cells)
    with open_store(db_path, readonly=True) as st:   # the rows' checksums (ChecksumError names a changed row)
        st.verify(("configs", "runs"))
    con = sqlite3.connect(f"file:{os.fspath(db_path)}?mode=ro", uri=True)
    q = (f"SELECT r.estimator, r.seed, r.status, r.metrics_json, {', '.join('c.' + k for k in _CELL_COLUMNS)}, "
         "c.config_json FROM runs r JOIN configs c USING (config_hash) "
         f"WHERE c.log_source IN ({', '.join('?' * len(MODE_LABELS))})")
    rows = []
    for est, seed, status, mj, *cell, cj in con.execute(q, tuple(MODE_LABELS)):
        if tuple(cell) not in wanted:
            continue
        c = dict(zip(_CELL_COLUMNS, cell))
        cfg = json.loads(cj)
        rows.append(dict(estimator=est, seed=int(seed), status=status, scenario=c["scenario"],
                         speed_mps=float(c["speed_mps"]), sigma_deg=round(float(cfg["sigma_theta_deg"]), 6),
                         mode=MODE_LABELS[c["log_source"]], metrics=json.loads(mj) if mj else {}))
    con.close()
    return rows


def summary(rows) -> list[dict]:
    """Per cell and estimator: runs (paired seeds complete in all three modes only), and the
    median and mean of each metric of :data:`SUMMARY_KEYS`."""
    ok = [r for r in rows if r["status"] == "ok"]
    # paired: keep the seeds that finished in all three modes of the cell for this estimator
    modes = defaultdict(set)
    for r in ok:
        modes[(r["scenario"], r["speed_mps"], r["sigma_deg"], r["estimator"], r["seed"])].add(r["mode"])
    full = {k for k, m in modes.items() if len(m) == len(MODE_LABELS)}
    groups = defaultdict(list)
    for r in ok:
        if (r["scenario"], r["speed_mps"], r["sigma_deg"], r["estimator"], r["seed"]) in full:
            groups[(r["scenario"], r["speed_mps"], r["sigma_deg"], r["mode"], r["estimator"])].append(r["metrics"])
    out = []
    for (sc, v, sig, mode, est), ms in sorted(groups.items()):
        row = dict(scenario=sc, speed_mps=v, sigma_deg=sig, mode=mode, estimator=est, runs=len(ms))
        for k in SUMMARY_KEYS:
            vals = np.array([m.get(k, np.nan) for m in ms], dtype=float)
            row[f"{k}_median"] = float(np.nanmedian(vals)) if np.any(np.isfinite(vals)) else float("nan")
            row[f"{k}_mean"] = float(np.nanmean(vals)) if np.any(np.isfinite(vals)) else float("nan")
        out.append(row)
    return out


def figure_perception(summary_rows, metric: str = "rmse_position_m"):
    """Median ``metric`` per estimator in each perception mode, one panel per cell (path x
    speed x sigma); log scale. Returns a matplotlib Figure."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    cells = sorted({(r["scenario"], r["speed_mps"], r["sigma_deg"]) for r in summary_rows})
    ests = sorted({r["estimator"] for r in summary_rows})
    modes = list(MODE_LABELS.values())
    ncol = 4
    nrow = max(1, math.ceil(len(cells) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False, sharey=True)
    colours = ("tab:blue", "tab:orange", "tab:green")
    by = {(r["scenario"], r["speed_mps"], r["sigma_deg"], r["mode"], r["estimator"]): r for r in summary_rows}
    for ax, cell in zip(axes.ravel(), cells):
        x = np.arange(len(ests))
        n_runs = set()
        for i, (mode, col) in enumerate(zip(modes, colours)):
            vals = [by.get((*cell, mode, e), {}).get(f"{metric}_median", np.nan) for e in ests]
            n_runs |= {by[(*cell, mode, e)]["runs"] for e in ests if (*cell, mode, e) in by}
            ax.bar(x + (i - 1) * 0.27, vals, 0.27, color=col, label=mode)
        ax.set_yscale("log")
        ax.set_xticks(x, ests, rotation=60, fontsize=7)
        runs = f"{min(n_runs)}-{max(n_runs)}" if n_runs and min(n_runs) != max(n_runs) else (
            str(next(iter(n_runs))) if n_runs else "0")
        ax.set_title(f"{cell[0]}, {cell[1]:g} m/s, {cell[2]:g} deg ({runs} runs)", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes.ravel()[len(cells):]:
        ax.axis("off")
    axes[0, 0].set_ylabel(f"median {metric}")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _cell(v: float, spec: str = ".2f") -> str:
    """A table cell: ``v`` formatted, or "-" where the rows give no finite value."""
    return format(v, spec) if np.isfinite(v) else "-"


def format_summary(summary_rows) -> str:
    """A markdown table of the summary."""
    head = ("| path | v m/s | sigma deg | estimator | runs | RMSE m (oracle, known / oracle, unknown / lidar, unknown) "
            "| landmark RMSE m | NEES | mis-association | map / true |")
    lines = [head, "|" + "---|" * 10]
    by = {}
    for r in summary_rows:
        by.setdefault((r["scenario"], r["speed_mps"], r["sigma_deg"], r["estimator"]), {})[r["mode"]] = r
    for (sc, v, sig, est), m in sorted(by.items()):
        get = lambda mode, k: m.get(mode, {}).get(k, float("nan"))  # noqa: E731
        modes = list(MODE_LABELS.values())
        runs = min(m[x]["runs"] for x in m)
        lines.append(
            f"| {sc} | {v:g} | {sig:g} | {est} | {runs} | "
            + " / ".join(_cell(get(x, "rmse_position_m_median")) for x in modes) + " | "
            + " / ".join(_cell(get(x, "rmse_landmarks_m_median")) for x in modes) + " | "
            + " / ".join(_cell(get(x, "nees_mean_median"), ".1f") for x in modes) + " | "
            + " / ".join(_cell(get(x, "misassociation_rate_mean"), ".3f") for x in modes[1:]) + " | "
            + " / ".join(_cell(get(x, "map_to_true_mean")) for x in modes[1:]) + " |")
    return "\n".join(lines)


#: the oracle study's comparisons re-checked here: (numerator, denominator) of the paired RMSE ratio
CLAIMS = (("ekf", "lmkf"), ("ickf", "lmkf"), ("unfs", "lmkf"), ("ckf", "lmkf"), ("ekf_compass", "lmkf"),
          ("lmkf_nosteer", "lmkf"), ("lmkf_corr", "lmkf"), ("isam2", "lmkf"))


def _paired(rows):
    """{(path, v, sigma, estimator, seed): {mode: metrics}} for seeds finished in all three modes."""
    by = {}
    for r in rows:
        if r["status"] == "ok":
            by.setdefault((r["scenario"], r["speed_mps"], r["sigma_deg"], r["estimator"], r["seed"]), {})[r["mode"]] = \
                r["metrics"]
    return {k: v for k, v in by.items() if len(v) == len(MODE_LABELS)}


def format_claims(rows) -> str:
    """Markdown: for each comparison of :data:`CLAIMS` and each mode, the median over the cells of
    a path of the per-cell median paired RMSE ratio, and in how many cells it is below 1; then,
    per estimator and mode, the median RMSE over cells, the mean mis-association rate and
    map / true, and the median NEES at 5 deg."""
    full = _paired(rows)
    cells = sorted({k[:3] for k in full})
    seeds = sorted({k[4] for k in full})
    modes = list(MODE_LABELS.values())

    def ratio(a, b, mode, cell):
        r = [full[(*cell, a, s)][mode]["rmse_position_m"] / full[(*cell, b, s)][mode]["rmse_position_m"]
             for s in seeds if (*cell, a, s) in full and (*cell, b, s) in full]
        return float(np.median(r)) if r else float("nan")

    out = ["| paired RMSE ratio | path | " + " | ".join(modes) + " |", "|---|---|" + "---|" * len(modes)]
    for a, b in CLAIMS:
        for path in ("closed_loop", "open_loop"):
            cs = [c for c in cells if c[0] == path]
            parts = []
            for mode in modes:
                rs = [ratio(a, b, mode, c) for c in cs]
                rs = [x for x in rs if np.isfinite(x)]
                parts.append(f"{np.median(rs):.2f} ({sum(x < 1 for x in rs)}/{len(rs)} < 1)" if rs else "-")
            out.append(f"| {a} / {b} | {path} | " + " | ".join(parts) + " |")
    out += ["", "| estimator | median RMSE m (3 modes) | mis-association (unknown ids: oracle / lidar) "
            "| map / true (oracle / lidar) | median NEES at 5 deg (3 modes) |", "|---|---|---|---|---|"]
    ests = sorted({k[3] for k in full})
    missing_audit = False
    for e in ests:
        def agg(mode, key, fn, sel=lambda c: True):
            vals = [full[(*c, e, s)][mode].get(key, np.nan) for c in cells if sel(c) for s in seeds
                    if (*c, e, s) in full]
            vals = np.array(vals, dtype=float)
            return fn(vals[np.isfinite(vals)]) if np.any(np.isfinite(vals)) else float("nan")
        rm = " / ".join(_cell(agg(m, 'rmse_position_m', np.median)) for m in modes)
        mis_v = [agg(m, 'misassociation_rate', np.mean) for m in modes[1:]]
        missing_audit |= not any(np.isfinite(v) for v in mis_v)
        mis = " / ".join(_cell(v, ".3f") for v in mis_v)
        mt = " / ".join(_cell(agg(m, 'map_to_true', np.mean)) for m in modes[1:])
        ne = " / ".join(_cell(agg(m, 'nees_mean', np.median, lambda c: c[2] == 5), ".1f") for m in modes)
        out.append(f"| {e} | {rm} | {mis} | {mt} | {ne} |")
    n = {len([s for s in seeds if (*c, e, s) in full]) for c in cells for e in ests}
    if missing_audit:
        out += ["", "-: not in these rows (the association audit is not part of a row export, so a database "
                    "rebuilt by `lmkf-gym results import` lacks it)."]
    out.append("")
    out.append(f"{len(cells)} cells x {len(ests)} estimators; paired seeds per cell and estimator: "
               f"{min(n) if n else 0}-{max(n) if n else 0} (each in all three modes).")
    return "\n".join(out)


def main(argv=None) -> int:
    """``python -m experiments.sweeps.perception_cells --db DB --out DIR``: the summary table
    (markdown) and the figure of the perception cells of a sweep database."""
    p = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    p.add_argument("--db", required=True)
    p.add_argument("--out", type=output_dir, required=True, help="directory for perception_rmse.png, perception_summary.md/.json")
    p.add_argument("--figure-name", default="perception_rmse.png")
    args = p.parse_args(argv)
    rows = summary(load_rows(args.db))
    os.makedirs(args.out, exist_ok=True)
    fig = figure_perception(rows)
    fig.savefig(Path(args.out) / args.figure_name, dpi=110)
    raw = load_rows(args.db)
    (Path(args.out) / "perception_summary.md").write_text(format_claims(raw) + "\n\n" + format_summary(rows) + "\n")
    # strict JSON: a metric a cell lacks is null, not NaN
    (Path(args.out) / "perception_summary.json").write_text(json.dumps(jsonable(rows), indent=0, allow_nan=False))
    print(f"{len(rows)} rows; {Path(args.out) / args.figure_name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
