"""CPU time of building the largest procedural pool and a stored world: old (MJCF text) vs new (MjSpec), alternated."""
import subprocess, sys, json
code = r'''
import time, json, sys
from lmkf_gym.models.random_worlds import max_clutter, max_trees, random_world
from lmkf_gym.models.scenarios import load_scenario
from lmkf_gym.models.world import build_model
kw = {"route_length_m": 3000.0, "tree_density": 60.0, "clutter_per_100m": 20.0}
sc = random_world(0, 1, {"clutter_per_100m": 5}); cl = load_scenario("closed_loop")
import numpy as np
from lmkf_gym.models.scenarios import Scenario
lm = np.random.default_rng(0).uniform(-500, 500, (10000, 2))
big = Scenario(name="big", waypoints=[[0, 0], [50, 0]], landmarks=lm, landmark_radii=np.full(10000, 0.3), start_pose=[0, 0, 0])
nt, nc = max_trees(1, kw), max_clutter(1, kw)
def t(f):
    best = 1e9
    for _ in range(3):
        t0 = time.process_time(); f(); best = min(best, time.process_time() - t0)
    return best
print(json.dumps({"pool": t(lambda: build_model(sc, tree_slots=nt, extent_m=1500.0, clutter_slots=nc)),
                  "closed_loop": t(lambda: build_model(cl)), "10000_trees": t(lambda: build_model(big))}))
'''
out = {"old": [], "new": []}
for rnd in range(2):
    for name, path in (("old", sys.argv[1]), ("new", sys.argv[2])):
        r = subprocess.run([sys.executable, "-c", code], env={"PYTHONPATH": path, "PATH": "/usr/bin"}, capture_output=True, text=True)
        out[name].append(json.loads(r.stdout))
for name, rs in out.items():
    print(name, {k: f"{min(r[k] for r in rs) * 1e3:.0f} ms" for k in rs[0]})
