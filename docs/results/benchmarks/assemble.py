"""The table of `lmkf-gym bench all --markdown` from benchmarks run one by one (parts.sh).

Usage: python docs/results/benchmarks/assemble.py DIR   (DIR holds NAME.jsonl, NAME.time of each)

Each benchmark's last JSON line goes through its module's ``checks`` as in ``bench all
--markdown``; a benchmark without a result is listed as not run with its error's last line; the
total is the sum of the parts' wall times (quiet.sh included) against ``experiments.bench.BUDGET_S``.
Below the table: each part's wall time, exit status and load average when it ended.
"""
import json
import sys
from pathlib import Path

from lmkf_gym.experiments.bench import BENCHMARKS, BUDGET_S, _module
from lmkf_gym.experiments.bench.checks import Check, markdown_table


def main(d: Path) -> int:
    rows, missing, total, parts = [], [], 0.0, []
    for name in BENCHMARKS:
        label = name.replace("_", "-")
        timing = json.loads((d / f"{label}.time").read_text())
        total += timing["wall_s"]
        parts.append(f"{label} {timing['wall_s']:.0f} s (exit {timing['rc']}, load {timing['load']}, {timing['at']})")
        lines = [ln for ln in (d / f"{label}.jsonl").read_text().splitlines() if ln.startswith("{")]
        if timing["rc"] != 0 or not lines:
            err = [ln for ln in (d / f"{label}.err").read_text().splitlines() if ln.strip()]
            reason = err[-1].split("error: ", 1)[-1] if err else f"exit status {timing['rc']}"
            if timing["rc"] == 124:
                reason = "stopped by its 355 s limit (timeout)"
            missing.append((label, reason.split(". ")[0]))
            continue
        rows += _module(name).checks(json.loads(lines[-1]))
    rows.append(Check("all", "total time of the benchmarks above (wall, run one by one)", total, BUDGET_S,
                      op="<=", unit="s", digits=0))
    print(markdown_table(rows, missing=missing))
    print()
    print("Parts (each in its own quiet run): " + "; ".join(parts) + ".")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1])))
