"""The per-env Python of one env step before and after a change, side by side in one process.

Run from a checkout (commands.sh):  PYTHONPATH=tests/checkout python \
    docs/results/per_env_python/before_after.py BEFORE_DIR [ROUNDS]
where BEFORE_DIR holds an earlier checkout (``git archive REV | tar -x -C BEFORE_DIR``). Its
modules are imported as the package ``lmkf_gym_before`` (their ``lmkf_gym`` imports renamed when
compiled, nothing else changed), the checkout's own as ``lmkf_gym``.

For each estimator, one ``CarSlamNavEnv(estimator=..., scenario="random", difficulty=1)`` of
each version, ``reset(seed=0)``, steps through the same random actions (uniform over the action
space, one fixed generator; a finished episode is reset, outside the timing) step by step,
alternately one first and the other (the shared machine's load falls on both alike), in rounds
of 200 steps. A step is timed in the
three phases the batched env drives (envs.vector): ``step_begin`` + ``step_end`` is the per-env
Python, ``step_physics`` the MuJoCo steps (which release the GIL). Every step's observation,
reward, terminated, truncated and info of the two versions are compared bit for bit (dtype,
shape and bytes of arrays, type and value of scalars, key order of dicts).
The whole is run twice, the two envs built in either order (in an A/A run of one version
against itself the env built second was ~5 % slower). Printed per estimator: the Python per
step in CPU time (``time.thread_time``, which the other processes' load does not inflate; the
clock calls' own cost subtracted) as the mean over all steps and the least of the rounds'
means, in wall time, the physics per step, and the ratios before / after.
"""

import importlib.abc
import importlib.machinery
import importlib.util
import math
import os
import re
import sys
import time

import numpy as np

import lmkf_gym.models.gl_backend  # noqa: F401  (MUJOCO_GL before mujoco)
from lmkf_gym.envs.car_nav import CarSlamNavEnv

STEPS = 200
ESTIMATORS = ("lmkf", "ekf_compass", "unfs")
_NAME = re.compile(rb"\blmkf_gym\b")


class _BeforeLoader(importlib.machinery.SourceFileLoader):
    def get_code(self, fullname):
        source = self.get_data(self.path)
        return compile(_NAME.sub(b"lmkf_gym_before", source), self.path, "exec", dont_inherit=True)


class _BeforeFinder(importlib.abc.MetaPathFinder):
    """``lmkf_gym_before.X.Y`` from BEFORE_DIR/X/Y.py (the package-dir mapping of pyproject.toml)."""

    def __init__(self, root):
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        parts = fullname.split(".")
        if parts[0] != "lmkf_gym_before":
            return None
        if len(parts) == 1:   # the namespace itself: an empty package over the root
            spec = importlib.machinery.ModuleSpec(fullname, None, is_package=True)
            spec.submodule_search_locations = [self.root]
            return spec
        base = os.path.join(self.root, *parts[1:])
        if os.path.isfile(base + ".py"):
            return importlib.util.spec_from_file_location(fullname, base + ".py",
                                                          loader=_BeforeLoader(fullname, base + ".py"))
        init = os.path.join(base, "__init__.py")
        if os.path.isfile(init):
            return importlib.util.spec_from_file_location(fullname, init, loader=_BeforeLoader(fullname, init),
                                                          submodule_search_locations=[base])
        return None


def load_before(root):
    sys.meta_path.insert(0, _BeforeFinder(os.path.abspath(root)))
    import importlib
    return importlib.import_module("lmkf_gym_before.envs.car_nav").CarSlamNavEnv


def same(a, b) -> bool:
    """Bit for bit: arrays by dtype, shape and bytes; scalars by type and value (NaN = NaN)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, (float, np.floating)):
        return (math.isnan(a) and math.isnan(b)) or np.asarray(a).tobytes() == np.asarray(b).tobytes()
    return a == b


def run(estimator, before_cls, rounds, after_first):
    kw = dict(estimator=estimator, scenario="random", difficulty=1)
    make = {"before": lambda: before_cls(**kw), "after": lambda: CarSlamNavEnv(**kw)}
    envs = {k: make[k]() for k in (("after", "before") if after_first else ("before", "after"))}
    envs = {k: envs[k] for k in ("before", "after")}
    first = [e.reset(seed=0) for e in envs.values()]
    ok = same(*first)
    space = envs["after"].action_space
    rng = np.random.default_rng(0)
    acts = rng.uniform(space.low, space.high, size=(rounds * STEPS, 2))
    names = list(envs)
    py = {k: [] for k in envs}      # per round: mean Python per step, CPU (s)
    wall = {k: 0.0 for k in envs}   # Python per step, wall (s), summed
    phys = {k: 0.0 for k in envs}   # physics, CPU (s), summed
    cpu, clock = time.thread_time, time.perf_counter
    for r in range(rounds):
        outs = {k: [] for k in envs}
        t_py = {k: 0.0 for k in envs}
        for i, a in enumerate(acts[r * STEPS:(r + 1) * STEPS]):
            for name in (names if i % 2 == 0 else names[::-1]):   # the two versions alternate
                e, out = envs[name], outs[name]
                w0 = clock()
                t0 = cpu()
                e.step_begin(a)
                t1 = cpu()
                physics_ok = e.step_physics()
                t2 = cpu()
                res = e.step_end(physics_ok)
                t3 = cpu()
                w3 = clock()
                t_py[name] += (t1 - t0) + (t3 - t2) - 2 * CLOCK_COST
                phys[name] += t2 - t1
                wall[name] += w3 - w0 - (t2 - t1) - 3 * CLOCK_COST
                out.append(res)
                if res[2] or res[3]:
                    out.append(e.reset())
        for k in envs:
            py[k].append(t_py[k] / STEPS)
        ok &= same(outs["before"], outs["after"])
    for e in envs.values():
        e.close()
    n = rounds * STEPS
    return {k: (sum(py[k]) / rounds, min(py[k]), wall[k] / n, phys[k] / n) for k in envs}, ok


def clock_cost() -> float:
    """The CPU time one ``time.thread_time()`` call adds to an interval it ends (s): the median
    of empty intervals."""
    c = time.thread_time
    return float(np.median([-c() + c() for _ in range(20000)]))


if __name__ == "__main__":
    before_cls = load_before(sys.argv[1])
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    CLOCK_COST = clock_cost()
    print(f"per-env Python (step_begin + step_end) and physics (step_physics) per step, us "
          f"(CPU: thread_time, {1e9 * CLOCK_COST:.0f} ns per clock call subtracted); "
          f"CarSlamNav level 1 random worlds, {rounds} rounds of {STEPS} random actions, the versions alternating step by step")
    for est in ESTIMATORS:
        # twice, the two envs built in either order (the one built second ran ~5 % slower in an
        # A/A run of one version against itself); the sums of both
        (r1, ok1), (r2, ok2) = (run(est, before_cls, rounds // 2, first) for first in (False, True))
        ok = ok1 and ok2
        (mb, lb, wb, pb), (ma, la, wa, pa) = (
            [1e6 * (x + y) / (2 if j != 1 else 1) if j != 1 else 1e6 * min(x, y) for j, (x, y) in
             enumerate(zip(r1[k], r2[k]))] for k in ("before", "after"))
        print(f"{est:<12} Python CPU {mb:6.1f} -> {ma:6.1f} ({mb / ma:.2f}x)   least round "
              f"{lb:6.1f} -> {la:6.1f} ({lb / la:.2f}x)   Python wall {wb:6.1f} -> {wa:6.1f} "
              f"({wb / wa:.2f}x)   physics CPU {pb:6.1f} / {pa:6.1f}   same outputs: {ok}", flush=True)
