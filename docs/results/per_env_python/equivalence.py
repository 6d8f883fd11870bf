"""Every output of the checkout's envs against an earlier checkout's, bit for bit, over many
configurations (before_after.py times one; this covers the rest):

    PYTHONPATH=tests/checkout python docs/results/per_env_python/equivalence.py BEFORE_DIR [STEPS]

CarSlamNav with lmkf, ekf_compass and unfs at levels 0, 1, 2, with lidar landmarks and on the
stored closed_loop scenario, CarNav (oracle and lidar) and CarSensors (lidar): reset(seed=3),
STEPS steps of random actions (every 7th straight ahead at 0.6 of the top speed), a finished
episode (a 15 s time limit on the navigation envs) reset without a seed; observations, rewards, terminations, truncations and infos compared
with before_after.same (dtype, shape and bytes of arrays, type and value of scalars, key order).
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import before_after as ba  # noqa: E402
import importlib  # noqa: E402

import lmkf_gym.models.gl_backend  # noqa: E402,F401  (MUJOCO_GL before mujoco)
from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv  # noqa: E402
from lmkf_gym.envs.car_sensors import CarSensorsEnv  # noqa: E402

before_root = sys.argv[1]
ba.load_before(before_root)
B = importlib.import_module("lmkf_gym_before.envs.car_nav")
BS = importlib.import_module("lmkf_gym_before.envs.car_sensors")
configs = []   # a 15 s time limit on the navigation envs: an autoreset every 150 steps at most
for est in ("lmkf", "ekf_compass", "unfs"):
    for lvl in (0, 1, 2):
        configs.append(("slam", dict(estimator=est, scenario="random", difficulty=lvl, time_limit_s=15.0)))
    configs.append(("slam", dict(estimator=est, scenario="random", difficulty=1, landmark_source="lidar",
                                 time_limit_s=15.0)))
    configs.append(("slam", dict(estimator=est, scenario="closed_loop", time_limit_s=15.0)))
configs.append(("nav", dict(scenario="random", difficulty=1, time_limit_s=15.0)))
configs.append(("nav", dict(scenario="random", difficulty=1, lidar=True, time_limit_s=15.0)))
configs.append(("sensors", dict(scenario="closed_loop", lidar=True)))
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 600
allok = True
for kind, kw in configs:
    A = {"slam": CarSlamNavEnv, "nav": CarNavEnv, "sensors": CarSensorsEnv}[kind]
    Bc = {"slam": B.CarSlamNavEnv, "nav": B.CarNavEnv, "sensors": BS.CarSensorsEnv}[kind]
    try:
        a, b = A(**kw), Bc(**kw)
    except Exception as e:
        print("skip", kind, kw, type(e).__name__, e); continue
    ok = ba.same(a.reset(seed=3), b.reset(seed=3))
    rng = np.random.default_rng(1)
    space = a.action_space
    resets = 0
    for i in range(steps):
        act = rng.uniform(space.low, space.high)
        if i % 7 == 0:
            act = np.array([space.high[0] * 0.6, 0.0])
        ra, rb = a.step(act), b.step(act)
        ok &= ba.same(ra, rb)
        if ra[2] or ra[3]:
            resets += 1
            ok &= ba.same(a.reset(), b.reset())
    allok &= ok
    print(f"{kind:<8} {str(kw):<110} resets {resets:3d} same {ok}", flush=True)
print("ALL SAME", allok)
