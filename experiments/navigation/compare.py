"""``lmkf-gym compare``: closed-loop navigation on each estimator's SLAM estimate.

Each estimator drives Bailey's waypoint follower (:class:`agents.EstimateFollower`) on its own
estimate, in ``LMKF/CarSlamNav-v0``, over the same scenario. Run i uses the noise seed
``seed + i`` for every estimator (paired runs). The car's true path then depends on the
estimator: a worse estimate drives the car off its route, into trees or past its goal.

Metrics per estimator (over the runs; see the README's navigation section):

* success rate: runs that reached the goal; the others crashed into a tree, missed (the time
  limit passed, or the estimate "arrived" away from the true goal) or their estimator failed (``info["goal_reached"]``: true position within the
  goal radius of the last waypoint after driving the route), and the mean time to the goal over
  the successful runs;
* true cross-track error: mean distance of the true reference point to the route
  (:class:`envs.route.RouteTracker`), over every step of every run;
* position RMSE: per run sqrt(mean_k |p_hat_k - p_k|^2), averaged over the runs; maximum error:
  the largest |p_hat_k - p_k| of any step of any run (``max_position_error_m``);
* ATE after the best rigid (SE(2)) alignment and RPE over 10 m of true path (``ate_se2_m``,
  ``rpe_10m_m``, averaged over the runs; :mod:`lmkf.metrics`): the position RMSE above is the
  ATE without alignment (``ate_none_m``), the headline with a compass;
* landmark RMSE: of the final map against the true landmarks (by id), averaged over the runs;
* mean NEES of the (x, y) marginal: the NEES averaged over the runs at each step, then over the
  steps, with the two-sided 95 % chi-square bounds for N runs (chi2(2N) / N);
* estimator ms per step: wall time spent in the estimator (predict + update), per control step.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.cli.args import (add_perception_arguments, default_estimators, estimator_list,
                                           nonnegative_float, nonnegative_int, output_dir, perception_options,
                                           positive_float, positive_int, scenario_arg)
from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.episode import (episode_metrics, run_episode)  # noqa: F401  (run_episode: public here too)
from lmkf_gym.lmkf import trajectory_io as T
from lmkf_gym.lmkf.metrics import nees_bounds
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.progress import progress_bar
from lmkf_gym.lmkf.trajectory_io import prepare_directory

#: the follower's default switching distance on the estimate (m): with Bailey's 1 m the steering loop
#: is marginally stable at 3 m/s on 2 m-spaced waypoints and the heading corrections of the filters
#: without a compass start a weave that ends in a tree (measured: ekf, unfs, ckf, ickf 0 of 2 runs;
#: docs/navigation.md, "The follower matters"); 5 m of lookahead removes it, so the table compares
#: the estimators rather than the controller's stability margin (the goal keeps --at-goal 1 m)
AT_WAYPOINT_M = 5.0

#: keys of each entry of ``results`` in the ``--json`` output
JSON_KEYS = ("estimator", "success_rate", "rmse_position_m", "max_position_error_m", "rmse_landmarks_m",
             "nees_mean", "ms_per_step")

#: the scenarios compare accepts
SCENARIOS = ("closed_loop", "open_loop")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=scenario_arg, default="closed_loop",
                   help=f"route and map: one of {', '.join(SCENARIOS)} or a scenario .json path")
    add_perception_arguments(p)   # --landmarks, --unknown-association, --clutter, --p-miss
    p.add_argument("--estimators", type=estimator_list, default=None,
                   help="comma-separated names of lmkf.ESTIMATORS (default: all)")
    p.add_argument("--runs", type=positive_int, default=5, help="runs per estimator (paired noise seeds)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="noise seed of run 0 (run i: seed + i)")
    p.add_argument("--speed", type=positive_float, default=2.0,
                   help="commanded speed (m/s), at most the car's speed limit")
    p.add_argument("--route-length", type=positive_float, default=None, metavar="M",
                   help="drive only the first M metres of the route (quick runs)")
    p.add_argument("--max-time", type=positive_float, default=None, metavar="S",
                   help="time limit per run in simulated seconds (default 1.5 L / speed + 60 s)")
    p.add_argument("--at-waypoint", type=positive_float, default=AT_WAYPOINT_M, metavar="M",
                   help="waypoint switching distance of the follower on the estimate, a lookahead (default "
                        f"{AT_WAYPOINT_M:g} m; Bailey's AT_WAYPOINT 1 m leaves the follower's steering loop "
                        "marginally stable on these 2 m-spaced waypoints, so the estimators without a compass "
                        "crash for a controller reason: docs/navigation.md)")
    p.add_argument("--at-goal", type=positive_float, default=1.0, metavar="M",
                   help="switching distance for the last waypoint: the follower stops there (1 m)")
    p.add_argument("--sigma-v", type=nonnegative_float, default=0.1, help="speed noise (m/s)")
    p.add_argument("--sigma-g-deg", type=nonnegative_float, default=1.0, help="steering noise (deg)")
    p.add_argument("--sigma-theta-deg", type=nonnegative_float, default=1.0, help="compass noise (deg)")
    p.add_argument("--sigma-r", type=nonnegative_float, default=0.1, help="range noise (m)")
    p.add_argument("--sigma-phi-deg", type=nonnegative_float, default=1.0, help="bearing noise (deg)")
    p.add_argument("--out", type=output_dir, default=os.path.join("out", "compare"), help="directory for the PNGs")
    p.add_argument("--no-figures", action="store_true", help="do not write the PNGs")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--trajectories", default=None, metavar="DIR",
                   help="write each run's estimated and true trajectory (TUM) and final map (CSV) into "
                        "DIR as {estimator}_run{i}_seed{seed}_* (lmkf.trajectory_io; checked before any work)")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("compare", help="closed-loop navigation on each estimator's estimate",
                       description=__doc__.splitlines()[0])
    add_arguments(p)
    p.set_defaults(func=main)
    return p


# -- one run ---------------------------------------------------------------------------------
def noise_from_args(args):
    opts = perception_options(args)   # clutter / p-miss with lidar: ValueError
    p_miss, clutter = opts["p_miss"] or 0.0, opts["clutter_per_epoch"] or 0.0
    return NoiseConfig.from_degrees(sigma_v_mps=args.sigma_v, sigma_G_deg=args.sigma_g_deg,
                                    sigma_theta_deg=args.sigma_theta_deg, sigma_r_m=args.sigma_r,
                                    sigma_phi_deg=args.sigma_phi_deg, p_miss=p_miss,
                                    clutter_per_epoch=clutter)


# -- summary ---------------------------------------------------------------------------------
def summarise(runs: list[dict]) -> dict:
    """The table row of one estimator from its runs (see the module docstring)."""
    n = len(runs)
    per_run = [episode_metrics(r) for r in runs]
    ok = [r for r in runs if r["success"]]
    k = max(len(r["nees"]) for r in runs)
    nees = np.full((n, k), np.nan)
    for i, r in enumerate(runs):
        nees[i, :len(r["nees"])] = r["nees"]
    with np.errstate(all="ignore"):
        per_step = np.nanmean(nees[:, 1:], axis=0) if k > 1 else np.array([np.nan])
    lo, hi = nees_bounds(n, 2)
    steps = sum(len(r["estimator_ms"]) for r in runs)
    lm = [m["rmse_landmarks_m"] for m in per_run]
    return {
        "estimator": runs[0]["estimator"],
        "runs": n,
        "success_rate": len(ok) / n,
        "time_to_goal_s": float(np.mean([r["time_to_goal_s"] for r in ok])) if ok else float("nan"),
        "collisions": sum(r["collision"] for r in runs),
        "estimator_failures": sum(r["estimator_failed"] for r in runs),
        "missed": sum(not (r["success"] or r["collision"] or r["estimator_failed"]) for r in runs),
        "cross_track_m": float(np.mean(np.concatenate([np.abs(r["cross_track"]) for r in runs]))),
        "rmse_position_m": float(np.mean([m["rmse_position_m"] for m in per_run])),
        "max_position_error_m": float(max(m["max_position_error_m"] for m in per_run)),
        **{k: float(np.nanmean([m.get(k, np.nan) for m in per_run]))
           for k in ("ate_none_m", "ate_se2_m", "rpe_10m_m", "rpe_10m_heading_rad", "batch_rmse_position_m")
           if any(np.isfinite(m.get(k, np.nan)) for m in per_run)},
        "rmse_landmarks_m": float(np.nanmean(lm)) if np.any(np.isfinite(lm)) else float("nan"),
        "nees_mean": float(np.nanmean(per_step)),
        "nees_bounds_95": [float(lo), float(hi)],
        "ms_per_step": float(sum(np.sum(r["estimator_ms"]) for r in runs) / max(steps, 1)),
    }


def _num(v: float, spec: str) -> str:
    """``v`` formatted, or "-" when it is undefined (NaN: e.g. the time to goal when no run
    reached it); an infinite value (a singular covariance's NEES) stays visible as inf."""
    return "-" if math.isnan(v) else format(v, spec)


def format_table(rows: list[dict]) -> str:
    """The comparison table; "-" marks a value no run defines (no run reached the goal: no time
    to goal)."""
    head = ("estimator", "success", "crash/miss/fail", "t_goal s", "xtrack m", "RMSE m", "max m", "ATE se2 m",
            "RPE10 m", "lm RMSE m", "NEES (95% band)", "ms/step")
    lines = []
    for r in rows:
        lo, hi = r["nees_bounds_95"]
        lines.append((r["estimator"], f"{r['success_rate'] * 100:.0f}% ({round(r['success_rate'] * r['runs'])}/{r['runs']})",
                      f"{r['collisions']}/{r['missed']}/{r['estimator_failures']}",
                      _num(r['time_to_goal_s'], ".1f"), _num(r['cross_track_m'], ".2f"),
                      _num(r['rmse_position_m'], ".3f"), _num(r['max_position_error_m'], ".3f"),
                      _num(r.get('ate_se2_m', math.nan), ".3f"), _num(r.get('rpe_10m_m', math.nan), ".3f"),
                      _num(r['rmse_landmarks_m'], ".3f"), f"{_num(r['nees_mean'], '.2f')} [{lo:.2f}, {hi:.2f}]",
                      _num(r['ms_per_step'], ".3f")))
    widths = [max(len(h), *(len(l[i]) for l in lines)) for i, h in enumerate(head)]
    fmt = lambda cells: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(l) for l in lines])


# -- figures (one function per figure, returning a Figure) -----------------------------------
def _ellipse_xy(mean, cov, nsigma=2.0, n=40):
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    a = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(a), np.sin(a)])
    pts = v @ (nsigma * np.sqrt(np.maximum(w, 0.0))[:, None] * circle)
    return mean[0] + pts[0], mean[1] + pts[1]


def figure_paths(results: dict, run: int = 0):
    """True vs estimated paths of run ``run``, one panel per estimator, with the true and the
    estimated map and 2-sigma covariance ellipses (pose every ~20 s, landmarks at the end)."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    names = list(results)
    ncol = min(len(names), 4)
    nrow = math.ceil(len(names) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.2 * nrow), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        r = results[name][run]
        ax.plot(*r["route"].T, color="0.75", lw=1, ls="--", label="route")
        ax.plot(*r["landmarks"].T, "g^", ms=3, label="true landmarks")
        ax.plot(*r["true_xy"].T, "k", lw=1, label="true path")
        ax.plot(*r["est_xy"].T, "C0", lw=1, label="estimated path")
        step = max(1, int(round(20.0 / max(r["t"][1] - r["t"][0], 1e-9)))) if len(r["t"]) > 1 else 1
        for i in range(0, len(r["t"]), step):
            ax.plot(*_ellipse_xy(r["est_xy"][i], r["pos_cov"][i]), "C0", lw=0.6)
        if len(r["map_means"]):
            ax.plot(*r["map_means"].T, "r+", ms=4, label="estimated map")
            for m, c in zip(r["map_means"], r["map_covs"]):
                ax.plot(*_ellipse_xy(m, c), "r", lw=0.5)
        outcome = "goal" if r["success"] else ("collision" if r["collision"] else
                                               ("estimator failed" if r["estimator_failed"] else "missed"))
        ax.set_title(f"{name} (run {run}: {outcome})", fontsize=9)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6, loc="best")
    fig.suptitle("true vs estimated paths (2-sigma ellipses), x/y in m", fontsize=10)
    fig.tight_layout()
    return fig


def mean_while_all_run(errors) -> np.ndarray:
    """The mean error over a fixed set of runs: step k is averaged over every run, so the line
    stops where the first run ends (a mean of the runs still going would drop when the worst
    one crashes)."""
    k = min(len(e) for e in errors)
    return np.mean(np.stack([np.asarray(e[:k], dtype=float) for e in errors]), axis=0)


#: run-end markers of :func:`figure_errors`: goal reached, crash, anything else (time limit,
#: missed goal, estimator failure)
END_MARKERS = (("success", "o", "goal"), ("collision", "x", "crash"), (None, "s", "other end"))


def figure_errors(results: dict):
    """Position error |p_hat - p| over time per estimator: each run thin, ending in a marker of
    how it ended (o goal, x crash, square otherwise), and the mean over all runs (thick) while
    all of them are still going (:func:`mean_while_all_run`)."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for j, (name, runs) in enumerate(results.items()):
        for r in runs:
            ax.plot(r["t"], r["error"], color=f"C{j}", lw=0.4, alpha=0.35)
            key = next((k for k, _, _ in END_MARKERS if k is None or r.get(k)), None)
            marker = next(m for k, m, _ in END_MARKERS if k == key)
            ax.plot(r["t"][-1], r["error"][-1], marker, color=f"C{j}", ms=5, mfc="none")
        mean = mean_while_all_run([r["error"] for r in runs])
        t = min(runs, key=lambda r: len(r["t"]))["t"][:len(mean)]
        ax.plot(t, mean, color=f"C{j}", lw=1.5, label=f"{name} (mean of {len(runs)})")
    for _, m, label in END_MARKERS:
        ax.plot([], [], m, color="0.3", mfc="none", label=f"run end: {label}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (m)")
    ax.set_title(f"position error over time ({len(next(iter(results.values())))} runs; thick: mean over "
                 "all runs, to the first run's end)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


# -- main ------------------------------------------------------------------------------------
def main(args) -> int:
    noise = noise_from_args(args)
    estimators = (default_estimators() if args.estimators is None else
                  args.estimators if isinstance(args.estimators, list) else estimator_list(args.estimators))
    traj_dir = None
    if getattr(args, "trajectories", None):
        traj_dir = prepare_directory(args.trajectories)       # before any work
    results = {name: [] for name in estimators}
    est_config = {"known_association": False} if args.unknown_association else {}  # lidar: the wrapper's default
    t0 = time.perf_counter()
    tasks = [(i, name) for i in range(args.runs) for name in estimators]
    bar = progress_bar(tasks, desc="compare", unit="run", disable=args.no_progress)
    for i, name in bar:
        bar.set_postfix_str(f"{name} run {i}")
        results[name].append(run_episode(name, args.scenario, noise, args.seed + i, args.speed,
                                         route_length_m=args.route_length, max_time_s=args.max_time,
                                         at_waypoint_m=args.at_waypoint, at_goal_m=args.at_goal,
                                         estimator_config=est_config or None,
                                         sensor_kwargs={"landmark_source": args.landmarks}))
    bar.close()
    wall = time.perf_counter() - t0
    if traj_dir is not None:
        write_trajectories(traj_dir, results)
    rows = [summarise(results[name]) for name in estimators]

    figures = []
    if not args.no_figures:
        os.makedirs(args.out, exist_ok=True)
        # deferred: loads matplotlib, kept out of the command's parser
        import matplotlib.pyplot as plt
        for fname, fig in (("compare_paths.png", figure_paths(results)), ("compare_errors.png", figure_errors(results))):
            path = os.path.join(args.out, fname)
            fig.savefig(path, dpi=120)
            plt.close(fig)
            figures.append(path)

    config = {"scenario": args.scenario, "estimators": estimators, "runs": args.runs, "seed": args.seed,
              "speed_mps": args.speed, "at_waypoint_m": args.at_waypoint,
              "at_goal_m": args.at_goal, "route_length_m": results[estimators[0]][0]["route_length_m"],
              "max_time_s": args.max_time, "noise": noise.to_dict(), "figures": figures,
              "landmarks": args.landmarks,
              "known_association": not (args.unknown_association or args.landmarks == "lidar"),
              "wall_time_s": round(wall, 2)}
    if args.json:
        # results: exactly the keys; the other columns of the table go to config["details"]
        results_json = [{k: r[k] for k in JSON_KEYS} for r in rows]
        config["details"] = [{k: v for k, v in r.items() if k not in JSON_KEYS or k == "estimator"}
                             for r in rows]
        print(json.dumps(jsonable({"results": results_json, "config": config}), allow_nan=False))
    else:
        print(f"closed-loop navigation on the estimate: {args.scenario} "
              f"({config['route_length_m']:.0f} m), v = {args.speed} m/s, {args.runs} run(s) each, "
              f"noise seeds {args.seed}..{args.seed + args.runs - 1}")
        print(format_table(rows))
        lo, hi = rows[0]["nees_bounds_95"]
        print(f"NEES of the (x, y) marginal: consistent when inside [{lo:.2f}, {hi:.2f}] "
              f"(95 %, {args.runs} run(s)); wall time {wall:.1f} s")
        if figures:
            print("figures: " + ", ".join(figures))
    return 0


def write_trajectories(directory, results: dict) -> list:
    """Every run's files (:func:`lmkf.trajectory_io.write_run`): ``{estimator}_run{i}_seed{seed}``
    with ``_est.tum``, ``_gt.tum`` and ``_map.csv`` (and ``_smoothed.tum`` for a smoother)."""
    paths = []
    for name, runs in results.items():
        heading_state = lmkf.estimator_class(name).has_heading_state
        for i, r in enumerate(runs):
            stem = f"{name}_run{i}_seed{r['seed']}"
            out = T.write_run(directory, stem, t=r["t"], pose=r["est_pose"], true_pose=r["true_pose"],
                              map_ids=r["map_ids"], map_means=r["map_means"], map_covs=r["map_covs"],
                              estimator=name, has_heading_state=heading_state)
            if "smoothed_pose" in r:
                out["smoothed"] = T.write_tum(Path(directory) / f"{stem}_smoothed.tum", r["t"], r["smoothed_pose"],
                                              comments=(f"{name}: batch optimum after the last step",))
            paths += list(out.values())
    return paths


