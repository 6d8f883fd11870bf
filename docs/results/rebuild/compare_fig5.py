"""Compare the rebuilt database's open-loop step-by-step NEES table and fig. 5 tables with RESULTS.md."""
import sys, re
from lmkf_gym.experiments.analysis import report
from lmkf_gym.experiments.analysis.dataset import load
ds = load(sys.argv[1]); paper = ds.in_mode("oracle")
new = "\n".join(report.open_questions_section(paper))
old = open("RESULTS.md").read()
def table(text, title):
    i = text.index(title); lines = text[i:].splitlines()[2:]
    out = []
    for l in lines:
        if not l.startswith("|"): break
        out.append(l)
    return out
for path in ("open_loop",):
    t_old, t_new = table(old, f"{path}, % of steps inside the band"), table(new, f"{path}, % of steps inside the band")
    cells = lambda l: [c.strip() for c in l.strip("|").split("|")]
    ho, hn = cells(t_old[0]), cells(t_new[0])
    key = lambda h: h.split(" (N=")[0]
    print("RESULTS.md:", ho, "\nrebuilt:", hn)
    common = [h for h in ho[2:] if key(h) in [key(x) for x in hn[2:]]]
    eq = {key(h): 0 for h in common}; n = 0
    for a, b in zip(t_old[2:], t_new[2:]):
        ca, cb = dict(zip(map(key, ho), cells(a))), dict(zip(map(key, hn), cells(b)))
        n += 1
        for h in eq:
            eq[h] += ca[h] == cb[h]
            if ca[h] != cb[h]: print(f"  v={ca['v (m/s)']} sigma={ca['sigma (deg)']} {h}: RESULTS.md {ca[h]} -> rebuilt {cb[h]}")
    print(f"{path}: cells equal per estimator (of {n}):", eq)

# fig. 5's RMSE table (mean +- std): the rebuilt rows (ekf_compass's rerun with today's feeding order)
from lmkf_gym.experiments.analysis.report import cell_table, grid_cells
ests = paper.estimators()
t_new = cell_table(paper, grid_cells("open_loop"), ests).splitlines()
i = old.index("## Fig. 5"); t_old = [l for l in old[i:].splitlines() if l.startswith("|")][:len(t_new)]
cells = lambda l: [c.strip() for c in l.strip("|").split("|")]
ho, hn = cells(t_old[0]), cells(t_new[0])
print("fig5 RMSE table columns equal:", ho == hn)
diff = {}
for a, b in zip(t_old[2:], t_new[2:]):
    for h, x, y in zip(ho, cells(a), cells(b)):
        if x != y: diff.setdefault(h, []).append(f"v={cells(a)[0]} s={cells(a)[1]}: {x} -> {y}")
for h, d in diff.items(): print(" ", h, len(d), "cells differ:", "; ".join(d[:15]))
