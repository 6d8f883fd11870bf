"""Victoria Park benchmark: full-dataset run time and real-time factor of every estimator.

Runs each estimator once, one after another in this process, over the whole log (7,230 scans,
1548.6 s of odometry, 73,165 steps) exactly as ``lmkf-gym victoria-park`` does, and reports
the time spent in the filter calls (``update``, ``pose``, ``predict``) and the real-time
factor 1548.6 s / time. Target (issue 6): LMKF >= 100x real time (<= 15.5 s) on one core.

    lmkf-gym bench victoria-park [--estimators lmkf,ekf] [--max-scans N] [--data DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.bench.checks import Check
from lmkf_gym.experiments.realdata import command as vpc

TARGET_LMKF_REALTIME = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # the opt-in map builders (isam2, minutes on the whole run) have their own benchmark; dead
    # reckoning (opt-in, no map) stays: its row is the floor of the replay loop
    default = [n for n in lmkf.ESTIMATORS
               if not (lmkf.estimator_class(n).opt_in and lmkf.estimator_class(n).builds_map)]
    parser.add_argument("--estimators", default=",".join(default),
                        help="comma-separated (default: every estimator but the opt-in map builders; the "
                             "isam2 smoother's whole run is `bench smoother-victoria-park`)")
    parser.add_argument("--max-scans", type=int, default=None)
    parser.add_argument("--data", default=None)
    parser.add_argument("--json", action="store_true")


def checks(result: dict) -> list[Check]:
    """LMKF's target, and every other estimator's real-time factor for reading."""
    what = f"over the whole dataset ({result['span_s']:.0f} s of odometry), real-time factor"
    return [Check("victoria-park", f"{name} {what}", r["realtime_factor"],
                  TARGET_LMKF_REALTIME if name == "lmkf" else None, unit="x", digits=0)
            for name, r in result["replay"].items()]


def main(args) -> int:
    cli = argparse.ArgumentParser()
    sub = cli.add_subparsers()
    vpc.add_parser(sub)
    argv = ["victoria-park", "--estimators", args.estimators, "--no-plot", "--json"]
    if args.max_scans:
        argv += ["--max-scans", str(args.max_scans)]
    if args.data:
        argv += ["--data", args.data]
    run_args = cli.parse_args(argv)
    log, _outputs, rows = vpc.run(run_args)
    span = log.meta["odometry_span_s"]
    result = {"span_s": span, "steps": log.n_steps, "scans": int(log.obs_steps.shape[0]),
              "replay": {r["estimator"]: {"seconds": r["runtime_s"], "realtime_factor": r["realtime_factor"],
                                          "rmse_position_m": r["rmse_position_m"], "landmarks": r["landmarks"]}
                         for r in rows}}
    if "lmkf" in result["replay"]:
        result["lmkf_target_met"] = bool(result["replay"]["lmkf"]["realtime_factor"] >= TARGET_LMKF_REALTIME)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"Victoria Park, {result['scans']} scans, {span:.1f} s of odometry, {result['steps']} steps")
    print(f"{'estimator':<15}{'seconds':>10}{'x real time':>13}{'landmarks':>11}")
    for name, r in result["replay"].items():
        print(f"{name:<15}{r['seconds']:>10.2f}{r['realtime_factor']:>13.1f}{r['landmarks']:>11d}")
    if "lmkf_target_met" in result:
        print(f"LMKF target >= {TARGET_LMKF_REALTIME:.0f}x real time: "
              f"{'met' if result['lmkf_target_met'] else 'NOT met'}")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    sys.exit(main(p.parse_args()))
