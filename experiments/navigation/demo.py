"""``lmkf-gym demo``: drive a scenario with the waypoint follower on ground truth.

Runs ``LMKF/CarSensors-v0`` (default noise: the paper's Table 1) with
``agents.WaypointFollower`` acting on the true pose, prints a one-screen summary (distance
driven, landmarks seen, detections, simulation speed) and writes a top-down PNG of the true
path, the landmarks and the noisy detections (placed from the true pose) to ``--out``.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from lmkf_gym.experiments.cli.args import output_dir


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("demo", help="drive a scenario on ground truth, summary + PNG",
                              description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="closed_loop", help="scenario name or .json path (default closed_loop)")
    p.add_argument("--speed", type=float, default=3.0, help="commanded speed, m/s (default 3)")
    p.add_argument("--wheelbase", type=float, default=1.0, help="wheelbase D, m (default 1)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many control steps")
    p.add_argument("--out", type=output_dir, default=os.path.join("out", "demo"), help="output directory (default out/demo)")
    p.set_defaults(func=run)


def drive(scenario="closed_loop", speed=3.0, wheelbase=1.0, seed=0, max_steps=None):
    """Drive the route; returns a dict of arrays and counts (see :func:`run`)."""
    # deferred: loads gymnasium, kept out of the command's parser
    import gymnasium as gym

    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    import lmkf_gym.envs as envs  # noqa: F401
    from lmkf_gym.agents.waypoint_follower import WaypointFollower

    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"--speed must be > 0, got {speed!r}")
    env = gym.make("LMKF/CarSensors-v0", scenario=scenario, wheelbase_m=wheelbase)
    u = env.unwrapped
    sc = u.scenario
    follower = WaypointFollower(sc.waypoints, speed)
    obs, info = env.reset(seed=seed)
    limit = max_steps if max_steps is not None else int(3 * sc.path_length / speed / u.dt) + 100
    poses, det_xy, det_ids = [info["true_pose"]], [], []
    n_collision_steps = 0
    unstable = False
    physics_s = 0.0
    t0 = time.perf_counter()
    for k in range(limit):
        if obs["epoch"][0]:
            m = obs["det_mask"] == 1
            x, y, th = info["true_pose"]
            r, b = obs["det_range"][m], obs["det_bearing"][m]
            det_xy.append(np.c_[x + r * np.cos(th + b), y + r * np.sin(th + b)])
            det_ids.append(obs["det_id"][m])
        action = follower.act(info["true_pose"], u.dt)
        if follower.done:
            break
        ts = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(action)
        physics_s += time.perf_counter() - ts
        poses.append(info["true_pose"])
        n_collision_steps += int(info["collision"])
        if truncated or terminated:
            unstable = bool(info["sim_unstable"])
            break
    wall = time.perf_counter() - t0
    env.close()
    poses = np.array(poses)
    steps = len(poses) - 1
    ids = np.concatenate(det_ids) if det_ids else np.zeros(0, dtype=np.int64)
    return {
        "scenario": sc, "poses": poses, "det_xy": np.vstack(det_xy) if det_xy else np.zeros((0, 2)),
        "det_ids": ids, "steps": steps, "sim_time_s": steps * u.dt, "wall_s": wall,
        "env_step_s": physics_s, "collision_steps": n_collision_steps, "unstable": unstable,
        "done": follower.done, "distance_m": float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T))),
        "epochs": len(det_ids), "speed": speed, "wheelbase": wheelbase, "seed": seed, "dt": u.dt,
    }


def plot(result):
    """Top-down figure: route, true path, landmarks (seen / never seen), detections."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    sc = result["scenario"]
    fig, ax = plt.subplots(figsize=(9.5, 7.5))
    seen = np.zeros(sc.n_landmarks, dtype=bool)
    seen[np.unique(result["det_ids"][result["det_ids"] >= 0])] = True
    ax.plot(*sc.waypoints.T, color="0.75", lw=3, label="route (waypoints)", zorder=1)
    ax.plot(*result["poses"][:, :2].T, color="tab:blue", lw=1.2, label="true path", zorder=2)
    if len(result["det_xy"]):
        ax.scatter(*result["det_xy"].T, s=4, color="tab:orange", alpha=0.5, label="detections (noisy)", zorder=5)
    ax.scatter(*sc.landmarks[seen].T, marker="^", s=30, color="tab:green", label="landmark, seen", zorder=4)
    if (~seen).any():
        ax.scatter(*sc.landmarks[~seen].T, marker="^", s=30, facecolor="none", edgecolor="tab:red",
                   label="landmark, never seen", zorder=4)
    ax.plot(*sc.start_pose[:2], "ks", ms=6, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{sc.name}: {result['distance_m']:.0f} m at {result['speed']:g} m/s, "
                 f"{len(result['det_ids'])} detections")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def run(args) -> int:
    res = drive(args.scenario, args.speed, args.wheelbase, args.seed, args.max_steps)
    sc = res["scenario"]
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"demo_{sc.name}.png")
    fig = plot(res)
    fig.savefig(path, dpi=110)
    n_seen = len(np.unique(res["det_ids"][res["det_ids"] >= 0]))
    rate = res["steps"] / max(res["env_step_s"], 1e-9)
    print(f"lmkf-gym demo: {sc.name}, waypoint follower on ground truth, "
          f"{res['speed']:g} m/s, wheelbase {res['wheelbase']:g} m, noise seed {res['seed']}")
    print(f"  route                {sc.path_length:8.1f} m, {sc.n_landmarks} landmarks")
    print(f"  distance driven      {res['distance_m']:8.1f} m in {res['sim_time_s']:.1f} s simulated "
          f"({res['steps']} control steps), route {'completed' if res['done'] else 'NOT completed'}")
    print(f"  landmarks seen       {n_seen:8d} of {sc.n_landmarks}")
    print(f"  detections           {len(res['det_ids']):8d} in {res['epochs']} epochs "
          f"({len(res['det_ids']) / max(res['epochs'], 1):.1f} per epoch)")
    print(f"  collisions           {res['collision_steps']:8d} steps touching a tree"
          + ("   SIM UNSTABLE" if res["unstable"] else ""))
    print(f"  sim speed            {rate:8.0f} env steps/s, {rate * res['dt']:.0f}x real time "
          f"(env.step only; {res['wall_s']:.1f} s wall clock in all)")
    print(f"  figure               {path}")
    return 0
