"""Filter benchmark: predict/update time vs map size, whole closed-loop replays, dense KF ratio.

``lmkf-gym bench filters [--json] [--quick]`` measures, in one run and on one core (BLAS
threads pinned to 1 in a child process, as the sweep workers run):

* for every estimator of :data:`lmkf.ESTIMATORS`, the time of one ``predict`` and of one
  ``update`` with a single re-observed landmark, against the number of mapped landmarks
  (50, 139, 500, 1000, 2000), and the fitted log-log scaling exponent of each;
* the dense ``filterpy.kalman.KalmanFilter`` update of the same linear model (LMKF's state,
  covariance, dense H and R) at 139 landmarks, for LMKF's update speed-up;
* a whole replay (``lmkf.replay``, metrics included) of the closed-loop log for every
  estimator: the MuJoCo recording of ``closed_loop`` at 1 m/s (about 13,500 control steps,
  2 s observation period, 139 landmarks; cached under ``out/logs``), or, with
  ``--log kinematic`` or when MuJoCo is unavailable, the kinematic log of the same scenario.

Timings are the minimum over repeats (predict/update) and the median over alternating rounds
(replays), since the machine is shared; replays report wall time (``seconds``, the figure the
targets use), process CPU time (``cpu_seconds``, less sensitive to other load) and each
estimator's replay time as a multiple of LMKF's (``x_lmkf``, from the CPU times of the same
rounds). ``--profile`` adds, per estimator, where one replay's time goes (cProfile: the
functions of ``lmkf`` with the largest cumulative time, as a share of the replay; the
profiler's overhead inflates Python-heavy code). ``--json`` prints one JSON object::

    {"scaling": {name: {"predict_exponent", "update_exponent", "predict_us", "update_us"}},
     "replay": {name: {"seconds", "realtime_factor", "cpu_seconds", "x_lmkf", ...}},
     "profile": {name: [[function, cumulative share, own share, calls], ...]}  (--profile)
     "lmkf_update_speedup_vs_dense_kf", "lmkf_replay_speedup_vs_ekf", "targets", "log"}

Targets: LMKF's predict flat in the map size, its update >= 20x the dense KF, its replay
>= 5000x real time (wall); the EKF replay within 3x LMKF's (issue 11: a baseline implemented as
carefully as LMKF; the paper reports LMKF 1.16x faster than EKF); UnFS and ICKF within 3x EKF.
The relative targets compare CPU times of the same alternating rounds (the work done; on a
shared machine the wall time adds waits that have nothing to do with the filter).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import pstats
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.bench.checks import Check
from lmkf_gym.experiments.cli.args import positive_int
from lmkf_gym.experiments.sweeps.log_cache import LogKey, get_log
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.envs.sensor_noise import with_noise

SIZES = (50, 139, 500, 1000, 2000)
QUICK_SIZES = (50, 139, 500)
_CHILD = "LMKF_BENCH_FILTERS_CHILD"
ROOT = Path(__file__).resolve().parents[2]   # the checkout (experiments/bench/filters.py)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: sizes 50/139/500, a 2000-step replay, one round")
    parser.add_argument("--log", choices=("auto", "mujoco", "kinematic"), default="auto",
                        help="closed-loop log to replay (auto: MuJoCo if available)")
    parser.add_argument("--rounds", type=positive_int, default=3, help="replay rounds (median), default 3")
    parser.add_argument("--estimators", default=",".join(_names()),
                        help="comma-separated estimators (default: every SLAM estimator, "
                             "lmkf.slam_estimators(); opt-in ones when named)")
    parser.add_argument("--profile", action="store_true",
                        help="also profile one replay per estimator (where its time goes)")


def _names():
    return list(lmkf.slam_estimators())


def main(args) -> int:
    """Run the benchmark in a child process with BLAS threads pinned to 1."""
    if os.environ.get(_CHILD) != "1":
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
                   **{_CHILD: "1"})
        argv = [sys.executable, "-m", "lmkf_gym.experiments.bench.filters", "--log", args.log,
                "--rounds", str(args.rounds), "--estimators", args.estimators]
        argv += ["--json"] * bool(args.json) + ["--quick"] * bool(args.quick)
        argv += ["--profile"] * bool(getattr(args, "profile", False))
        return subprocess.call(argv, env=env, cwd=ROOT)
    return _run(args)


# -- measurements -------------------------------------------------------------------------
def _best_time(fn, min_total=0.05, repeats=3, max_calls=100_000) -> float:
    """Minimum over ``repeats`` of the mean time of ``fn()``, each repeat >= ``min_total`` s."""
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = int(min(max_calls, max(3, math.ceil(min_total / one))))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def _map_detections(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(3.0, 25.0, n), rng.uniform(-1.5, 1.5, n), np.arange(n)


def _estimator_with_map(name, n):
    est = lmkf.make_estimator(name)
    r, b, ids = _map_detections(n)
    est.update(Detections(r, b, ids, heading_rad=0.0))
    if est.n_landmarks != n:
        raise RuntimeError(f"{name}: expected {n} landmarks after the first update, got {est.n_landmarks}")
    return est


def scaling(name, sizes, quick=False):
    """Predict and single-landmark update time (s) per map size, and the log-log exponents."""
    pred, upd = {}, {}
    for n in sizes:
        est = _estimator_with_map(name, n)
        control = Control(0.01, 0.01, 0.0)
        pred[n] = _best_time(lambda: est.predict(control, 0.1), 0.02 if quick else 0.05)
        r, b, _ = _map_detections(n)
        dets = [Detections(r[j:j + 1], b[j:j + 1], np.array([j]), heading_rad=0.0) for j in range(min(n, 8))]
        cycle = [0]

        def one_update():
            cycle[0] = (cycle[0] + 1) % len(dets)
            est.update(dets[cycle[0]])
        upd[n] = _best_time(one_update, 0.03 if quick else 0.1)
        del est
    logn = np.log(np.array(sizes, dtype=float))
    fit = lambda d: float(np.polyfit(logn, np.log([d[n] for n in sizes]), 1)[0])  # noqa: E731
    return pred, upd, fit(pred), fit(upd)


def dense_kf_update_time(n_landmarks=139):
    """filterpy KalmanFilter.update of LMKF's linear model (dense H) at ``n_landmarks``."""
    kf, zz, _est = dense_kf(n_landmarks)
    return _best_time(lambda: kf.update(zz), 0.2)


def dense_kf(n_landmarks=139):
    """(filterpy KalmanFilter, z, LMKF): LMKF's state and linear model for the first landmark's
    detection as a dense-H filterpy filter (the same update as ``est.update`` of that detection)."""
    # deferred: loads filterpy, kept out of the command's parser
    from filterpy.kalman import KalmanFilter
    est = _estimator_with_map("lmkf", n_landmarks)
    n = est.state_size
    kf = KalmanFilter(dim_x=n, dim_z=2)
    kf.x = est.mean
    kf.P = est.covariance
    H = np.zeros((2, n))
    H[:, 0:2] = -np.eye(2)
    H[:, 2:4] = np.eye(2)
    kf.H = H
    r, b, _ = _map_detections(n_landmarks)
    z, Rz = est._convert(r[:1], b[:1], 0.0)
    kf.R = Rz[0]
    return kf, z[0], est


def closed_loop_log(source="auto", quick=False):
    """(log, description): the closed-loop scenario's log at 1 m/s (cached)."""
    log_dir = ROOT / "out" / "logs"
    errors = []
    for src in (("mujoco", "kinematic") if source == "auto" else (source,)):
        try:
            path, log, _ = get_log(LogKey(src, "closed_loop", 1.0), log_dir)
        except (ImportError, OSError, RuntimeError) as exc:   # e.g. no MuJoCo / GL here
            errors.append(f"{src}: {exc}")
            continue
        if quick:
            log = log.truncated(min(2000, log.n_steps))
        return log, dict(source=src, path=str(path), steps=log.n_steps, duration_s=log.duration_s,
                         landmarks=int(log.landmarks.shape[0]), epochs=int(log.obs_steps.size))
    raise RuntimeError("no closed-loop log: " + "; ".join(errors))


def replays(names, log, rounds):
    """Median wall and CPU time (s) of ``lmkf.replay`` per estimator, alternating rounds."""
    noisy = with_noise(log, lmkf.NoiseConfig(), seed=0)
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    rmse = {}
    for _ in range(max(1, rounds)):
        for name in names:
            c0, t0 = time.process_time(), time.perf_counter()
            res = lmkf.replay(noisy, name)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
            rmse[name] = res.metrics["rmse_position_m"]
    med = lambda d: {n: statistics.median(t) for n, t in d.items()}  # noqa: E731
    return med(wall), med(cpu), rmse


def profile(name, log, top=8):
    """Where one replay of ``name`` over ``log`` spends its time (cProfile).

    Returns rows (function, cumulative share, own share, calls) of the ``lmkf`` functions
    (``replay`` itself excluded) with the largest cumulative time, shares of the whole replay.
    """
    noisy = with_noise(log, lmkf.NoiseConfig(), seed=0)
    prof = cProfile.Profile()
    prof.enable()
    lmkf.replay(noisy, name)
    prof.disable()
    st = pstats.Stats(prof)
    total = max(st.total_tt, 1e-12)
    rows = []
    for (path, _line, fn), (_cc, calls, own, cum, _callers) in st.stats.items():
        parts = Path(path).parts
        if "lmkf" in parts and not (parts[-1] == "replay.py" and fn == "replay"):
            rows.append((f"{Path(path).stem}.{fn}", cum / total, own / total, calls))
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def checks(out: dict) -> list[Check]:
    """The targets of this benchmark against ``out`` (its ``--json`` output): relative speeds by
    CPU time of the same alternating rounds."""
    rows = []
    p = out["scaling"].get("lmkf", {}).get("predict_us")
    if p:
        sizes = sorted(p, key=int)
        rows.append(Check("filters", f"LMKF predict, {sizes[-1]} over {sizes[0]} landmarks (flat: <= 2)",
                          p[sizes[-1]] / p[sizes[0]], 2.0, op="<="))
    rows.append(Check("filters", "LMKF update vs dense filterpy KF update, 139 landmarks",
                      out["lmkf_update_speedup_vs_dense_kf"], 20.0, unit="x", digits=1))
    rep = out["replay"]
    if "lmkf" in rep and "ekf" in rep:
        rows.append(Check("filters", "EKF over LMKF, whole closed-loop replay (CPU time)",
                          rep["ekf"]["cpu_seconds"] / rep["lmkf"]["cpu_seconds"], 3.0, op="<=", unit="x"))
    for other in ("unfs", "ickf"):
        if other in rep and "ekf" in rep:
            rows.append(Check("filters", f"{other} over EKF, whole replay (CPU time)",
                              rep[other]["cpu_seconds"] / rep["ekf"]["cpu_seconds"], 3.0, op="<=", unit="x"))
    if "lmkf" in rep:
        rows.append(Check("filters", "LMKF replay real-time factor (wall)", rep["lmkf"]["realtime_factor"], 5000.0,
                          unit="x", digits=0))
    for name, r in rep.items():   # every other estimator's speed, for reading (no target)
        if name not in ("lmkf", "ekf", "unfs", "ickf"):
            rows.append(Check("filters", f"{name} over LMKF, whole replay (CPU time)", r["x_lmkf"], unit="x"))
    return rows


# -- report ---------------------------------------------------------------------------------
def _run(args) -> int:
    names = lmkf.check_names(args.estimators, field="--estimators")
    sizes = QUICK_SIZES if args.quick else SIZES
    out = {"scaling": {}, "replay": {}}
    say = (lambda *a: None) if args.json else print
    say("predict / update (one re-observed landmark) time vs mapped landmarks, one core")
    say(f"{'estimator':12s} " + " ".join(f"{n:>9d}" for n in sizes) + "  exponent")
    for name in names:
        if not lmkf.estimator_class(name).builds_map:
            say(f"{name:12s} (builds no map: not scaled with the map size)")
            continue
        pred, upd, ep, eu = scaling(name, sizes, args.quick)
        out["scaling"][name] = dict(predict_exponent=ep, update_exponent=eu,
                                    predict_us={str(n): 1e6 * t for n, t in pred.items()},
                                    update_us={str(n): 1e6 * t for n, t in upd.items()})
        say(f"{name + ' pred':12s} " + " ".join(f"{1e6 * pred[n]:7.1f}us" for n in sizes) + f"  {ep:5.2f}")
        say(f"{name + ' upd':12s} " + " ".join(f"{1e6 * upd[n]:7.1f}us" for n in sizes) + f"  {eu:5.2f}")
    dense = dense_kf_update_time(139)
    lmkf_upd = out["scaling"].get("lmkf", {}).get("update_us", {}).get("139")
    speedup = dense * 1e6 / lmkf_upd if lmkf_upd else float("nan")
    out["dense_kf_update_us_139"] = 1e6 * dense
    out["lmkf_update_speedup_vs_dense_kf"] = speedup
    say(f"\ndense filterpy KalmanFilter update at 139 landmarks: {1e6 * dense:.0f} us "
        f"(LMKF {speedup:.0f}x faster)")

    log, info = closed_loop_log(args.log, args.quick)
    out["log"] = info
    secs, cpu, rmse = replays(names, log, 1 if args.quick else args.rounds)
    say(f"\nwhole replay of {info['source']} closed_loop ({info['steps']} steps, {info['duration_s']:.0f} s, "
        f"{info['landmarks']} landmarks, median of {1 if args.quick else args.rounds})")
    say(f"  {'estimator':12s} {'wall s':>8s} {'real time':>10s} {'CPU s':>8s} {'real time':>10s} {'x LMKF':>7s}")
    lm_cpu = cpu.get("lmkf")
    for name in names:
        rt, rc = info["duration_s"] / secs[name], info["duration_s"] / cpu[name]
        x_lmkf = cpu[name] / lm_cpu if lm_cpu else float("nan")
        out["replay"][name] = dict(seconds=secs[name], realtime_factor=rt, cpu_seconds=cpu[name],
                                   realtime_factor_cpu=rc, x_lmkf=x_lmkf, rmse_position_m=rmse[name])
        say(f"  {name:12s} {secs[name]:8.3f} {rt:9.0f}x {cpu[name]:8.3f} {rc:9.0f}x {x_lmkf:6.2f}x   "
            f"(RMSE {rmse[name]:.3f} m)")
    # relative speeds from CPU time (the work; wall time on a shared machine adds the waits)
    ekf = out["replay"].get("ekf", {}).get("cpu_seconds")
    lm = out["replay"].get("lmkf", {}).get("cpu_seconds")
    out["lmkf_replay_speedup_vs_ekf"] = ekf / lm if ekf and lm else float("nan")
    if getattr(args, "profile", False):
        out["profile"] = {}
        say("\nwhere the replay time goes (cProfile, one replay; cumulative / own share of it)")
        for name in names:
            rows = profile(name, log)
            out["profile"][name] = [list(r) for r in rows]
            say(f"  {name}")
            for fn, cum, own, calls in rows:
                say(f"    {fn:40s} {100 * cum:5.1f}% {100 * own:5.1f}%  {calls:7d} calls")

    t = {}
    sc = out["scaling"].get("lmkf")
    if sc:
        p = sc["predict_us"]
        t["lmkf_predict_flat_within_2x"] = p[str(sizes[-1])] / p[str(sizes[0])] <= 2.0
    t["lmkf_update_20x_dense_kf"] = speedup >= 20
    if ekf and lm:
        t["ekf_replay_within_3x_lmkf"] = ekf <= 3 * lm
    for other in ("unfs", "ickf"):
        if other in out["replay"] and ekf:
            t[f"{other}_within_3x_ekf"] = out["replay"][other]["cpu_seconds"] <= 3 * ekf
    if lm:
        t["lmkf_replay_5000x_realtime"] = out["replay"]["lmkf"]["realtime_factor"] >= 5000
    out["targets"] = t
    if args.json:
        print(json.dumps(out))
    else:
        print(f"\nLMKF replay {out['lmkf_replay_speedup_vs_ekf']:.2f}x faster than EKF (paper: 1.16x)")
        print("targets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in t.items())
              + ("  (--quick: smoke test, not the benchmark's figures)" if args.quick else ""))
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="lmkf-gym bench filters", description=__doc__.splitlines()[0])
    add_arguments(parser)
    ns = parser.parse_args()
    try:
        sys.exit(_run(ns))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
