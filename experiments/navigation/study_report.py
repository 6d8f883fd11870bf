"""The policy study over training seeds, stated as the field states results (Agarwal et al. 2021,
"Deep RL at the edge of the statistical precipice"; rliable's statistics, :mod:`experiments.navigation.stats`).

Input: per-episode CSVs ``<eval_dir>/<estimator>_seed<S>__<estimator>__d<L>.csv`` (each policy on
its own estimator, the held-out test worlds of level L, paired: episode i is ``reset(seed=i)`` of
the test split for every file), and, where present, the follower's on the same estimate and
worlds, ``<eval_dir>/follower__<estimator>__d<L>.csv``. Whatever seeds exist are used and counted;
a run enters the statistics over seeds only with every level of ``levels`` evaluated.

The score of a run on a task (a level) is its success rate (or collision rate) over the task's
episodes; the runs x tasks matrix of an estimator gives:

* the IQM over runs and tasks, and over the runs of each task alone, each with its 95 %
  stratified-bootstrap interval (runs resampled within each task);
* the performance profile: the fraction of (run, task) scores above tau, tau in [0, 1], with
  stratified-bootstrap bands;
* the probability of improvement P(X > Y) of each estimator X over ``baseline`` (ties 1/2,
  averaged over tasks) with its interval (runs of X and Y resampled independently);
* per run, the paired difference with the follower on the same estimate and episodes, and per
  estimator and level the target check of issue 24 sec. 1 (a run's success at least the
  follower's on the same worlds): how many runs meet it, how many are shown below it (the upper
  end of the paired 95 % interval < 0), and the IQM over runs of the paired difference with its
  bootstrap interval over runs.
"""

from __future__ import annotations

import csv
import json
import os
import re
import warnings

import numpy as np

from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.stats import (iqm_ci, paired, performance_profile, probability_of_improvement,
                                                   summarise)
from lmkf_gym.experiments.navigation.train import read_curve

_EVAL_NAME = re.compile(r"^(?P<policy>[a-z0-9_]+)_seed(?P<seed>\d+)__(?P<est>[a-z0-9_]+)__d(?P<level>\d)\.csv$")
#: the scores of the statistics over seeds (a rate per run and task) and the episode column each counts
METRICS = ("success_rate", "collision_rate")
_COLUMN = dict(success_rate="success", collision_rate="collision")
TAUS = np.linspace(0.0, 1.0, 101)


def typed_row(row: dict) -> dict:
    """A CSV row with its booleans ("True"/"False") and numbers typed."""
    out = {}
    for k, v in row.items():
        if v in ("True", "False"):
            out[k] = v == "True"
        else:
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = v
    return out


def read_rows(path) -> list[dict]:
    """One evaluation CSV as typed rows (booleans and numbers)."""
    with open(path) as f:
        return [typed_row(r) for r in csv.DictReader(f)]


def read_evals(eval_dir) -> dict:
    """``{(estimator, seed, level): rows}`` of every policy evaluated on its own estimator in ``eval_dir``."""
    out = {}
    for name in sorted(os.listdir(eval_dir)):
        m = _EVAL_NAME.match(name)
        if m and m["policy"] == m["est"]:
            out[(m["est"], int(m["seed"]), int(m["level"]))] = read_rows(os.path.join(eval_dir, name))
    return out


def score_matrix(evals, estimator, metric, levels) -> tuple[list[int], np.ndarray]:
    """(seeds, (runs, tasks) matrix of ``metric``) of ``estimator``'s runs evaluated on every level."""
    seeds = sorted({s for (e, s, _lv) in evals if e == estimator})
    seeds = [s for s in seeds if all((estimator, s, lv) in evals for lv in levels)]
    m = np.array([[np.mean([float(r[_COLUMN[metric]]) for r in evals[(estimator, s, lv)]])
                   for lv in levels] for s in seeds], dtype=float).reshape(len(seeds), len(levels))
    return seeds, m


def study_report(eval_dir, *, levels=(1, 2), baseline="ekf_compass", n_boot=2000, seed=0) -> dict:
    """The statistics above as a strict-JSON-able dict (module docstring)."""
    evals = read_evals(eval_dir)
    estimators = sorted({e for (e, _s, _lv) in evals})
    report = dict(levels=list(levels), baseline=baseline, estimators={}, per_run={}, poi={})
    matrices = {}
    for est in estimators:
        entry = {}
        for metric in METRICS:
            seeds, m = score_matrix(evals, est, metric, levels)
            if not seeds:
                continue
            matrices[(est, metric)] = m
            lo_hi = iqm_ci(m, n_boot=n_boot, seed=seed)
            entry[metric] = dict(seeds=seeds, runs=len(seeds), scores=m.tolist(),
                                 iqm=dict(zip(("iqm", "low", "high"), lo_hi)),
                                 iqm_by_level={str(lv): dict(zip(("iqm", "low", "high"),
                                                                 iqm_ci(m[:, j], n_boot=n_boot, seed=seed)))
                                               for j, lv in enumerate(levels)})
        if entry:
            report["estimators"][est] = entry
    for (est, s, lv), rows in sorted(evals.items()):
        run = dict(summarise(rows, n_boot=n_boot, seed=seed))
        ref = os.path.join(eval_dir, f"follower__{est}__d{lv}.csv")
        if os.path.exists(ref):
            run["paired_with_follower"] = paired(rows, read_rows(ref), n_boot=n_boot, seed=seed)
        report["per_run"][f"{est}_seed{s}|{est}|{lv}"] = run
    report["vs_follower"] = follower_target(evals, report["per_run"], eval_dir, estimators, levels,
                                            n_boot=n_boot, seed=seed)
    for est in estimators:
        if est == baseline or (est, "success_rate") not in matrices or (baseline, "success_rate") not in matrices:
            continue
        report["poi"][f"{est}>{baseline}"] = {
            metric: dict(zip(("p", "low", "high"), probability_of_improvement(
                matrices[(est, metric)] if metric == "success_rate" else -matrices[(est, metric)],
                matrices[(baseline, metric)] if metric == "success_rate" else -matrices[(baseline, metric)],
                n_boot=n_boot, seed=seed)))
            for metric in METRICS}
    report["profiles"] = {est: dict(zip(("profile", "low", "high"),
                                        (a.tolist() for a in performance_profile(m, TAUS, n_boot=n_boot, seed=seed))))
                          for (est, metric), m in matrices.items() if metric == "success_rate"}
    report["taus"] = TAUS.tolist()
    return report


def follower_target(evals, per_run, eval_dir, estimators, levels, *, n_boot=2000, seed=0) -> dict:
    """``{"<est>|<level>": ...}``: the runs of ``est`` at ``level`` against the follower's CSV on
    the same estimate and episodes (``per_run[...]["paired_with_follower"]``, :func:`stats.paired`):
    the follower's success rate, the runs whose success is at least the follower's (paired
    difference >= 0), those shown below / above it (the paired 95 % interval entirely < 0 / > 0),
    and the IQM over runs of the paired success difference with its bootstrap interval over runs.
    Levels without a follower CSV are left out."""
    out = {}
    for est in estimators:
        for lv in levels:
            ref = os.path.join(eval_dir, f"follower__{est}__d{lv}.csv")
            seeds = sorted(s for (e, s, level) in evals if e == est and level == lv)
            if not seeds or not os.path.exists(ref):
                continue
            pairs = [per_run[f"{est}_seed{s}|{est}|{lv}"]["paired_with_follower"] for s in seeds]
            d = np.array([p["success_rate_diff"] for p in pairs])
            out[f"{est}|{lv}"] = dict(
                follower_success_rate=float(np.mean([float(r["success"]) for r in read_rows(ref)])),
                seeds=seeds, runs=len(seeds), at_least_follower=int(np.sum(d >= -1e-12)),
                shown_below=sum(p["success_rate_diff_ci95"][1] < 0 for p in pairs),
                shown_above=sum(p["success_rate_diff_ci95"][0] > 0 for p in pairs),
                diff_iqm=dict(zip(("iqm", "low", "high"), iqm_ci(d[:, None], n_boot=n_boot, seed=seed))))
    return out


def _smooth(x, w=10):
    x = np.asarray(x, dtype=float)
    out = np.full_like(x, np.nan)
    for i in range(len(x)):
        seg = x[max(0, i - w + 1): i + 1]
        seg = seg[np.isfinite(seg)]
        if seg.size:
            out[i] = seg.mean()
    return out


def learning_curves_figure(runs):
    """Success rate and mean return against timesteps, one line per estimator (mean over seeds,
    shaded between the seeds' min and max), each smoothed over 10 rollouts."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    by_est = {}
    for (est, seed), run in sorted(runs.items()):
        by_est.setdefault(est, []).append(read_curve(os.path.join(run, "curve.csv")))
    for est, curves in by_est.items():
        n = min(len(c["timesteps"]) for c in curves)
        t = curves[0]["timesteps"][:n]
        for ax, key, scale in ((axes[0], "success_rate", 100.0), (axes[1], "mean_return", 1.0)):
            ys = np.array([_smooth(c[key][:n]) * scale for c in curves])
            with warnings.catch_warnings():  # a rollout in which no seed finished an episode: NaN, a gap
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, low, high = np.nanmean(ys, axis=0), np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)
            line, = ax.plot(t, mean, label=f"{est} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
            if len(curves) > 1:
                ax.fill_between(t, low, high, color=line.get_color(), alpha=0.2)
    axes[0].set_ylabel("training episodes reaching the goal (%)")
    axes[1].set_ylabel("training episode return")
    # deferred: loads matplotlib, kept out of the command's parser
    from matplotlib.ticker import FuncFormatter

    for ax in axes:
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x / 1e3:g}k" if x else "0"))
        ax.set_xlabel("timesteps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def report_figure(report):
    """Three panels: IQM of the success rate with its interval (over both levels and per level),
    the performance profiles, and the probability of improvement over the baseline."""
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib
    matplotlib.use("Agg")
    # deferred: loads matplotlib, kept out of the command's parser
    import matplotlib.pyplot as plt

    ests = sorted(report["estimators"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    ax = axes[0]
    rows = []
    for est in ests:
        s = report["estimators"][est].get("success_rate")
        if s is None:
            continue
        rows.append((f"{est} (levels {'+'.join(map(str, report['levels']))}, {s['runs']} seeds)", s["iqm"]))
        for lv, v in s["iqm_by_level"].items():
            rows.append((f"{est}, level {lv}", v))
    follower = report.get("vs_follower", {})
    for est in ests:
        s = report["estimators"][est].get("success_rate")
        if s is None:
            continue
        for lv in s["iqm_by_level"]:
            f = follower.get(f"{est}|{lv}")
            if f is not None:
                i = [r[0] for r in rows].index(f"{est}, level {lv}")
                ax.plot([100 * f["follower_success_rate"]], [i], "x", color="C3",
                        label="follower (2 m/s), same worlds" if not ax.get_legend_handles_labels()[0] else None)
    if follower:
        ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    for i, (label, v) in enumerate(rows):
        ax.errorbar([100 * v["iqm"]], [i], xerr=[[100 * (v["iqm"] - v["low"])], [100 * (v["high"] - v["iqm"])]],
                    fmt="o", capsize=3, color="C0" if "levels" in label else "0.4")
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(-2, 102)
    ax.set_xlabel("IQM success % (95 % stratified bootstrap)")
    ax = axes[1]
    taus = 100 * np.asarray(report["taus"])
    for est in ests:
        p = report["profiles"].get(est)
        if p is None:
            continue
        line, = ax.plot(taus, p["profile"], label=est)
        ax.fill_between(taus, p["low"], p["high"], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("success % threshold tau")
    ax.set_ylabel("fraction of (run, level) scores > tau")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[2]
    pois = sorted(report["poi"].items())
    for i, (label, v) in enumerate(pois):
        for j, metric in enumerate(METRICS):
            p = v[metric]
            ax.errorbar([p["p"]], [i + 0.15 * j], xerr=[[p["p"] - p["low"]], [p["high"] - p["p"]]], fmt="o",
                        capsize=3, color=f"C{j}", label=("success" if j == 0 else "fewer collisions") if i == 0 else None)
    ax.axvline(0.5, color="0.5", ls="--", lw=1)
    ax.set_yticks(range(len(pois)), [k.replace(">", " > ") for k, _ in pois], fontsize=8)
    ax.set_ylim(len(pois) - 0.5, -0.5)
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"probability of improvement over {report['baseline']}")
    if pois:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def markdown(report) -> str:
    """The report's tables (IQM per estimator, probability of improvement, runs against the follower)."""
    lv = report["levels"]
    lines = [f"IQM over seeds of each run's rate on its own estimator (tasks: levels {', '.join(map(str, lv))}; "
             "95 % stratified-bootstrap intervals, experiments.navigation.stats):", "",
             "| estimator | seeds | success %, all levels | " + " | ".join(f"success %, level {x}" for x in lv) +
             " | " + " | ".join(f"collisions %, level {x}" for x in lv) + " |",
             "|---" * (3 + 2 * len(lv)) + "|"]

    def ci(v):
        return f"{100 * v['iqm']:.0f} [{100 * v['low']:.0f}, {100 * v['high']:.0f}]"

    for est, e in sorted(report["estimators"].items()):
        s, c = e["success_rate"], e["collision_rate"]
        lines.append(f"| {est} | {s['runs']} ({', '.join(map(str, s['seeds']))}) | {ci(s['iqm'])} | " +
                     " | ".join(ci(s["iqm_by_level"][str(x)]) for x in lv) + " | " +
                     " | ".join(ci(c["iqm_by_level"][str(x)]) for x in lv) + " |")
    if report["poi"]:
        lines += ["", f"Probability of improvement over {report['baseline']} (a run of the estimator scores above "
                  "one of the baseline on a level; ties 1/2):", "",
                  "| estimator | P(more goals) | P(fewer collisions) |", "|---|---|---|"]
        for k, v in sorted(report["poi"].items()):
            lines.append(f"| {k.split('>')[0]} | " + " | ".join(
                f"{v[m]['p']:.2f} [{v[m]['low']:.2f}, {v[m]['high']:.2f}]" for m in METRICS) + " |")
    if report.get("vs_follower"):
        lines += ["", "Target: each run's success at least the follower's (2 m/s) on the same estimate and worlds "
                  "(paired; shown below / above: the run's paired 95 % interval entirely < 0 / > 0):", "",
                  "| estimator | level | follower success % | runs >= follower | shown below | shown above | "
                  "IQM over runs of run - follower, pts [95 %] |", "|---|---|---|---|---|---|---|"]
        for k, v in sorted(report["vs_follower"].items(), key=lambda kv: (kv[0].split("|")[1], kv[0])):
            est, level = k.split("|")
            d = v["diff_iqm"]
            lines.append(f"| {est} | {level} | {100 * v['follower_success_rate']:.0f} | {v['at_least_follower']} of "
                         f"{v['runs']} | {v['shown_below']} | {v['shown_above']} | {100 * d['iqm']:+.1f} "
                         f"[{100 * d['low']:+.1f}, {100 * d['high']:+.1f}] |")
    lines += ["", "Each run against the follower (2 m/s) on the same estimate and worlds, paired:", "",
              "| run | level | success % | collisions % | follower success % | run - follower, pts [95 %] |",
              "|---|---|---|---|---|---|"]
    for k, r in sorted(report["per_run"].items(), key=lambda kv: (kv[0].split("|")[2], kv[0])):
        name, est, level = k.split("|")
        p = r.get("paired_with_follower")
        diff = (f"{100 * p['success_rate_diff']:+.0f} [{100 * p['success_rate_diff_ci95'][0]:+.0f}, "
                f"{100 * p['success_rate_diff_ci95'][1]:+.0f}]") if p else "no follower CSV"
        follower = f"{100 * (r['success_rate'] - p['success_rate_diff']):.0f}" if p else "n/a"
        lines.append(f"| {name} | {level} | {100 * r['success_rate']:.0f} | {100 * r['collision_rate']:.0f} | "
                     f"{follower} | {diff} |")
    return "\n".join(lines) + "\n"


def write_report(eval_dir, out_dir, *, levels=(1, 2), baseline="ekf_compass", curves=None) -> dict:
    """Writes ``report.json`` (strict), ``report.md``, ``rliable.png`` and, with ``curves``
    (``{(estimator, seed): run directory with curve.csv}``), ``learning_curves.png`` into ``out_dir``."""
    report = study_report(eval_dir, levels=levels, baseline=baseline)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "report.json"), "w") as f:
        json.dump(jsonable(report), f, indent=1, allow_nan=False)
    with open(os.path.join(out_dir, "report.md"), "w") as f:
        f.write(markdown(report))
    report_figure(report).savefig(os.path.join(out_dir, "rliable.png"), dpi=110)
    if curves:
        learning_curves_figure(curves).savefig(os.path.join(out_dir, "learning_curves.png"), dpi=110)
    return report
