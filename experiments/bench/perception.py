"""``lmkf-gym bench perception``: the lidar tree extractor against the simulator's truth.

For each world (the stored ``closed_loop``, whole route, and a cluttered random world:
``models.random_scenario(seed, clutter_per_100m=..., radius_range_m=(0.1, 0.5))``), the car
follows the route on its true pose (waypoint follower, 3 m/s) in ``LMKF/CarSensors-v0`` with
``landmark_source="lidar"`` and the default lidar noise. At every observation epoch:

* **truth**: the trunks the oracle sees (centre within the landmark range, in the field of
  view, the ray to the centre not blocked: ``env.clean_readings``);
* **detections**: the extractor's, each matched to the true trunk within 0.5 m of its
  centre (``info["true_ids"]``, -1: false).

It reports, per range bin of 5 m: recall (visible trunks detected / visible, by true range),
precision (true detections / detections, by detected range), bias and standard deviation of
range and bearing against the true centre; overall: false detections per scan, duplicates, the
mean NEES of the fit's (range, bearing) covariance (2 if consistent), and the extraction time
per scan (the extractor alone, on the recorded noisy scans: median and 95th percentile by the
wall clock and the median of the thread's CPU time, with the machine's load average, since the
2 cores are shared). Then env steps/s in lidar and in
oracle mode, timed in alternating rounds on the same actions: the ratio lidar / oracle (target
>= 0.7, i.e. lidar mode costs at most 30 %), by the wall clock and by the thread's CPU time
(less disturbed by other processes on a loaded machine), and the RMS errors that
:mod:`lmkf.perception.model` turns into the noise the filters assume.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from lmkf_gym.experiments.bench.checks import Check
from lmkf_gym.lmkf.perception import model

BINS_M = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0)
TARGET_EXTRACT_US = 200.0
TARGET_RATIO = 0.7


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--speed", type=float, default=3.0, help="driving speed (m/s)")
    parser.add_argument("--max-steps", type=int, default=None, help="stop each run after this many steps")
    parser.add_argument("--clutter-seed", type=int, default=1, help="seed of the cluttered random world")
    parser.add_argument("--clutter-per-100m", type=float, default=10.0, help="clutter objects per 100 m")
    parser.add_argument("--rounds", type=int, default=8, help="alternating rounds of the steps/s timing")
    parser.add_argument("--round-steps", type=int, default=400, help="control steps per timing round")


def cluttered_world(seed: int = 1, clutter_per_100m: float = 10.0):
    """The cluttered random world of this benchmark (and of the ``perception`` sweep)."""
    # deferred: loads mujoco, kept out of the command's parser
    from lmkf_gym.models.scenario_construction import random_scenario

    return random_scenario(seed, kind="loop", size_m=150.0, landmarks_per_100m=10.0,
                           radius_range_m=(0.1, 0.5), clutter_per_100m=clutter_per_100m,
                           name=f"cluttered_{seed}")


def measure(scenario, *, speed_mps: float = 3.0, noise=None, seed: int = 0, max_steps: int | None = None) -> dict:
    """Drive ``scenario`` once in lidar mode and compare detections with the truth (see the
    module docstring). Returns a dict of the statistics and the raw per-detection errors."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs.car_sensors import CarSensorsEnv

    env = CarSensorsEnv(scenario, noise, landmark_source="lidar", max_detections=128)
    sc = env.scenario
    lm = np.asarray(sc.landmarks, dtype=float)
    follower = WaypointFollower(sc.waypoints, speed_mps)
    obs, info = env.reset(seed=seed)
    limit = max_steps or int(3 * sc.path_length / speed_mps / env.dt)
    vis_r, vis_hit = [], []               # visible trunks: true range, detected?
    det_r, det_true = [], []              # detections: detected range, true?
    err_r, err_b, true_r, nees = [], [], [], []
    scans, n_false, n_dup, n_epochs = [], 0, 0, 0
    k = 0
    while True:
        if info["epoch"]:
            n_epochs += 1
            x, y, th = info["true_pose"]
            clean = env.clean_readings
            m = obs["det_mask"] == 1
            tids = info["true_ids"]
            found = set(tids[tids >= 0].tolist())
            n_dup += int(np.sum(tids >= 0)) - len(found)
            vis_r.extend(clean.det_range.tolist())
            vis_hit.extend(int(i) in found for i in clean.det_id)
            det = env.tree_detector.last
            scans.append(obs["scan"].copy())
            for j, (r, b, t) in enumerate(zip(obs["det_range"][m], obs["det_bearing"][m], tids)):
                det_r.append(r)
                det_true.append(t >= 0)
                if t < 0:
                    n_false += 1
                    continue
                dx, dy = lm[t, 0] - x, lm[t, 1] - y
                rt = math.hypot(dx, dy)
                e = np.array([r - rt, (b - math.atan2(dy, dx) + th + math.pi) % (2 * math.pi) - math.pi])
                err_r.append(e[0])
                err_b.append(e[1])
                true_r.append(rt)
                nees.append(float(e @ np.linalg.solve(det.covs[j], e)))
        if follower.done or k >= limit:
            break
        obs, _, _, trunc, info = env.step(np.asarray(follower.act(info["true_pose"], env.dt)))
        k += 1
        if trunc:
            break
    extractor = env.tree_detector.extractor
    env.close()
    times, cpu = [], []
    for s in scans:
        t0, c0 = time.perf_counter(), time.thread_time()
        extractor(s)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    vis_r, vis_hit = np.array(vis_r), np.array(vis_hit, dtype=bool)
    det_r, det_true = np.array(det_r), np.array(det_true, dtype=bool)
    err_r, err_b, true_r = np.array(err_r), np.array(err_b), np.array(true_r)
    bins = []
    for lo, hi in zip(BINS_M[:-1], BINS_M[1:]):
        v = (vis_r >= lo) & (vis_r < hi)
        d = (det_r >= lo) & (det_r < hi)
        e = (true_r >= lo) & (true_r < hi)
        bins.append(dict(
            range_m=[lo, hi], visible=int(v.sum()), detections=int(d.sum()),
            recall=float(vis_hit[v].mean()) if v.any() else float("nan"),
            precision=float(det_true[d].mean()) if d.any() else float("nan"),
            range_bias_m=float(err_r[e].mean()) if e.any() else float("nan"),
            range_std_m=float(err_r[e].std()) if e.sum() > 1 else float("nan"),
            bearing_bias_deg=float(np.degrees(err_b[e].mean())) if e.any() else float("nan"),
            bearing_std_deg=float(np.degrees(err_b[e].std())) if e.sum() > 1 else float("nan")))
    t_us = 1e6 * np.array(times)
    return dict(
        scenario=sc.name, steps=k + 1, epochs=n_epochs, landmarks=int(sc.n_landmarks),
        clutter_objects=int(sc.clutter.shape[0]), visible=int(vis_r.size), detections=int(det_r.size),
        recall=float(vis_hit.mean()) if vis_r.size else float("nan"),
        precision=float(det_true.mean()) if det_r.size else float("nan"),
        false_per_scan=n_false / max(n_epochs, 1), duplicates=n_dup,
        range_bias_m=float(err_r.mean()), range_std_m=float(err_r.std()),
        range_rms_m=float(np.sqrt(np.mean(err_r ** 2))),
        bearing_bias_deg=float(np.degrees(err_b.mean())), bearing_std_deg=float(np.degrees(err_b.std())),
        bearing_rms_deg=float(np.degrees(np.sqrt(np.mean(err_b ** 2)))),
        mean_nees=float(np.mean(nees)), median_nees=float(np.median(nees)),
        extract_us_median=float(np.median(t_us)), extract_us_p95=float(np.percentile(t_us, 95)),
        extract_cpu_us_median=float(np.median(1e6 * np.array(cpu))),
        bins=bins)


def steps_per_second(scenario, *, rounds: int = 8, steps: int = 400, speed_mps: float = 3.0) -> dict:
    """Env steps/s with landmark_source "lidar" vs "oracle" (lidar off), alternating rounds on
    the same actions; the ratio is the median of the ratios of adjacent rounds."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs.car_sensors import CarSensorsEnv

    envs = {src: CarSensorsEnv(scenario, landmark_source=src) for src in ("oracle", "lidar")}
    sc = envs["oracle"].scenario
    follower = WaypointFollower(sc.waypoints, speed_mps)
    _, info = envs["oracle"].reset(seed=0)
    actions = []
    for _ in range(steps):
        a = np.asarray(follower.act(info["true_pose"], envs["oracle"].dt))
        actions.append(a)
        _, _, _, _, info = envs["oracle"].step(a)
    rates = {"oracle": [], "lidar": []}
    cpu = {"oracle": [], "lidar": []}
    for i in range(rounds):
        order = ("oracle", "lidar") if i % 2 == 0 else ("lidar", "oracle")
        for src in order:
            env = envs[src]
            env.reset(seed=0)
            t0, c0 = time.perf_counter(), time.thread_time()
            for a in actions:
                env.step(a)
            rates[src].append(steps / (time.perf_counter() - t0))
            cpu[src].append(steps / max(time.thread_time() - c0, 1e-9))
    for env in envs.values():
        env.close()
    ratio = float(np.median(np.array(rates["lidar"]) / np.array(rates["oracle"])))
    cpu_ratio = float(np.median(np.array(cpu["lidar"]) / np.array(cpu["oracle"])))
    return dict(oracle_steps_per_s=float(np.median(rates["oracle"])),
                lidar_steps_per_s=float(np.median(rates["lidar"])), lidar_to_oracle=ratio,
                oracle_steps_per_cpu_s=float(np.median(cpu["oracle"])),
                lidar_steps_per_cpu_s=float(np.median(cpu["lidar"])), lidar_to_oracle_cpu=cpu_ratio)


def run(args) -> dict:
    worlds = ["closed_loop", cluttered_world(args.clutter_seed, args.clutter_per_100m)]
    out = {"load_average": list(os.getloadavg()), "speed_mps": args.speed, "worlds": []}
    for w in worlds:
        out["worlds"].append(measure(w, speed_mps=args.speed, max_steps=args.max_steps))
    out["env"] = steps_per_second("closed_loop", rounds=args.rounds, steps=args.round_steps, speed_mps=args.speed)
    cl = out["worlds"][0]
    out["filter_noise"] = dict(measured_range_rms_m=cl["range_rms_m"], measured_bearing_rms_deg=cl["bearing_rms_deg"],
                               model_measured_range_m=model.MEASURED_SIGMA_R_M,
                               model_measured_bearing_deg=math.degrees(model.MEASURED_SIGMA_PHI_RAD),
                               assumed_range_m=model.ASSUMED_SIGMA_R_M,
                               assumed_bearing_deg=math.degrees(model.ASSUMED_SIGMA_PHI_RAD))
    return out


def checks(out: dict) -> list[Check]:
    """Extraction time per scan in each world and the lidar / oracle env rate."""
    rows = [Check("perception", f"tree extraction per 361-beam scan, {w['scenario']} (median, thread CPU)",
                  w["extract_cpu_us_median"], TARGET_EXTRACT_US, op="<=", unit="us", digits=0)
            for w in out["worlds"]]
    e = out["env"]
    rows += [Check("perception", "CarSensors lidar mode vs oracle mode, steps/s (thread CPU)",
                   e["lidar_to_oracle_cpu"], TARGET_RATIO),
             Check("perception", "CarSensors lidar mode vs oracle mode, steps/s (wall)", e["lidar_to_oracle"],
                   TARGET_RATIO)]
    return rows


def main(args) -> int:
    out = run(args)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"bench perception: lidar tree extractor vs truth, {args.speed} m/s, load average "
          + " ".join(f"{v:.1f}" for v in out["load_average"]))
    for w in out["worlds"]:
        print(f"\n  {w['scenario']}: {w['landmarks']} trees, {w['clutter_objects']} clutter objects, "
              f"{w['epochs']} scans, {w['visible']} visible trunks, {w['detections']} detections")
        print(f"  recall {w['recall']:.3f}  precision {w['precision']:.3f}  false/scan "
              f"{w['false_per_scan']:.3f}  duplicates {w['duplicates']}  NEES mean {w['mean_nees']:.2f} "
              f"(median {w['median_nees']:.2f}; 2 = consistent)")
        print(f"  range error {1e3 * w['range_bias_m']:+.1f} +- {1e3 * w['range_std_m']:.1f} mm, bearing error "
              f"{w['bearing_bias_deg']:+.4f} +- {w['bearing_std_deg']:.4f} deg")
        print(f"  extraction {w['extract_us_median']:.0f} us median, {w['extract_us_p95']:.0f} us p95 per scan "
              f"by the wall clock, {w['extract_cpu_us_median']:.0f} us median of this thread's CPU time "
              f"(target <= {TARGET_EXTRACT_US:.0f})")
        print("    range m   visible  recall  detections  precision  range bias/std mm   bearing bias/std deg")
        for b in w["bins"]:
            print(f"    {b['range_m'][0]:4.0f}-{b['range_m'][1]:<4.0f} {b['visible']:7d}  {b['recall']:6.3f}  "
                  f"{b['detections']:10d}  {b['precision']:9.3f}  {1e3 * b['range_bias_m']:+7.1f} / "
                  f"{1e3 * b['range_std_m']:5.1f}     {b['bearing_bias_deg']:+.4f} / {b['bearing_std_deg']:.4f}")
    e = out["env"]
    print(f"\n  env steps/s (closed_loop): oracle {e['oracle_steps_per_s']:.0f}, lidar {e['lidar_steps_per_s']:.0f}, "
          f"lidar/oracle {e['lidar_to_oracle']:.3f} (target >= {TARGET_RATIO}); per CPU second of this thread: "
          f"oracle {e['oracle_steps_per_cpu_s']:.0f}, lidar {e['lidar_steps_per_cpu_s']:.0f}, "
          f"ratio {e['lidar_to_oracle_cpu']:.3f}")
    f = out["filter_noise"]
    print(f"  filter noise in lidar mode: measured RMS {1e3 * f['measured_range_rms_m']:.1f} mm, "
          f"{f['measured_bearing_rms_deg']:.4f} deg (lmkf.perception.model states {1e3 * f['model_measured_range_m']:.1f} mm, "
          f"{f['model_measured_bearing_deg']:.4f} deg; filters assume {1e3 * f['assumed_range_m']:.0f} mm, "
          f"{f['assumed_bearing_deg']:.3f} deg)")
    return 0
