"""``lmkf-gym bench env``: CarSlamNav steps/s per estimator next to the raw CarSensors env.

Both are timed in the same process, interleaved, on ``closed_loop`` from the start pose, with
Bailey's waypoint follower driving (on the true pose for the raw env, on the estimate for
CarSlamNav, with a 5 m lookahead), so both see the same physics, sensing and landmark density.
An episode that ends inside the timed steps (a crash) is reset and the timing goes on. Each env is timed
``--repeats`` times for ``--steps`` control steps after ``--warmup`` steps; the best rate of
the repeats is reported (the least disturbed by other processes on a shared machine). Each
estimator's round follows a raw-env round of its own, and the ratio to raw is the median of
these paired ratios, so a change of the machine's speed during the run (a shared host) does
not enter it the way the best raw rate of the whole run would.
Target: with LMKF the wrapper keeps >= 50 % of the raw env's rate.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from experiments.cli.args import estimator_list

    import lmkf

    parser.add_argument("--estimators", type=estimator_list, default=",".join(lmkf.slam_estimators()),
                        help="comma-separated names of lmkf.ESTIMATORS (default: every one that builds a map)")
    parser.add_argument("--scenario", choices=("closed_loop", "open_loop"), default="closed_loop")
    parser.add_argument("--steps", type=_positive_int, default=2000, help="timed control steps per repeat")
    parser.add_argument("--warmup", type=_positive_int, default=200, help="untimed steps first")
    parser.add_argument("--repeats", type=_positive_int, default=5,
                        help="timed repeats (best rate kept, median paired ratio)")
    parser.add_argument("--speed", type=float, default=3.0, help="commanded speed (m/s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _rate(make_env, act, steps: int, warmup: int, reset_driver=lambda: None) -> float:
    env = make_env()
    try:
        obs, info = env.reset(seed=0)
        for _ in range(warmup):
            obs, _, term, trunc, info = env.step(act(obs, info))
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(act(obs, info))
            if term or trunc:  # e.g. a crash: start again (the reset is timed too)
                reset_driver()
                obs, info = env.reset()
        return steps / (time.perf_counter() - t0)
    finally:
        env.close()


def measure(estimators, scenario="closed_loop", steps=2000, warmup=200, repeats=3, speed=3.0) -> dict:
    """Best-of-``repeats`` steps/s of the raw env and of CarSlamNav per estimator."""
    import models
    from agents import EstimateFollower, WaypointFollower
    from envs.car_nav import CarSlamNavEnv
    from envs.car_sensors import CarSensorsEnv
    from lmkf.noise import NoiseConfig

    waypoints = models.load_scenario(scenario).waypoints
    noise = NoiseConfig()

    def raw():
        f = WaypointFollower(waypoints, speed)
        return (lambda: CarSensorsEnv(scenario, noise)), (lambda obs, info: f.act(info["true_pose"], 0.1)), f

    def slam(name):
        f = EstimateFollower(speed)
        return (lambda: CarSlamNavEnv(name, scenario, noise, at_waypoint_m=5.0, at_goal_m=1.0)), \
            (lambda obs, info: f.act(obs, 0.1)), f

    raw_best = 0.0
    best = {n: 0.0 for n in estimators}
    pairs = {n: [] for n in estimators}
    for _ in range(repeats):
        for name in estimators:  # a raw round right before each estimator's round: a pair
            make, act, driver = raw()
            r_raw = _rate(make, act, steps, warmup, driver.reset)
            make, act, driver = slam(name)
            r_slam = _rate(make, act, steps, warmup, driver.reset)
            raw_best, best[name] = max(raw_best, r_raw), max(best[name], r_slam)
            pairs[name].append(r_slam / r_raw)
    out = {"raw_steps_per_s": raw_best, "slam_steps_per_s": best}
    out["ratio_to_raw"] = {n: float(np.median(v)) for n, v in pairs.items()}
    out["ratio_range"] = {n: (float(min(v)), float(max(v))) for n, v in pairs.items()}
    out["lmkf_ratio_to_raw"] = out["ratio_to_raw"].get("lmkf")
    out["config"] = {"scenario": scenario, "steps": steps, "warmup": warmup, "repeats": repeats,
                     "speed_mps": speed, "control_period_s": noise.control_period_s}
    return out


def main(args) -> int:
    estimators = args.estimators if isinstance(args.estimators, list) else args.estimators.split(",")
    res = measure(estimators, args.scenario, args.steps, args.warmup, args.repeats, args.speed)
    if args.json:  # exactly the keys
        print(json.dumps({k: res[k] for k in ("raw_steps_per_s", "slam_steps_per_s", "lmkf_ratio_to_raw")}))
        return 0
    dt = res["config"]["control_period_s"]
    print(f"bench env: {args.scenario}, {args.steps} steps x {args.repeats} repeats (best), v = {args.speed} m/s")
    print(f"  {'env':<24}{'steps/s':>10}{'x real time':>13}{'vs raw':>9}  (paired ratios: median, range)")
    print(f"  {'CarSensors (raw)':<24}{res['raw_steps_per_s']:>10.0f}{res['raw_steps_per_s'] * dt:>13.0f}{1.0:>9.2f}")
    for name, rate in res["slam_steps_per_s"].items():
        lo, hi = res["ratio_range"][name]
        print(f"  {'CarSlamNav ' + name:<24}{rate:>10.0f}{rate * dt:>13.0f}{res['ratio_to_raw'][name]:>9.2f}"
              f"  {lo:.2f}-{hi:.2f}")
    if res["lmkf_ratio_to_raw"] is not None:
        ok = "meets" if res["lmkf_ratio_to_raw"] >= 0.5 else "MISSES"
        print(f"  LMKF wrapper keeps {100 * res['lmkf_ratio_to_raw']:.0f} % of the raw rate ({ok} the 50 % target)")
    return 0
