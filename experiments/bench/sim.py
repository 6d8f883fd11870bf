"""``lmkf-gym bench sim``: physics bound vs the CarSensors env, measured side by side.

In one process, on the same ``closed_loop`` world (car + 139 trees):

* ``mj_steps_per_s``: raw ``mujoco.mj_step(model, data, nstep=substeps)`` rate, in MuJoCo steps
  per second, with the drive and steering commands of a waypoint-following run;
* ``env_steps_per_s``: ``gym.make("LMKF/CarSensors-v0")`` control steps per second (default
  noise, 10 Hz control, 10 substeps, landmark epochs every 2 s), replaying the same actions;
* ``ratio_to_physics_bound`` = env_steps_per_s * substeps / mj_steps_per_s (1.0 = the env adds
  no overhead over its physics; target >= 0.7);
* ``realtime_factor`` = env_steps_per_s * control_period_s (simulated seconds per wall-clock
  second; target >= 300).

The two are timed in alternating short rounds (16 rounds of 500 steps by default, the order
swapped every round). Rates are the medians over rounds; the ratio is the median of the ratios
of adjacent (paired) rounds, so a busy shared machine slows both sides of each pair alike. The text output adds the lidar-mode rate (361 beams).
"""

from __future__ import annotations

import json
import time

import lmkf_gym.models.gl_backend  # noqa: F401  # isort: skip  (MUJOCO_GL before mujoco)
import mujoco
import numpy as np

from lmkf_gym.experiments.bench.checks import Check

TARGET_RATIO = 0.7
TARGET_REALTIME = 300.0


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--steps", type=int, default=500, help="control steps per timed round")
    parser.add_argument("--rounds", type=int, default=16, help="alternating timing rounds")


def _actions(env, n: int):
    # deferred: loads gymnasium, kept out of the command's parser
    from lmkf_gym.agents.waypoint_follower import WaypointFollower

    sc = env.unwrapped.scenario
    follower = WaypointFollower(sc.waypoints, 3.0)
    _, info = env.reset(seed=0)
    out = []
    for _ in range(n):
        a = follower.act(info["true_pose"], env.unwrapped.dt)
        out.append(a)
        _, _, _, _, info = env.step(a)
    return out


def _time_env(env, actions) -> float:
    env.reset(seed=0)
    step = env.step
    t0 = time.perf_counter()
    for a in actions:
        step(a)
    return len(actions) / (time.perf_counter() - t0)


def _time_physics(env, actions) -> float:
    u = env.unwrapped
    ph = u.physics
    ph.reset()
    m, d = ph.model, ph.data
    n = u._substeps
    ctrl = d.ctrl
    # the same commands the env would send (computed outside the timed loop)
    cmds = []
    for v, G in actions:
        ph.set_controls(float(v) * np.cos(G), float(G))
        cmds.append(ctrl.copy())
    t0 = time.perf_counter()
    for c in cmds:
        ctrl[:] = c
        mujoco.mj_step(m, d, nstep=n)
    return len(cmds) * n / (time.perf_counter() - t0)


def run_bench_sim(steps: int = 500, rounds: int = 16):
    # deferred: loads gymnasium, kept out of the command's parser
    import gymnasium as gym

    import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)

    env = gym.make("LMKF/CarSensors-v0", scenario="closed_loop")
    lidar_env = gym.make("LMKF/CarSensors-v0", scenario="closed_loop", lidar=True)
    actions = _actions(env, steps)
    _time_env(env, actions[:200])                       # warm-up
    mj, es, ls = [], [], []
    for i in range(max(1, rounds)):
        # alternate the order so neither side always runs first after a pause
        if i % 2:
            es.append(_time_env(env, actions))
            mj.append(_time_physics(env, actions))
        else:
            mj.append(_time_physics(env, actions))
            es.append(_time_env(env, actions))
        if i < 3:
            ls.append(_time_env(lidar_env, actions))
    u = env.unwrapped
    env_rate, mj_rate = float(np.median(es)), float(np.median(mj))
    paired = np.array(es) * u._substeps / np.array(mj)
    result = {
        "mj_steps_per_s": mj_rate,
        "env_steps_per_s": env_rate,
        "ratio_to_physics_bound": float(np.median(paired)),
        "realtime_factor": env_rate * u.dt,
    }
    extra = {"substeps": u._substeps, "control_period_s": u.dt, "lidar_env_steps_per_s": float(np.median(ls)),
             "steps_per_round": steps, "rounds": rounds, "ratio_range": (float(paired.min()), float(paired.max())),
             "best_env_steps_per_s": max(es), "best_mj_steps_per_s": max(mj)}
    env.close()
    lidar_env.close()
    return result, extra


def checks(result: dict) -> list[Check]:
    """The targets of this benchmark against ``result`` (its ``--json`` output)."""
    return [Check("sim", "CarSensors env vs raw `mj_step` (10 substeps), paired rounds",
                  result["ratio_to_physics_bound"], TARGET_RATIO),
            Check("sim", "env real-time factor at 10 Hz control", result["realtime_factor"], TARGET_REALTIME,
                  unit="x", digits=0)]


def main(args) -> int:
    result, extra = run_bench_sim(getattr(args, "steps", 500), getattr(args, "rounds", 16))
    if getattr(args, "json", False):
        print(json.dumps(result))
        return 0
    r = result
    print("bench sim: LMKF/CarSensors-v0 on closed_loop (car + 139 trees), one process")
    print(f"  raw mj_step            {r['mj_steps_per_s']:10.0f} MuJoCo steps/s "
          f"(bound {r['mj_steps_per_s'] / extra['substeps']:.0f} env steps/s at {extra['substeps']} substeps)")
    print(f"  CarSensors env         {r['env_steps_per_s']:10.0f} steps/s")
    print(f"  ratio to physics bound {r['ratio_to_physics_bound']:10.2f}   (target >= {TARGET_RATIO})"
          f"  {'ok' if r['ratio_to_physics_bound'] >= TARGET_RATIO else 'BELOW TARGET'}")
    print(f"  real-time factor       {r['realtime_factor']:10.0f} x (target >= {TARGET_REALTIME:.0f})"
          f"  {'ok' if r['realtime_factor'] >= TARGET_REALTIME else 'BELOW TARGET'}")
    print(f"  lidar mode (361 beams) {extra['lidar_env_steps_per_s']:10.0f} steps/s")
    lo, hi = extra["ratio_range"]
    print(f"  medians of {extra['rounds']} alternating rounds of {extra['steps_per_round']} steps; "
          f"paired ratio range {lo:.2f}-{hi:.2f}; best rounds: {extra['best_mj_steps_per_s']:.0f} MuJoCo "
          f"steps/s, {extra['best_env_steps_per_s']:.0f} env steps/s")
    return 0
