"""The batched env's physics on this thread (``physics_threads=1``: a loop of ``mj_step``) against
the 2-thread pool (the default), side by side in one process: CPU and wall per env-step.

Run from a checkout:  PYTHONPATH=tests/checkout python docs/results/batched_env/threads.py [N ...]
(commands.sh). Two BatchedEnvs of the same CarSlamNav sub-envs (lmkf, level 1, random worlds,
reset(seed=0)) step the same actions in alternating rounds of 50 steps, so the shared machine's
load falls on both alike; both must give the same observations (np.array_equal).
"""

import sys
import time

import numpy as np

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.envs.car_nav import CarSlamNavEnv
from lmkf_gym.envs.vector import BatchedEnv

KW = dict(estimator="lmkf", scenario="random", difficulty=1)
ROUNDS, STEPS = 8, 50


def run(n):
    envs = {t: BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=t) for t in (1, 2)}
    for e in envs.values():
        e.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)])
            for _ in range(ROUNDS * STEPS)]
    cpu, wall, same = {1: 0.0, 2: 0.0}, {1: 0.0, 2: 0.0}, True
    for r in range(ROUNDS):
        block = acts[r * STEPS:(r + 1) * STEPS]
        outs = {}
        for t in ((1, 2) if r % 2 == 0 else (2, 1)):
            c, w = time.process_time(), time.perf_counter()
            outs[t] = [envs[t].step(a)[0] for a in block]
            cpu[t] += time.process_time() - c
            wall[t] += time.perf_counter() - w
        same &= all(np.array_equal(a[k], b[k]) for a, b in zip(outs[1], outs[2]) for k in a)
    for e in envs.values():
        e.close()
    per = 1e6 / (ROUNDS * STEPS * n)
    return {t: (cpu[t] * per, wall[t] * per) for t in (1, 2)}, same


if __name__ == "__main__":
    print("us per env-step (CPU, wall): physics_threads=1 (loop) vs 2 (pool), alternating rounds")
    for n in [int(a) for a in sys.argv[1:]] or [16, 64]:
        res, same = run(n)
        (c1, w1), (c2, w2) = res[1], res[2]
        print(f"N={n:>3}: CPU loop {c1:6.1f}  pool {c2:6.1f} ({c1 / c2:.2f}x)   wall loop {w1:7.1f}  "
              f"pool {w2:7.1f} (pool speed {w1 / w2:.2f}x the loop's)   same outputs: {same}")
