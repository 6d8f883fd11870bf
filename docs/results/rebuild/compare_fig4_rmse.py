"""fig. 4 (closed loop) RMSE table of a rebuilt database against RESULTS.md, column by column."""
import sys
from lmkf_gym.experiments.analysis.dataset import load
from lmkf_gym.experiments.analysis.report import cell_table, grid_cells
paper = load(sys.argv[1]).in_mode("oracle")
old = open("RESULTS.md").read()
t_new = cell_table(paper, grid_cells("closed_loop"), paper.estimators()).splitlines()
i = old.index("## Fig. 4"); t_old = [l for l in old[i:].splitlines() if l.startswith("|")][:len(t_new)]
cells = lambda l: [c.strip() for c in l.strip("|").split("|")]
ho, hn = cells(t_old[0]), cells(t_new[0])
print("fig4 RMSE table columns equal:", ho == hn, hn)
diff = {}
for a, b in zip(t_old[2:], t_new[2:]):
    for h, x, y in zip(ho, cells(a), cells(b)):
        if x != y: diff.setdefault(h, []).append(f"v={cells(a)[0]} s={cells(a)[1]}: {x} -> {y}")
print("columns with differences:", {h: len(d) for h, d in diff.items()})
for h, d in diff.items(): print(" ", h, "; ".join(d))
