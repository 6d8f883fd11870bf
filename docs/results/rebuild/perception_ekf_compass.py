"""The perception summary after `ekf_compass`'s rows are rerun in the fixed feeding order.

Usage (from the checkout's root, after `commands.sh P_DB perception`):

    PYTHONPATH=tests/checkout python docs/results/rebuild/perception_ekf_compass.py P_DB [--write]

P_DB is the perception export imported (`results import --preset perception`) with `ekf_compass`'s
1,200 rows rerun (`sweep --preset perception --estimators ekf_compass --rerun-stale`). The
association audit (mis-association rate, map / true) is not part of a row export, so in P_DB only
`ekf_compass`'s rerun rows carry it. This script

* prints, per cell and mode, how `ekf_compass`'s medians moved against the committed
  `docs/results/perception_summary.json`;
* checks that every other estimator's summary computed from the imported rows equals the
  committed one (RMSE, landmark RMSE, NEES: to 1e-5 relative: the export holds 6 significant digits), and takes their audit
  columns from the committed summary (they were computed from the same runs on 2026-12-22);
* rebuilds the claims table (`perception_cells.format_claims`) with each run of those estimators
  given its cell's mean audit value, which reproduces the committed pooled means exactly (50 runs
  in every cell): the script checks those lines against the committed page and stops if one differs;
* with ``--write``: rewrites perception_summary.md/.json (the other estimators' rows as committed)
  and docs/figures/perception_rmse.png.
"""
import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.sweeps import perception_cells as pc

AUDIT = ("misassociation_rate", "map_to_true", "false_fused", "detections")
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
KEY = ("scenario", "speed_mps", "sigma_deg", "mode", "estimator")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("db")
    p.add_argument("--out", default="docs/results")
    p.add_argument("--figure", default="docs/figures/perception_rmse.png")
    p.add_argument("--write", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    old_rows = json.loads((out / "perception_summary.json").read_text())
    old = {tuple(r[k] for k in KEY): r for r in old_rows}
    old_md = (out / "perception_summary.md").read_text().splitlines()
    runs = pc.load_rows(args.db)
    new = pc.summary(runs)
    moved = []
    for r in new:
        o = old[tuple(r[k] for k in KEY)]
        if r["estimator"] == "ekf_compass":
            d = r["rmse_position_m_median"] - o["rmse_position_m_median"]
            moved.append((abs(d), r, o))
            continue
        for k, v in r.items():
            if k.split("_median")[0].split("_mean")[0] in AUDIT:
                r[k] = o[k]
            elif isinstance(v, float) and not np.isclose(v, o[k], rtol=1e-5, atol=1e-12, equal_nan=True):
                sys.exit(f"{r['estimator']} {r['scenario']} {r['speed_mps']} {r['sigma_deg']} {r['mode']}: "
                         f"{k} {o[k]!r} committed, {v!r} rebuilt: the import does not reproduce it")
    moved.sort(key=lambda t: -t[0])
    print("ekf_compass, median position RMSE m (committed -> rerun), largest moves first:")
    for d, r, o in moved:
        print(f"  {r['scenario']} v={r['speed_mps']:g} sigma={r['sigma_deg']:g} {r['mode']}: "
              f"{o['rmse_position_m_median']:.4f} -> {r['rmse_position_m_median']:.4f}; NEES median "
              f"{o['nees_mean_median']:.2f} -> {r['nees_mean_median']:.2f}; mis-association "
              f"{o['misassociation_rate_mean']} -> {r['misassociation_rate_mean']}")
    # the audit of the imported runs: their cell's mean (reproduces the committed pooled mean)
    cell_mean = {tuple(r[k] for k in KEY): r for r in new}
    for run in runs:
        if run["estimator"] != "ekf_compass":
            c = cell_mean.get((run["scenario"], run["speed_mps"], run["sigma_deg"], run["mode"], run["estimator"]))
            if c is not None:
                run["metrics"].update({k: c[f"{k}_mean"] for k in AUDIT})
    lines = (pc.format_claims(runs) + "\n\n" + pc.format_summary(new)).splitlines()
    if len(lines) != len(old_md):
        sys.exit(f"the rebuilt page has {len(lines)} lines, the committed one {len(old_md)}")
    for i, (line, was) in enumerate(zip(lines, old_md)):
        if "ekf_compass" in line or line == was:
            continue
        # the export's 6 significant digits can move a last printed digit: the committed line (from
        # the full-precision database) is kept where every number agrees to 1e-5
        got, want = (np.array([float(x) for x in NUMBER.findall(t)]) for t in (line, was))
        if got.shape != want.shape or not np.allclose(got, want, rtol=1e-5, atol=0.011):
            sys.exit(f"a line not about ekf_compass differs from the committed page:\n{was}\n{line}")
        lines[i] = was
    md = "\n".join(lines) + "\n"
    changed = [x for x in lines if x not in old_md]
    print(f"{len(changed)} lines of perception_summary.md change (all about ekf_compass)")
    # the other estimators' summary rows stay the committed ones (full precision, from the database
    # of 2026-12-22; the rebuilt ones agree to the export's 6 digits, checked above)
    merged = [r if r["estimator"] == "ekf_compass" else old[tuple(r[k] for k in KEY)] for r in new]
    if args.write:
        (out / "perception_summary.md").write_text(md)
        (out / "perception_summary.json").write_text(json.dumps(jsonable(merged), indent=0, allow_nan=False))
        pc.figure_perception(merged).savefig(args.figure, dpi=110)
        print("written:", out / "perception_summary.md", out / "perception_summary.json", args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
