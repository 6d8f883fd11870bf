"""The batched env before and after a change, side by side in one process (CPU and wall).

Run from a checkout:  PYTHONPATH=tests/checkout python docs/results/batched_env/before_after.py \
    BEFORE.py [N ...]   where BEFORE.py is the earlier envs/vector.py (e.g. ``git show
    REV:envs/vector.py > /tmp/vector_before.py``); commands.sh. Both BatchedEnvs step the same
    CarSlamNav sub-envs (lmkf, level 1, random worlds, reset(seed=0)) with the same actions,
    in alternating rounds of 50 steps (the shared machine's load falls on both alike); the
    table has CPU (process_time: both physics threads) and wall per env-step, and checks that
    both give the same observations and rewards (np.array_equal). Rounds of the same code
    differ by up to ~10 % on the loaded machine (the threads=1 row of an unchanged physics
    path showed 1.09x), so the batching itself is also timed alone: both implementations'
    ``_batched_obs`` + ``_batched_infos`` on the same sub-env outputs (the least of 5 x 200).
"""

import importlib.util
import sys
import time
import timeit

import gymnasium as gym
import numpy as np

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.envs import vector
from lmkf_gym.envs.car_nav import CarSlamNavEnv

KW = dict(estimator="lmkf", scenario="random", difficulty=1)
ROUNDS, STEPS = 6, 50


def load(path):
    spec = importlib.util.spec_from_file_location("vector_before", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run(n, before, threads):
    envs = {"before": before.BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=threads),
            "after": vector.BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=threads)}
    for e in envs.values():
        e.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)])
            for _ in range(ROUNDS * STEPS)]
    cpu, wall = {k: 0.0 for k in envs}, {k: 0.0 for k in envs}
    same = True
    for r in range(ROUNDS):
        block = acts[r * STEPS:(r + 1) * STEPS]
        outs = {}
        for name, e in (envs.items() if r % 2 == 0 else reversed(envs.items())):
            c, t = time.process_time(), time.perf_counter()
            out = [e.step(a) for a in block]
            cpu[name] += time.process_time() - c
            wall[name] += time.perf_counter() - t
            outs[name] = out
        for (ob, rb, *_), (oa, ra, *_) in zip(outs["before"], outs["after"]):
            same &= np.array_equal(rb, ra) and all(np.array_equal(ob[k], oa[k]) for k in ob)
    batching = {}   # the batching alone, on one step's sub-env outputs (the same for both)
    for name, e in envs.items():
        outs = [sub.step(a) for sub, a in zip(e.envs, acts[0])]
        e._env_obs = [o[0] for o in outs]
        env_infos = [o[4] for o in outs]
        batching[name] = min(timeit.repeat(lambda: (e._batched_obs(), e._batched_infos({}, env_infos)),
                                           number=200, repeat=5)) / 200 * 1e6 / n
    for e in envs.values():
        e.close()
    per = 1e6 / (ROUNDS * STEPS * n)
    return {k: (cpu[k] * per, wall[k] * per, batching[k]) for k in envs}, same


if __name__ == "__main__":
    before = load(sys.argv[1])
    ns = [int(a) for a in sys.argv[2:]] or [1, 16, 64]
    print("us per env-step (CPU, wall), before -> after, same actions, alternating rounds; "
          "batching alone: _batched_obs + _batched_infos wall, least of 5 x 200")
    for threads in (1, 2):
        for n in ns:
            res, same = run(n, before, threads)
            (cb, wb, bb), (ca, wa, ba) = res["before"], res["after"]
            print(f"N={n:>3} threads={threads}: CPU {cb:6.1f} -> {ca:6.1f} ({cb / ca:.2f}x)   "
                  f"wall {wb:7.1f} -> {wa:7.1f} ({wb / wa:.2f}x)   batching alone {bb:5.1f} -> {ba:5.1f}"
                  f"   same outputs: {same}")
