"""Ways of threading the batched env's step, side by side in one process: committed versions of
envs/vector.py against this checkout's (the earlier candidates: shares.py).

Run from a checkout:  PYTHONPATH=tests/checkout python docs/results/batched_env/variants.py \
    NAME=VECTOR.py [NAME=VECTOR.py ...] [N ...]   where each VECTOR.py is an earlier
    envs/vector.py (``git show REV:envs/vector.py > /tmp/vector_REV.py``; commands.sh).

Rows, all CarSlamNav (lmkf, level 1, random worlds) sub-envs reset with seed 0 and driven with
the same actions (1-2 m/s, steering +-0.2 rad: episodes end on trees and reach their time
limit, so autoresets are included), in alternating rounds of 24 steps so that the machine's
load falls on every row alike:

* ``one env``: one ``CarSlamNavEnv`` stepped N times per row step (``reset`` when done): the
  bench's "one env";
* ``loop of N``: a Python loop over N ``CarSlamNavEnv`` (``reset`` when done);
* ``1 thread``: this checkout's BatchedEnv with physics_threads=1 (everything in this thread);
* ``this``: this checkout's BatchedEnv, physics_threads=2;
* ``NAME``: the BatchedEnv of each VECTOR.py given, physics_threads=2.

Printed: wall and CPU (process_time: all threads) per env-step over all rounds, the CPU over
the wall (how much of the 2 cores the row uses), the speed against one env (all rounds, and
the median of the rounds' ratios: the machine's speed drifts by 10-30 % from minute to
minute), and whether every batched row's outputs equal the 1-thread row's (observations,
rewards, terminations, truncations: np.array_equal).
"""

import importlib.util
import sys
import time

import numpy as np

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.envs import vector
from lmkf_gym.envs.car_nav import CarSlamNavEnv

KW = dict(estimator="lmkf", scenario="random", difficulty=1)
ROUNDS, STEPS = 10, 24


def load(name, path):
    spec = importlib.util.spec_from_file_location(f"vector_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class One:
    """One single env, stepped n times per step()."""

    def __init__(self, n):
        self.n, self.env = n, CarSlamNavEnv(**KW)

    def reset(self, seed):
        self.env.reset(seed=seed)

    def step(self, actions):
        for a in actions:
            o = self.env.step(a)
            if o[2] or o[3]:
                self.env.reset()

    def close(self):
        self.env.close()


class Loop:
    """N single envs in a Python loop (what gym's SyncVectorEnv does, without its batching)."""

    def __init__(self, n):
        self.envs = [CarSlamNavEnv(**KW) for _ in range(n)]

    def reset(self, seed):
        for i, e in enumerate(self.envs):
            e.reset(seed=seed + i)

    def step(self, actions):
        for e, a in zip(self.envs, actions):
            o = e.step(a)
            if o[2] or o[3]:
                e.reset()

    def close(self):
        for e in self.envs:
            e.close()


def run(n, variants):
    rows = {"one env": One(n), "loop of N": Loop(n),
            "1 thread": vector.BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=1),
            "this": vector.BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=2)}
    for name, mod in variants.items():
        rows[name] = mod.BatchedEnv([lambda: CarSlamNavEnv(**KW)] * n, physics_threads=2)
    for e in rows.values():
        e.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [np.column_stack([rng.uniform(1.0, 2.0, n), rng.uniform(-0.2, 0.2, n)])
            for _ in range(5 + ROUNDS * STEPS)]
    for a in acts[:5]:                     # warm
        for e in rows.values():
            e.step(a)
    cpu, wall = {k: 0.0 for k in rows}, {k: 0.0 for k in rows}
    ratios = {k: [] for k in rows}
    same = {k: True for k in rows if k not in ("one env", "loop of N", "1 thread")}
    names = list(rows)
    for r in range(ROUNDS):
        block = acts[5 + r * STEPS:5 + (r + 1) * STEPS]
        outs = {}
        for name in (names if r % 2 == 0 else names[::-1]):
            e = rows[name]
            c, t = time.process_time(), time.perf_counter()
            outs[name] = [e.step(a) for a in block]
            cpu[name] += time.process_time() - c
            w = time.perf_counter() - t
            wall[name] += w
            ratios[name].append(w)
        one = ratios["one env"][-1]
        for name in rows:
            ratios[name][-1] = one / ratios[name][-1]
        for name in same:
            for (oa, ra, ta, ua, _), (ob, rb, tb, ub, _) in zip(outs["1 thread"], outs[name]):
                same[name] &= (np.array_equal(ra, rb) and np.array_equal(ta, tb) and np.array_equal(ua, ub)
                               and all(np.array_equal(oa[k], ob[k]) for k in oa))
    for e in rows.values():
        e.close()
    per = 1e6 / (ROUNDS * STEPS * n)
    return {k: (wall[k] * per, cpu[k] * per, float(np.median(ratios[k]))) for k in rows}, same


if __name__ == "__main__":
    variants = {a.split("=", 1)[0]: load(*a.split("=", 1)) for a in sys.argv[1:] if "=" in a}
    ns = [int(a) for a in sys.argv[1:] if "=" not in a] or [4, 16, 64]
    print(f"us per env-step: wall, CPU (all threads), CPU/wall; {ROUNDS} alternating rounds of {STEPS} steps")
    for n in ns:
        res, same = run(n, variants)
        w1 = res["one env"][0]
        for name, (w, c, med) in res.items():
            eq = f"   same outputs as 1 thread: {same[name]}" if name in same else ""
            print(f"N={n:>3} {name:<12} wall {w:6.1f}  CPU {c:6.1f}  cores {c / w:4.2f}  "
                  f"speed vs one env {w1 / w:4.2f}x (median of rounds {med:4.2f}x){eq}", flush=True)
