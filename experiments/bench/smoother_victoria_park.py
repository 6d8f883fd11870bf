"""iSAM2 smoother on the whole Victoria Park run beside LMKF (opt-in: minutes on its own).

Runs ``lmkf`` and ``isam2`` one after the other in this process over the whole log (7,230
scans, 73,165 steps) as ``lmkf-gym victoria-park`` does and reports both times (the filter
loop, as ``bench victoria-park``), isam2's time in LMKF's (target, issue 23 sec. 6: at most
``TARGET_RATIO`` = 10) and the error against GPS of isam2's causal estimate and of its batch
optimum beside LMKF's. Not part of ``bench all`` (its budget: ``experiments.bench.BUDGET_S``).

    lmkf-gym bench smoother-victoria-park [--max-scans N] [--data DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys

from lmkf_gym.experiments.realdata import command as vpc

TARGET_RATIO = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--max-scans", type=int, default=None)
    parser.add_argument("--data", default=None)
    parser.add_argument("--json", action="store_true")


def main(args) -> int:
    cli = argparse.ArgumentParser()
    vpc.add_parser(cli.add_subparsers())
    argv = ["victoria-park", "--estimators", "lmkf,isam2", "--no-plot", "--json"]
    if args.max_scans:
        argv += ["--max-scans", str(args.max_scans)]
    if args.data:
        argv += ["--data", args.data]
    log, _outputs, rows = vpc.run(cli.parse_args(argv))
    by = {r["estimator"]: r for r in rows}
    keys = ("runtime_s", "rmse_position_m", "ate_se2_m", "batch_rmse_position_m", "batch_ate_se2_m", "landmarks",
            "error")
    result = {"scans": int(log.obs_steps.shape[0]), "steps": log.n_steps,
              **{name: {k: by[name].get(k) for k in keys if k in by[name]} for name in ("lmkf", "isam2")}}
    ratio = by["isam2"]["runtime_s"] / by["lmkf"]["runtime_s"]
    result.update(isam2_over_lmkf=ratio, target_ratio=TARGET_RATIO, target_met=bool(ratio <= TARGET_RATIO))
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"Victoria Park, {result['scans']} scans, {result['steps']} steps")
    for name in ("lmkf", "isam2"):
        r = result[name]
        batch = f", batch optimum {r['batch_rmse_position_m']:.2f} m" if "batch_rmse_position_m" in r else ""
        print(f"{name:<6} {r['runtime_s']:8.1f} s  RMSE to GPS {r['rmse_position_m']:.2f} m{batch}, "
              f"{r['landmarks']} landmarks")
    print(f"isam2 / lmkf time: {ratio:.1f}x (target <= {TARGET_RATIO:.0f}x: {'met' if result['target_met'] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    sys.exit(main(p.parse_args()))
