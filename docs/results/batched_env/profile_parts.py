"""Per-part cost of the batched env per env-step, and the physics of N cars three ways.

Run from a checkout:  PYTHONPATH=tests/checkout python docs/results/batched_env/profile_parts.py
(commands.sh). Everything is measured side by side in one process; the machine is shared, so
read the ratios, not the absolute numbers.

Parts (wall time per env-step, us): ``begin`` (action check, steering rate, controls),
``physics`` (the control period's mj_step of every car, on the 2-thread pool), ``sensors``
(odometry, compass and detection noise, ray casts), ``task`` (reward, termination),
``estimator`` (the feeding loop: predict + compass + update), ``keys`` (the rest of the SLAM
observer: checks, nearest landmarks, route keys, info), ``vector`` (the rest: batching the
observations and infos, autoresets).

Physics of N cars (the "ceiling": fixed controls, no sensors, no estimator): a Python loop of
``mj_step(m, d, nstep=10)``, the same split over the 2-thread pool of envs.vector, and
``mujoco.rollout.Rollout(nthread=2)`` with one pooled model per car (a state in, the last
state back each control period).
"""

import sys
import time
from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import mujoco
import mujoco.rollout as rollout
import numpy as np

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.envs import car_sensors, slam_observer, task
from lmkf_gym.lmkf import feeding

NS = [int(a) for a in sys.argv[1:]] or [1, 16, 64]
STEPS = 300

acc = {}


def timed(cls, name, part):
    fn = getattr(cls, name)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[part] = acc.get(part, 0.0) + time.perf_counter() - t
    setattr(cls, name, wrapper)
    return fn


def profile(n):
    venv = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        estimator="lmkf", scenario="random", difficulty=1)
    rng = np.random.default_rng(0)
    venv.reset(seed=0)
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)]) for _ in range(STEPS)]
    for a in acts[:30]:
        venv.step(a)
    acc.clear()
    t = time.perf_counter()
    for a in acts:
        venv.step(a)
    total = time.perf_counter() - t
    venv.close()
    per = {k: 1e6 * v / (STEPS * n) for k, v in acc.items()}
    per["keys"] = per.pop("observer") - per["estimator"]
    per["vector"] = 1e6 * total / (STEPS * n) - sum(per.values())
    per["total"] = 1e6 * total / (STEPS * n)
    return per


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
    t = time.perf_counter()
    for _ in range(reps):
        loop(range(n))
    out["loop"] = time.perf_counter() - t
    pool = ThreadPoolExecutor(2)
    shares = [range(0, n, 2), range(1, n, 2)]
    t = time.perf_counter()
    for _ in range(reps):
        list(pool.map(loop, shares))
    out["pool2"] = time.perf_counter() - t
    pool.shutdown()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty((n, mujoco.mj_stateSize(ms[0], spec)))
    for i in range(n):
        mujoco.mj_getState(ms[i], ds[i], state[i], spec)
    ctrl = np.tile(ds[0].ctrl, (n, sub, 1))
    ro = rollout.Rollout(nthread=2)
    scratch = [mujoco.MjData(ms[0]) for _ in range(2)]
    t = time.perf_counter()
    for _ in range(reps):
        st, _ = ro.rollout(ms, scratch, state, ctrl, nstep=sub)
        state = st[:, -1]
    out["rollout2"] = time.perf_counter() - t
    ro.close()
    # MuJoCo's own timers of one car's step
    d = ds[0]
    mujoco.mj_resetData(ms[0], d)
    envs[0].reset(seed=0)
    envs[0].physics.set_controls(1.5, 0.1)
    for t_ in d.timer:
        t_.duration, t_.number = 0.0, 0
    ms[0].opt.enableflags |= 0  # timers are on by default
    mujoco.mj_step(ms[0], d, nstep=1000)
    T = mujoco.mjtTimer
    timer = {name: d.timer[getattr(T, f"mjTIMER_{name}")].duration / max(1, d.timer[getattr(T, f"mjTIMER_{name}")].number)
             for name in ("STEP", "POS_COLLISION", "POS_MAKE", "CONSTRAINT", "POS_KINEMATICS")}
    for e in envs:
        e.close()
    return {k: 1e6 * v / (reps * n) for k, v in out.items()}, timer


if __name__ == "__main__":
    timed(car_sensors.CarSensorsEnv, "step_begin", "begin")
    timed(car_sensors.CarSensorsEnv, "_observe", "sensors")
    timed(task.NavigationTask, "step", "task")
    timed(slam_observer.SlamObserver, "step", "observer")
    timed(feeding.Feeder, "data", "estimator")
    timed(feeding.Feeder, "motion", "estimator")
    from lmkf_gym.envs import vector
    timed(vector.BatchedEnv, "_physics", "physics")
    single = gym.make("LMKF/CarSlamNav-v0", estimator="lmkf", scenario="random", difficulty=1)
    single.reset(seed=0)
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(STEPS):
        *_, term, trunc, _ = single.step(np.array([rng.uniform(1.0, 2.0), rng.uniform(-0.2, 0.2)]))
        if term or trunc:
            single.reset()
    one = 1e6 * (time.perf_counter() - t) / STEPS
    print(f"one CarSlamNav env (gym.make, lmkf, level 1): {one:.0f} us/step")
    cols = ["begin", "physics", "sensors", "task", "estimator", "keys", "vector", "total"]
    print("batched env, us per env-step: N  " + "  ".join(f"{c:>9}" for c in cols) + "  speed-up vs one env")
    for n in NS:
        p = profile(n)
        print(f"{n:>31}  " + "  ".join(f"{p[c]:9.1f}" for c in cols) + f"  {one / p['total']:.2f}x")
    print("physics of N cars, us per car-step (10 substeps, fixed controls): N  loop  pool(2)  Rollout(2)")
    for n in NS:
        ph, timer = physics(n)
        print(f"{n:>62}  {ph['loop']:6.1f}  {ph['pool2']:7.1f}  {ph['rollout2']:9.1f}")
    print("MuJoCo timers of one level-1 car, us per mj_step: " +
          ", ".join(f"{k.lower()} {1e6 * v:.1f}" if v < 1 else f"{k.lower()} {v:.1f}" for k, v in timer.items()))
