"""Per-part cost of the batched env per env-step, and the physics of N cars three ways.

Run from a checkout:  PYTHONPATH=tests/checkout python docs/results/batched_env/profile_parts.py
[N ...] (commands.sh). Everything is measured side by side in one process.

Parts (CPU time per env-step, us, each thread's ``time.thread_time``, summed over the threads;
exclusive: a part's time leaves out the parts timed inside it): ``begin`` (action check,
steering rate, controls), ``physics`` (the control period's mj_step), ``sensors`` (odometry,
compass and detection noise, ray casts), ``task`` (reward, termination), ``estimator`` (the
feeding loop: predict + compass + update), ``keys`` (the rest of the SLAM observer: checks,
nearest landmarks, route keys, info), ``reset`` (the autoresets: a new random world, the
estimator rebuilt, less the parts above inside them), ``rest`` (the process's CPU less all of
these: batching the observations and infos, the threads' hand-offs, the timers themselves, about
1 us a timed call). ``CPU`` is the process's CPU per env-step with the default 2 threads;
``wall`` its wall time; ``wall 1t`` the same env with ``physics_threads=1`` (every sub-env in
this thread), in alternating blocks of 50 steps with the 2-thread one. ``python`` = CPU less
physics (what holds the GIL); ``hidden`` = the share of the physics that ran beside another
sub-env's Python, (python + physics - wall) / physics on the 2 threads (0 %: none; 100 %: all;
a free 2-core machine bounds the wall by max(python, (python + physics) / 2)).

Physics of N cars (the "ceiling": fixed controls, no sensors, no estimator): a Python loop of
``mj_step(m, d, nstep=10)``, the same split over a 2-thread pool, and
``mujoco.rollout.Rollout(nthread=2)`` with one pooled model per car (a state in, the last
state back each control period).
"""

import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import mujoco
import mujoco.rollout as rollout
import numpy as np

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.envs import car_nav, car_sensors, slam_observer, task
from lmkf_gym.lmkf import feeding

NS = [int(a) for a in sys.argv[1:]] or [1, 16, 64]
STEPS, BLOCK = 300, 50
PARTS = ["begin", "physics", "sensors", "task", "estimator", "keys", "reset"]

acc = {}                    # (thread id, part) -> exclusive CPU seconds: one writer per key
local = threading.local()   # per thread: the stack of nested timed calls' times


def timed(cls, name, part):
    fn = getattr(cls, name)

    def wrapper(*a, **k):
        stack = local.__dict__.setdefault("stack", [])
        stack.append(0.0)
        t = time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            dt = time.thread_time() - t
            inner = stack.pop()
            key = (threading.get_ident(), part)
            acc[key] = acc.get(key, 0.0) + dt - inner
            if stack:
                stack[-1] += dt
    wrapper.__wrapped__ = fn
    setattr(cls, name, wrapper)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024.0


def profile(n):
    before = rss_mb()
    venvs = {t: gym.make_vec("LMKF/CarSlamNav-v0", num_envs=n, vectorization_mode="vector_entry_point",
                             estimator="lmkf", scenario="random", difficulty=1, physics_threads=t) for t in (2, 1)}
    rng = np.random.default_rng(0)
    for v in venvs.values():
        v.reset(seed=0)
    built = rss_mb()
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)]) for _ in range(STEPS + 30)]
    for a in acts[:30]:
        for v in venvs.values():
            v.step(a)
    wall = {2: 0.0, 1: 0.0}
    cpu, parts = 0.0, {}
    for b in range(30, STEPS + 30, BLOCK):
        block = acts[b:b + BLOCK]
        for t in ((2, 1) if b % (2 * BLOCK) else (1, 2)):
            acc.clear()
            w, c = time.perf_counter(), time.process_time()
            for a in block:
                venvs[t].step(a)
            wall[t] += time.perf_counter() - w
            if t == 2:
                cpu += time.process_time() - c
                for (_, part), v in acc.items():
                    parts[part] = parts.get(part, 0.0) + v
    threads = venvs[2].unwrapped._n_threads
    after = rss_mb()
    for v in venvs.values():
        v.close()
    us = 1e6 / (STEPS * n)
    per = {k: parts.get(k, 0.0) * us for k in PARTS}
    per["cpu"] = cpu * us
    per["rest"] = per["cpu"] - sum(per[k] for k in PARTS)
    per["wall"], per["wall 1t"] = wall[2] * us, wall[1] * us
    per["python"] = per["cpu"] - per["physics"]
    per["hidden"] = 100 * (per["python"] + per["physics"] - per["wall"]) / per["physics"] if threads > 1 else 0.0
    per["rss"] = (built - before, after - built)
    return per


def plain_loop(n):
    """CPU per env-step of a Python loop over n gym.make envs (the same work, no batching)."""
    envs = [gym.make("LMKF/CarSlamNav-v0", estimator="lmkf", scenario="random", difficulty=1) for _ in range(n)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    rng = np.random.default_rng(0)
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)]) for _ in range(STEPS + 30)]

    def run(aa):
        for a in aa:
            for e, x in zip(envs, a):
                *_, term, trunc, _ = e.step(x)
                if term or trunc:
                    e.reset()
    run(acts[:30])
    c = time.process_time()
    run(acts[30:])
    cpu = 1e6 * (time.process_time() - c) / (STEPS * n)
    for e in envs:
        e.close()
    return cpu


def physics(n, reps=100):
    envs = [car_sensors.CarSensorsEnv("random", difficulty=1) for _ in range(n)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
        e.physics.set_controls(1.5, 0.1)
    ms = [e.physics.model for e in envs]
    ds = [e.physics.data for e in envs]
    sub = envs[0]._substeps

    def loop(idx):
        for i in idx:
            mujoco.mj_step(ms[i], ds[i], nstep=sub)
    out = {}
    t = time.process_time()
    for _ in range(reps):
        loop(range(n))
    out["loop"] = time.process_time() - t
    pool = ThreadPoolExecutor(2)
    shares = [range(0, n, 2), range(1, n, 2)]
    t = time.process_time()
    for _ in range(reps):
        list(pool.map(loop, shares))
    out["pool2"] = time.process_time() - t
    pool.shutdown()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty((n, mujoco.mj_stateSize(ms[0], spec)))
    for i in range(n):
        mujoco.mj_getState(ms[i], ds[i], state[i], spec)
    ctrl = np.tile(ds[0].ctrl, (n, sub, 1))
    ro = rollout.Rollout(nthread=2)
    scratch = [mujoco.MjData(ms[0]) for _ in range(2)]
    t = time.process_time()
    for _ in range(reps):
        st, _ = ro.rollout(ms, scratch, state, ctrl, nstep=sub)
        state = st[:, -1]
    out["rollout2"] = time.process_time() - t
    ro.close()
    # MuJoCo's own timers of one car's step: the least of 6 runs of 1000 steps (preemption only adds)
    T = mujoco.mjtTimer
    timer = {}
    m0, d = ms[0], ds[0]
    for _ in range(6):
        envs[0].physics.reset()
        envs[0].physics.set_controls(1.5, 0.1)
        for t_ in d.timer:
            t_.duration, t_.number = 0.0, 0
        mujoco.mj_step(m0, d, nstep=1000)
        for name in ("STEP", "POS_COLLISION", "POS_KINEMATICS", "CONSTRAINT", "POS_MAKE", "ADVANCE"):
            t_ = d.timer[getattr(T, f"mjTIMER_{name}")]
            timer[name] = min(timer.get(name, 1e9), 1e6 * t_.duration / 1000)
    for e in envs:
        e.close()
    return {k: 1e6 * v / (reps * n) for k, v in out.items()}, timer


if __name__ == "__main__":
    timed(car_nav.CarNavEnv, "reset", "reset")
    timed(car_sensors.CarSensorsEnv, "step_begin", "begin")
    timed(car_sensors.CarSensorsEnv, "step_physics", "physics")
    timed(car_sensors.CarSensorsEnv, "_observe", "sensors")
    timed(task.NavigationTask, "step", "task")
    timed(slam_observer.SlamObserver, "step", "keys")
    timed(feeding.Feeder, "data", "estimator")
    timed(feeding.Feeder, "motion", "estimator")
    single = gym.make("LMKF/CarSlamNav-v0", estimator="lmkf", scenario="random", difficulty=1)
    single.reset(seed=0)
    rng = np.random.default_rng(0)
    t, c = time.perf_counter(), time.process_time()
    for _ in range(STEPS):
        *_, term, trunc, _ = single.step(np.array([rng.uniform(1.0, 2.0), rng.uniform(-0.2, 0.2)]))
        if term or trunc:
            single.reset()
    one_wall = 1e6 * (time.perf_counter() - t) / STEPS
    one = 1e6 * (time.process_time() - c) / STEPS
    single.close()
    print(f"one CarSlamNav env (gym.make, lmkf, level 1, timers on): {one:.0f} us CPU per step ({one_wall:.0f} us wall)")
    cols = PARTS + ["rest", "cpu", "wall", "wall 1t", "python", "hidden"]
    print("batched env, us per env-step (parts: CPU of all threads; hidden: % of the physics): N  "
          + "  ".join(f"{c:>9}" for c in cols))
    for n in NS:
        p = profile(n)
        print(f"{n:>4}  " + "  ".join(f"{p[c]:9.1f}" for c in cols)
              + f"   RSS +{p['rss'][0]:.0f} MB built (both), +{p['rss'][1]:.1f} MB over the steps", flush=True)
    print("a Python loop over N gym.make envs (no batching), us CPU per env-step: " +
          ", ".join(f"N={n}: {plain_loop(n):.0f}" for n in NS))
    print("physics of N cars, us CPU per car-step (10 substeps, fixed controls): N  loop  pool(2)  Rollout(2)")
    for n in NS:
        ph, timer = physics(n)
        print(f"{n:>4}  {ph['loop']:6.1f}  {ph['pool2']:7.1f}  {ph['rollout2']:9.1f}")
    print("MuJoCo timers of one level-1 car (126 tree slots), us per mj_step, least of 6 x 1000 steps: " +
          ", ".join(f"{k.lower()} {v:.1f}" for k, v in timer.items()))
