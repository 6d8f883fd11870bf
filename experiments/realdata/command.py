"""``lmkf-gym victoria-park``: every estimator on the real Victoria Park data against GPS
(the paper's Table 2).

Each estimator runs over the log of :mod:`lmkf.datasets.victoria_park` with unknown data association
(``known_association=False``; detections carry id -1; Bailey's gated nearest neighbour on the
NIS with the gates ``--gate-reject`` / ``--gate-augment``), the car's wheelbase (2.83 m) and
the laser lever arm (0.95 m ahead of the front axle, 0.50 m left) in the observation model,
and the same initial pose (from GPS). Call order per step (lmkf.estimator): update with the
scan of the step, record the estimate at t[k], predict over dt[k] (:func:`lmkf.replay`).

Detections: only ranges up to ``--max-range`` (default 30 m) are passed to the filters; the
trunk diameter is not used. Errors are the distance between GPS and the estimate of the GPS
point (``--gps-point``, default the laser position, which fits GPS best) at the GPS steps,
excluding the fixes flagged as jumps by :func:`lmkf.datasets.victoria_park.flag_gps_outliers`.
RMSE = sqrt(mean e^2) (= ATE with no alignment, ``ate_none_m``); MAE = max |e| (the paper's
"maximum absolute error", ``max_position_error_m``); ``ate_se2_m`` is the ATE after the best
rigid fit of the whole track to GPS (:func:`aligned_errors`); ``rpe_10m_dist_m`` the relative
error of the distance travelled over 10 m stretches of GPS (:func:`lmkf.metrics.rpe_point_distance`:
GPS has no heading). All from :mod:`lmkf.metrics`. ``isam2`` rows also carry ``batch_*``:
the smoother's batch optimum of the whole run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.cli.args import output_dir, positive_float, positive_int
from lmkf_gym.lmkf import metrics as M, trajectory_io as T
from lmkf_gym.lmkf.datasets import victoria_park as vp
from lmkf_gym.lmkf.datasets.victoria_park import point_at
from lmkf_gym.lmkf.metrics import ate, position_errors
from lmkf_gym.lmkf.trajectory_io import prepare_directory

# the paper's Table 2 (a part of the run, 620 scans; MATLAB): RMSE m, MAE m, time s
PAPER_TABLE2 = {
    "ekf": (2.58, 4.41, 52.56),
    "unfs": (2.10, 3.92, 92.88),
    "ickf": (2.33, 4.20, 70.66),
    "lmkf": (1.20, 3.46, 45.43),
}

#: Noise the filters assume on this car (the same for every filter). Physical reasons:
#: sigma_v covers the encoder's slip and scale error (a few %) at ~2.6 m/s; sigma_G the
#: steering sensor's bias (~0.3 deg, measured by the heading smoother) and the unmodelled
#: understeer/slip on turns; sigma_r and sigma_phi the tree detector (trunks are not
#: cylinders seen by a 0.5 deg laser: the centre is uncertain by a fraction of a diameter).
#: sigma_theta (LMKF, LMKF-corr, EKF+compass): the derived heading's error is 3.1 deg RMS at
#: held-out GPS windows but reaches ~5 deg in the longest GPS gaps and is correlated over tens
#: of seconds, while the filters take it as white noise; they are given that 5 deg bound.
DEFAULT_NOISE = dict(sigma_v_mps=1.0, sigma_G_deg=5.0, sigma_r_m=0.5, sigma_phi_deg=2.0,
                     sigma_theta_deg=5.0)


@dataclass
class RunOutput:
    """One estimator's run: poses at every step, runtime, final map, counters."""

    name: str
    poses: np.ndarray          # (K, 3) estimate at t[k] (after the update of step k)
    runtime_s: float
    landmarks: np.ndarray      # (n, 2)
    stats: dict
    error: str | None = None
    map_ids: np.ndarray | None = None
    map_covs: np.ndarray | None = None
    smoothed_poses: np.ndarray | None = None   # a smoother's batch optimum (isam2)


def make_estimator(name: str, log, *, sigma_v_mps, sigma_G_rad, sigma_r_m, sigma_phi_rad,
                   sigma_theta_rad, gate_reject, gate_augment):
    """Build estimator ``name`` for the Victoria Park log (unknown association, car geometry)."""
    return lmkf.build(name, wheelbase_m=log.wheelbase_m, sensor_offset_m=tuple(log.sensor_offset_m),
                      initial_pose=tuple(log.meta["initial_pose"]), known_association=False,
                      sigma_v_mps=sigma_v_mps, sigma_G_rad=sigma_G_rad, sigma_r_m=sigma_r_m,
                      sigma_phi_rad=sigma_phi_rad, sigma_theta_rad=sigma_theta_rad,
                      gate_reject=gate_reject, gate_augment=gate_augment)


def replay_log(log, *, max_range_m=30.0, heading_at_scans_only=False):
    """The log as an estimator sees it: detections beyond ``max_range_m`` removed, and with
    ``heading_at_scans_only`` the heading NaN except at the scan steps (for a filter that
    *fuses* it as a measurement, ``ekf_compass``)."""
    keep = log.det_range <= max_range_m
    heading = log.heading
    if heading_at_scans_only:
        heading = np.full_like(log.heading, np.nan)
        heading[log.obs_steps] = log.heading[log.obs_steps]
    return replace(log, det_step=log.det_step[keep], det_range=log.det_range[keep],
                               det_bearing=log.det_bearing[keep], det_id=log.det_id[keep],
                               heading=heading)


def run_estimator(log, estimator, *, max_range_m=30.0, name=None,
                  heading_at_scans_only=False, progress=False) -> RunOutput:
    """Run ``estimator`` over ``log`` with :func:`lmkf.replay` (update at the scan of a step,
    record the estimate at t[k], predict over dt[k]) and time the filter loop.

    A filter that raises on real data is reported in ``RunOutput.error`` (poses NaN), not
    hidden and not fatal for the other estimators.
    """
    name = name or getattr(estimator, "name", "?")
    rlog = replay_log(log, max_range_m=max_range_m, heading_at_scans_only=heading_at_scans_only)
    try:
        result = lmkf.replay(rlog, estimator, progress=progress)
    except Exception as exc:  # a filter that fails on real data is reported, not hidden
        stats = estimator.stats.as_dict() if hasattr(estimator, "stats") else {}
        return RunOutput(name=name, poses=np.full((log.n_steps, 3), np.nan), runtime_s=float("nan"),
                         landmarks=np.zeros((0, 2)), stats=stats, error=f"{type(exc).__name__}: {exc}")
    poses = np.asarray(result.pose, dtype=float)
    err = None
    if not np.all(np.isfinite(poses)):
        err = f"non-finite pose from step {int(np.argmax(~np.all(np.isfinite(poses), axis=1)))}"
    lm = np.asarray(result.map_means, dtype=float).reshape(-1, 2)
    extra = dict(map_ids=np.asarray(result.map_ids), map_covs=np.asarray(result.map_covs),
                 smoothed_poses=result.smoothed_pose)
    return RunOutput(name=name, poses=poses, runtime_s=float(result.runtime_s), landmarks=lm,
                     stats=dict(result.stats), error=err, **extra)


def _gps_track(log, poses):
    """(estimated GPS point, GPS fix) at the unflagged fixes, (n, 2) each."""
    used = np.ones(log.ref_step.shape[0], dtype=bool)
    used[np.asarray(log.meta.get("ref_flagged", []), dtype=np.int64)] = False
    est = point_at(poses[log.ref_step], tuple(log.meta["gps_offset_m"]))
    return est[used], log.ref_xy[used], used


def gps_errors(log, poses) -> tuple[np.ndarray, np.ndarray]:
    """(errors at the unflagged GPS fixes (m), mask of the fixes used) for poses (K, 3)."""
    est, gps, used = _gps_track(log, poses)
    return position_errors(est, gps), used


def aligned_errors(log, poses) -> np.ndarray:
    """Errors at the unflagged GPS fixes after the best rigid 2-D alignment of the whole track.

    The estimated GPS-point track is rotated and translated onto the GPS fixes by least
    squares (Umeyama/Kabsch without scale: the absolute trajectory error of Sturm et al.
    2012). This removes the error of the map frame itself, which the initial pose fixes:
    an initial heading error of 0.01 rad alone rotates the whole run by 2 m at 200 m, and
    GPS gives the initial heading only to about +-0.02 rad (fits over the first 10-90 s
    give 0.043-0.095 rad). Filters that fuse the absolute derived heading (LMKF, EKF+compass)
    do not depend on it.
    """
    est, gps, _ = _gps_track(log, poses)
    if not np.all(np.isfinite(est)) or est.shape[0] < 3:
        return np.full(est.shape[0], np.nan)
    return ate(est, gps, "se2").errors


def summarise(log, out: RunOutput) -> dict:
    e, _ = gps_errors(log, out.poses)
    finite = np.isfinite(e)
    ok = out.error is None and finite.all() and e.size > 0
    ea = aligned_errors(log, out.poses) if ok else np.array([np.nan])
    nan = float("nan")
    row = {
        "estimator": out.name,
        "rmse_position_m": M.rmse(e) if ok else nan,
        "max_position_error_m": M.max_abs_error(e) if ok else nan,
        "ate_se2_m": M.rmse(ea) if ok else nan,
        "rpe_10m_dist_m": M.rpe_point_distance(*_gps_track(log, out.poses)[:2], 10.0).rmse if ok else nan,
        "runtime_s": out.runtime_s,
        "realtime_factor": (log.meta.get("odometry_span_s", log.duration_s) / out.runtime_s
                            if out.runtime_s > 0 else float("nan")),
        "landmarks": int(out.landmarks.shape[0]),
        "gps_fixes_used": int(e.size),
        "error": out.error,
    }
    if out.smoothed_poses is not None and ok:
        es, _ = gps_errors(log, out.smoothed_poses)
        row.update(batch_rmse_position_m=M.rmse(es), batch_max_position_error_m=M.max_abs_error(es),
                   batch_ate_se2_m=M.rmse(aligned_errors(log, out.smoothed_poses)))
    return row


def format_table(rows, log) -> str:
    """Table 2 with the paper's numbers beside ours."""
    lines = []
    span = log.meta.get("odometry_span_s", log.duration_s)
    lines.append(f"Victoria Park: {log.obs_steps.shape[0]} scans, {span:.1f} s of odometry, "
                 f"{rows[0]['gps_fixes_used'] if rows else 0} GPS fixes used "
                 f"({len(log.meta.get('ref_flagged', []))} flagged jumps excluded), "
                 f"GPS point: {log.meta['gps_point']}")
    head = (f"{'estimator':<15}{'RMSE m':>9}{'MAE m':>9}{'ATE se2':>9}{'RPE 10m':>9}{'time s':>9}{'x real':>9}"
            f"{'landm.':>8}   {'paper RMSE':>10}{'MAE':>6}{'time':>7}")
    lines += [head, "-" * len(head)]
    for r in rows:
        p = PAPER_TABLE2.get(r["estimator"])
        paper = f"   {p[0]:>10.2f}{p[1]:>6.2f}{p[2]:>7.2f}" if p else f"   {'-':>10}{'-':>6}{'-':>7}"
        lines.append(f"{r['estimator']:<15}{r['rmse_position_m']:>9.2f}{r['max_position_error_m']:>9.2f}"
                     f"{r['ate_se2_m']:>9.2f}{r['rpe_10m_dist_m']:>9.2f}{r['runtime_s']:>9.2f}{r['realtime_factor']:>9.0f}{r['landmarks']:>8d}{paper}")
        if r.get("error"):
            lines.append(f"    ! {r['error']}")
        if "batch_rmse_position_m" in r:
            lines.append(f"{'  batch optimum':<15}{r['batch_rmse_position_m']:>9.2f}{r['batch_max_position_error_m']:>9.2f}"
                         f"{r['batch_ate_se2_m']:>9.2f}   (the smoother's whole-run solve, after the last scan)")
    lines.append("RMSE/MAE: against GPS in the map frame set by the initial pose (ATE, no alignment); ATE se2: "
                 "RMSE after the best rigid fit of the whole track to GPS; RPE 10m: error of the distance "
                 "travelled over 10 m of GPS track (m, RMS).")
    lines.append("paper: 620 scans (~133 s) of the run, MATLAB; ours: Python, times of the filter calls.")
    return "\n".join(lines)


def plot_paths(log, outputs, title="Victoria Park: GPS and estimated paths"):
    """Figure: GPS fixes (flagged jumps marked), the estimated GPS-point paths, the maps."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 9))
    flagged = np.zeros(log.ref_step.shape[0], dtype=bool)
    flagged[np.asarray(log.meta.get("ref_flagged", []), dtype=np.int64)] = True
    ax.plot(log.ref_xy[~flagged, 0], log.ref_xy[~flagged, 1], ".", ms=2, color="k", label="GPS")
    if flagged.any():
        ax.plot(log.ref_xy[flagged, 0], log.ref_xy[flagged, 1], "x", ms=5, color="r",
                label="GPS jumps (excluded)")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, out in enumerate(outputs):
        c = colors[i % len(colors)]
        p = point_at(out.poses, tuple(log.meta["gps_offset_m"]))
        ax.plot(p[:, 0], p[:, 1], "-", lw=0.8, color=c, label=out.name)
        if out.landmarks.size:
            ax.plot(out.landmarks[:, 0], out.landmarks[:, 1], "+", ms=4, color=c, alpha=0.7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title + " (+: mapped trees)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def _sigma_theta(text):
    if text == "measured":
        return None
    return positive_float(text)


def add_parser(sub) -> None:
    p = sub.add_parser("victoria-park", help="every estimator on the real Victoria Park data vs GPS "
                       "(the paper's Table 2)", description=__doc__.split("\n\n")[0])
    p.add_argument("--estimators", default=",".join(lmkf.ESTIMATORS),
                   help="comma-separated names of lmkf.ESTIMATORS (dead_reckoning included); default: all")
    p.add_argument("--max-scans", type=positive_int, default=None,
                   help="use the run up to the N-th scan (the paper used 620); default: all 7230")
    p.add_argument("--data", default=None, help="dataset folder (else $LMKF_VICTORIA_PARK, else "
                   "../shared/data/victoria_park beside the checkout)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--out", type=output_dir, default="out/victoria_park", help="folder for the PNG (default: %(default)s)")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar and per-estimator lines on stderr (stdout is the table or JSON either way)")
    p.add_argument("--trajectories", default=None, metavar="DIR",
                   help="write each estimator's GPS-point track and the GPS fixes as TUM files and its "
                        "final map as CSV into DIR (lmkf.trajectory_io; checked before any work)")
    p.add_argument("--gps-point", default="laser", choices=("rear_axle", "front_axle", "laser"),
                   help="vehicle point compared with GPS (default: %(default)s)")
    p.add_argument("--max-range", type=positive_float, default=30.0,
                   help="detections beyond this range (m) are not used (default: %(default)s)")
    p.add_argument("--gate-reject", type=positive_float, default=4.0,
                   help="NIS below which a detection matches a landmark (default: %(default)s)")
    p.add_argument("--gate-augment", type=positive_float, default=25.0,
                   help="NIS above which a detection is a new landmark (default: %(default)s)")
    p.add_argument("--sigma-v", type=positive_float, default=DEFAULT_NOISE["sigma_v_mps"],
                   help="assumed speed noise, m/s (default: %(default)s)")
    p.add_argument("--sigma-g-deg", type=positive_float, default=DEFAULT_NOISE["sigma_G_deg"],
                   help="assumed steering noise, deg (default: %(default)s)")
    p.add_argument("--sigma-r", type=positive_float, default=DEFAULT_NOISE["sigma_r_m"],
                   help="assumed range noise, m (default: %(default)s)")
    p.add_argument("--sigma-phi-deg", type=positive_float, default=DEFAULT_NOISE["sigma_phi_deg"],
                   help="assumed bearing noise, deg (default: %(default)s)")
    p.add_argument("--sigma-theta-deg", type=_sigma_theta, default=DEFAULT_NOISE["sigma_theta_deg"],
                   help="assumed noise of the derived heading, deg (default: %(default)s, the error "
                   "bound in GPS gaps; 'measured' uses its held-out RMS)")
    p.set_defaults(func=main)


def run(args) -> tuple[object, list[RunOutput], list[dict]]:
    """Load the data and run every estimator of ``args``; returns (log, outputs, rows)."""
    names = list(lmkf.check_names(args.estimators, field="--estimators"))
    try:
        vpd = vp.load_dataset(args.data, args.max_scans, gps_point=args.gps_point)
    except FileNotFoundError as exc:
        raise ValueError(str(exc)) from exc
    log = vpd.log
    sigma_theta = (math.radians(args.sigma_theta_deg) if args.sigma_theta_deg is not None
                   else float(log.meta["heading_sigma_rad"]))
    kw = dict(sigma_v_mps=args.sigma_v, sigma_G_rad=math.radians(args.sigma_g_deg), sigma_r_m=args.sigma_r,
              sigma_phi_rad=math.radians(args.sigma_phi_deg), sigma_theta_rad=sigma_theta,
              gate_reject=args.gate_reject, gate_augment=args.gate_augment)
    if args.gate_augment < args.gate_reject:
        raise ValueError(f"--gate-augment ({args.gate_augment}) must be >= --gate-reject ({args.gate_reject})")
    progress = not getattr(args, "no_progress", False)
    outputs, rows = _run_all(args, log, names, kw, progress)   # lmkf.progress: lines on a log file
    return log, outputs, rows


def _run_all(args, log, names, kw, progress):
    """(outputs, rows) of every estimator of ``names`` in turn, each reported on stderr with ``progress``."""
    outputs, rows = [], []
    for name in names:
        est = make_estimator(name, log, **kw)
        if progress:
            print(f"[victoria-park] {len(outputs) + 1}/{len(names)} {name}: {log.n_steps} steps, "
                  f"{log.obs_steps.shape[0]} scans ...", file=sys.stderr, flush=True)
        out = run_estimator(log, est, max_range_m=args.max_range, name=name,
                            heading_at_scans_only=est.compass_is_measurement, progress=progress)
        outputs.append(out)
        rows.append(summarise(log, out))
        if progress:  # the numbers so far survive an interrupted run in the log
            r = rows[-1]
            print(f"[victoria-park] {name}: " + (f"failed: {r['error']}" if r["error"] else
                  f"RMSE vs GPS {r['rmse_position_m']:.2f} m, ATE {r['ate_se2_m']:.2f} m, "
                  f"{r['runtime_s']:.1f} s"), file=sys.stderr, flush=True)
    return outputs, rows


def write_trajectories(directory, log, outputs) -> list:
    """TUM files for evo: ``victoria_park_gps.tum`` (the unflagged GPS fixes; orientation: the
    log's GPS-derived heading, which GPS alone does not give) and per estimator
    ``victoria_park_{name}_est.tum`` (its GPS point at every step, with its heading) and
    ``victoria_park_{name}_map.csv``. evo's APE between the two at matching stamps is the
    ``rmse_position_m`` column. Returns the paths written."""
    d = Path(directory)
    used = np.ones(log.ref_step.shape[0], dtype=bool)
    used[np.asarray(log.meta.get("ref_flagged", []), dtype=np.int64)] = False
    steps = log.ref_step[used]
    gps_pose = np.column_stack([log.ref_xy[used], log.heading[steps]])
    paths = [T.write_tum(d / "victoria_park_gps.tum", log.t[steps], gps_pose, comments=(
        "Victoria Park GPS fixes (flagged jumps left out); orientation: the GPS-derived heading of the log",))]
    for out in outputs:
        track = np.column_stack([point_at(out.poses, tuple(log.meta["gps_offset_m"])), out.poses[:, 2]])
        paths.append(T.write_tum(d / f"victoria_park_{out.name}_est.tum", log.t, track, comments=(
            f"{out.name}: estimated position of the GPS point ({log.meta['gps_point']}) at each step",
            T.heading_comment(lmkf.estimator_class(out.name).has_heading_state, out.name))))
        n = out.landmarks.shape[0]
        ids = out.map_ids if out.map_ids is not None else np.arange(n)
        covs = out.map_covs if out.map_covs is not None else np.full((n, 2, 2), np.nan)
        paths.append(T.write_map_csv(d / f"victoria_park_{out.name}_map.csv", ids, out.landmarks, covs))
    return paths


def main(args) -> int:
    traj_dir = None
    if getattr(args, "trajectories", None):
        traj_dir = prepare_directory(args.trajectories)       # before any work
    log, outputs, rows = run(args)
    if traj_dir is not None:
        write_trajectories(traj_dir, log, outputs)
    png = None
    if not args.no_plot:
        out_dir = Path(args.out)
        out_dir.mkdir(parents=True, exist_ok=True)
        png = out_dir / "victoria_park_paths.png"
        fig = plot_paths(log, outputs)
        fig.savefig(png, dpi=130)
        # deferred: loads matplotlib, kept out of the command's parser
        import matplotlib.pyplot as plt
        plt.close(fig)
    if args.json:
        json.dump({"results": rows, "config": _config(args, log), "figure": str(png) if png else None},
                  sys.stdout, indent=2, default=float)
        print()
    else:
        print(format_table(rows, log))
        if png:
            print(f"figure: {png}")
    return 0


def _config(args, log) -> dict:
    return {"max_scans": args.max_scans, "gps_point": args.gps_point, "max_range_m": args.max_range,
            "gate_reject": args.gate_reject, "gate_augment": args.gate_augment,
            "sigma_v_mps": args.sigma_v, "sigma_G_deg": args.sigma_g_deg, "sigma_r_m": args.sigma_r,
            "sigma_phi_deg": args.sigma_phi_deg,
            "sigma_theta_deg": (args.sigma_theta_deg if args.sigma_theta_deg is not None
                                else math.degrees(log.meta["heading_sigma_rad"])),
            "steps": log.n_steps, "scans": int(log.obs_steps.shape[0])}
