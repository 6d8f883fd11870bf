"""UnFS proposal, sequential (ours) or batch (Kim's code): paired replays of the closed-loop route.

``python -m experiments.bench.unfs_proposal [--runs 20] [--log auto|mujoco|kinematic] [--json]``
replays the closed-loop log of ``lmkf-gym bench filters`` (139 landmarks, 1 m/s, 2 s epochs,
about 8-14 landmarks in view per epoch) through ``unfs`` with ``proposal="sequential"`` and
``proposal="batch"`` (:mod:`lmkf.unfs`), on the same noisy data and particle seed per run
(Table 1 noise, known association, 5 particles), and prints the mean position RMSE of each
with its standard error, the mean paired ratio batch / sequential with a 95 % interval, and
the runtime of each.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.bench.filters import closed_loop_log
from lmkf_gym.experiments.cli.args import positive_int
from lmkf_gym.envs.sensor_noise import with_noise


def measure(runs: int, source: str = "auto") -> dict:
    """:func:`compare` on the closed-loop log of ``bench filters``."""
    log, info = closed_loop_log(source)
    return compare(log, runs, info)


def compare(log, runs: int, info=None) -> dict:
    """Paired replays of ``log`` through unfs with each proposal (seeds 0..runs-1)."""
    noise = lmkf.NoiseConfig()
    out = {"log": info or {}, "runs": runs, "rmse": {}, "runtime_s": {}}
    rmse = {"sequential": [], "batch": []}
    secs = {"sequential": 0.0, "batch": 0.0}
    for seed in range(runs):
        for mode in rmse:
            t0 = time.perf_counter()
            res = lmkf.replay(with_noise(log, noise, seed), "unfs", seed=seed, estimator_config={"proposal": mode, "seed": seed})
            secs[mode] += time.perf_counter() - t0
            rmse[mode].append(float(res.summary()["rmse_position_m"]))
    ratios = [b / s for b, s in zip(rmse["batch"], rmse["sequential"])]
    for mode, values in rmse.items():
        out["rmse"][mode] = {"mean_m": statistics.fmean(values),
                             "sem_m": statistics.stdev(values) / math.sqrt(runs) if runs > 1 else float("nan")}
        out["runtime_s"][mode] = secs[mode] / runs
    m = statistics.fmean(ratios)
    half = 1.96 * statistics.stdev(ratios) / math.sqrt(runs) if runs > 1 else float("nan")
    out["ratio_batch_over_sequential"] = {"mean": m, "ci95": [m - half, m + half]}
    out["batch_better_in"] = sum(b < s for b, s in zip(rmse["batch"], rmse["sequential"]))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=positive_int, default=20, help="paired runs (seeds 0..runs-1), default 20")
    p.add_argument("--log", choices=("auto", "mujoco", "kinematic"), default="auto")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    out = measure(args.runs, args.log)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"closed-loop log: {out['log']['source']}, {out['log']['steps']} steps, {out['runs']} paired runs")
    for mode in ("sequential", "batch"):
        r = out["rmse"][mode]
        print(f"  {mode:10s} position RMSE {r['mean_m']:.3f} +- {r['sem_m']:.3f} m   "
              f"{out['runtime_s'][mode]:.2f} s a run")
    q = out["ratio_batch_over_sequential"]
    print(f"  batch / sequential: {q['mean']:.3f} (95 % CI {q['ci95'][0]:.3f}-{q['ci95'][1]:.3f}); "
          f"batch lower in {out['batch_better_in']} of {out['runs']} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
