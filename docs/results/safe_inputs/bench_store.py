"""Old vs new results store: add_rows and rows() + curves() of N rows, interleaved rounds (ratios).

Run from a checkout: OLD_STORE=/path/to/other/checkout/experiments/sweeps/store.py python docs/results/safe_inputs/bench_store.py 4000
"""
import importlib.util, sys, tempfile, time, os
import numpy as np
sys.path.insert(0, "tests/experiments")
from test_store import CONFIG, _row

def load(path, name):
    spec = importlib.util.spec_from_file_location(name, path); m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m); return m

old = load(os.environ.get("OLD_STORE", "/tmp/store/old/experiments/sweeps/store.py"), "store_old")
new = load(os.environ.get("NEW_STORE", "experiments/sweeps/store.py"), "store_new")
N = int(sys.argv[1]) if len(sys.argv) > 1 else 5000
res = {"old": [], "new": []}
for rnd in range(3):
    for name, mod in (("old", old), ("new", new)):
        d = tempfile.mkdtemp()
        s = mod.open_store(d + "/r.db"); s.add_configs({"h1": CONFIG})
        rows = [_row(i, est=e, curve=np.linspace(0, 1, 500), curve_dt_s=0.1) for i in range(N // 2) for e in ("lmkf", "ekf")]
        t0 = time.process_time()
        for k in range(0, len(rows), 8):       # a sweep's batches: one chunk of 8 tasks
            s.add_rows(rows[k:k + 8])
        t1 = time.process_time()
        got = s.rows(); cur = s.curves("h1")
        t2 = time.process_time()
        s.close()
        res[name].append((t1 - t0, t2 - t1))
for name in res:
    w = min(a for a, _ in res[name]); r = min(b for _, b in res[name])
    print(f"{name}: add_rows {w / N * 1e6:.0f} us/row, rows()+curves() {r / N * 1e6:.1f} us/row (min of 3, CPU time)")
print("ratio new/old: add_rows %.2f, reads %.2f" % (min(a for a, _ in res["new"]) / min(a for a, _ in res["old"]),
                                                  min(b for _, b in res["new"]) / min(b for _, b in res["old"])))
