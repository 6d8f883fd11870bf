"""Fingerprint of compiled world models: sha256 of every MjModel array and the names buffer."""
import hashlib, json, sys
import numpy as np, mujoco
from lmkf_gym.models.random_worlds import random_world
from lmkf_gym.models.scenario_construction import random_scenario
from lmkf_gym.models.scenarios import load_scenario
from lmkf_gym.models.world import build_model
from lmkf_gym.models.car import CarParams

def fp(m):
    h = {}
    for k in sorted(dir(m)):
        if k.startswith("_"): continue
        try: v = getattr(m, k)
        except Exception: continue
        if isinstance(v, np.ndarray):
            h[k] = hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()[:16]
        elif isinstance(v, (int, float, bytes, str)):
            h[k] = repr(v)
    for sub in ("opt", "vis", "stat"):
        h[sub] = repr([(a, repr(getattr(getattr(m, sub), a))) for a in dir(getattr(m, sub)) if not a.startswith("_")])[:100000]
    for sub in ("global_", "map", "quality", "headlight"):
        o = getattr(m.vis, sub)
        h["vis." + sub] = repr([(a, repr(getattr(o, a))) for a in dir(o) if not a.startswith("_")])
    return h

cases = {}
for n in ("closed_loop", "open_loop", "docs/results/scenarios/cluttered_1.json"):
    sc = load_scenario(n)
    cases[n] = fp(build_model(sc))
    cases[n + "/pool"] = fp(build_model(sc, tree_slots=sc.n_landmarks + 20, extent_m=300.0, clutter_slots=30))
for seed in range(4):
    for d in (0, 1, 2):
        sc = random_world(seed, d)
        cases[f"rw{seed}d{d}"] = fp(build_model(sc))
        sc = random_world(seed, d, {"clutter_per_100m": 5})
        cases[f"rw{seed}d{d}c"] = fp(build_model(sc))
        cases[f"rw{seed}d{d}c/pool"] = fp(build_model(sc, tree_slots=400, extent_m=250.0, clutter_slots=80))
sc = random_scenario(3, clutter_per_100m=3)
cases["rs3"] = fp(build_model(sc, CarParams(wheelbase_m=2.83), timestep_s=0.005, render_width=320, render_height=200))
json.dump(cases, open(sys.argv[1], "w"), indent=0, sort_keys=True)
print(len(cases), "models")
