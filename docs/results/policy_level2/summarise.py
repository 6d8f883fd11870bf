"""Summaries of the level-2 stage (commands.sh, follower.sh) as strict JSON: each policy's and
follower's rates with bootstrap intervals, and each policy paired with the follower on the same
estimate and episodes. Run from the repository root: python docs/results/policy_level2/summarise.py"""

import csv
import json
import pathlib

from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.stats import paired, summarise
from lmkf_gym.experiments.navigation.study import _typed

HERE = pathlib.Path(__file__).parent


def rows(path):
    with open(path) as f:
        return [_typed(r) for r in csv.DictReader(f)]


def main():
    out = {}
    for p in sorted(HERE.glob("*__*__d*.csv")):
        name, est, lv = p.stem.split("__")
        r = rows(p)
        entry = dict(summarise(r), csv=p.name)
        ref = HERE / f"follower__{est}__{lv}.csv"
        if name != "follower" and ref.exists():
            entry["paired_with_follower"] = paired(r, rows(ref))
        out[f"{name}|{est}|{lv[1:]}"] = entry
    (HERE / "summary.json").write_text(json.dumps(jsonable(out), indent=1, allow_nan=False) + "\n")
    for k, v in out.items():
        line = f"{k}: success {100 * v['success_rate']:.0f}% collisions {100 * v['collision_rate']:.0f}%"
        if "paired_with_follower" in v:
            d = v["paired_with_follower"]
            line += (f"; minus follower {100 * d['success_rate_diff']:+.0f} pts "
                     f"[{100 * d['success_rate_diff_ci95'][0]:+.0f}, {100 * d['success_rate_diff_ci95'][1]:+.0f}]")
        print(line)


if __name__ == "__main__":
    main()
