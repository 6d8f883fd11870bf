"""The paper's claims and the rules that grade them against the sweep's rows.

:mod:`experiments.analysis.report` writes RESULTS.md from these verdicts; the rules are
unit-tested on synthetic rows (tests/experiments/test_report_verdicts.py).

Each claim of the paper is graded against the paper's LMKF, :data:`PAPER_LMKF`
(``lmkf_nosteer``: G ignored in the motion model and its noise, the paper's Section 3
setting); the same rule applied to our LMKF with G (``lmkf``) is a separate column ("our
improvement"), not the verdict. Verdict rules (stated in the report too), with "LMKF" the
reference of the column:

* a ratio claim "X is a to b times LMKF's RMSE" is *confirmed* when the median over the cells
  of the paired ratio lies in [a, b] and LMKF is better in every cell (bootstrap 95 % interval
  above 1); *partly* when LMKF is significantly better in at least 80 % of the cells but the
  median ratio is outside [a, b] (or inside but some cells are not significant); *not
  confirmed* otherwise (:func:`ratio_verdict`);
* "nearly flat" means: the largest mean RMSE along the varied parameter is at most
  :data:`FLAT` times the smallest, at every value of the other parameters; *confirmed* when
  LMKF is nearly flat everywhere and flatter than every paper baseline (EKF, UnFS, ICKF) in
  every curve (the paper claims both: LMKF's changes are insignificant, the others' grow);
  *partly* when only one half holds (nearly flat everywhere, or flatter than every baseline
  in at least 80 % of the curves); *not confirmed* otherwise;
* "lowest spread": LMKF's standard deviation of the RMSE over the runs is the lowest of the
  paper's four methods in every cell (*confirmed*), in at least half of the cells (*partly*);
* "the advantage is smaller in closed loop": for each baseline the closed-loop median ratio is
  below the open-loop one and LMKF is significantly better in at least 80 % of the closed-loop
  cells; *confirmed* when that holds for every baseline, *partly* for some.
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.experiments.analysis.dataset import LABELS, paired_ratio, stat
from lmkf_gym.experiments.sweeps.presets import SIGMA_V_MPS, SIGMAS_DEG, SPEEDS_MPS

FLAT = 1.5
#: the paper's LMKF (the reference of every verdict) and ours with G (the "our improvement" column)
PAPER_LMKF = "lmkf_nosteer"
OUR_LMKF = "lmkf"
PAPER_BASELINES = ("ekf", "unfs", "ickf")
OPEN_LOOP_CLAIMS = (("ekf", 6, 15), ("ickf", 5, 10), ("unfs", 3, 4))
PATHS = ("closed_loop", "open_loop")


def sigma_conditions(s):
    """The conditions of a cell with compass and steering noise ``s`` deg (the paper's grids)."""
    return dict(sigma_theta_deg=s, sigma_G_deg=s)


def conditions(**kw):
    """Cell conditions ``kw`` with the paper's white compass (no bias, no hard iron)."""
    d = dict(compass_bias_deg=0.0, hard_iron_x=0.0, hard_iron_y=0.0)
    d.update(kw)
    return d


def grid_cells(scenario, sigma_v=0.1):
    """Conditions of the fig4/fig5 cells of a path (speed x sigma)."""
    return [(v, s, conditions(scenario=scenario, speed_mps=v, sigma_v_mps=sigma_v, **sigma_conditions(s)))
            for v in SPEEDS_MPS for s in SIGMAS_DEG]


def ratio_cells(ds, estimator, cells, metric="rmse_position_m", ref=None):
    ref = ref or PAPER_LMKF
    out = []
    for v, s, cond in cells:
        num, den = ds.values(metric, estimator, **cond), ds.values(metric, ref, **cond)
        r = paired_ratio(num, den)
        if r.n:
            out.append(((v, s), r))
    return out


def runs_range(ns) -> str:
    ns = [n for n in ns if n]
    if not ns:
        return "0"
    return f"{min(ns)}" if min(ns) == max(ns) else f"{min(ns)}-{max(ns)}"


def ratio_verdict(ratios, significant, lo, hi) -> str:
    """The ratio rule (module docstring) on per-cell ratios and per-cell significance flags."""
    vals, sig = np.asarray(ratios, dtype=float), np.asarray(significant, dtype=bool)
    med = float(np.median(vals))
    if lo <= med <= hi and sig.all():
        return "confirmed"
    if sig.mean() >= 0.8:
        return "partly"
    return "not confirmed"


def ratio_claim(ds, scenario, est, lo, hi, ref=PAPER_LMKF):
    rs = ratio_cells(ds, est, grid_cells(scenario), ref=ref)
    if not rs:
        return None
    vals = np.array([r.ratio for _, r in rs])
    sig = np.array([r.lo > 1 for _, r in rs])
    med = float(np.median(vals))
    verdict = ratio_verdict(vals, sig, lo, hi)
    per_speed = {v: float(np.median([r.ratio for (vv, _), r in rs if vv == v])) for v in SPEEDS_MPS
                 if any(vv == v for (vv, _), _r in rs)}
    return dict(verdict=verdict, median=med, min=float(vals.min()), max=float(vals.max()),
                n_cells=len(rs), n_sig=int(sig.sum()), runs=runs_range([r.n for _, r in rs]), per_speed=per_speed)


def flatness(ds, est, curves):
    """[(label, max/min of the mean RMSE along one curve, n range)] for the given curves
    (each a list of condition dicts along the varied parameter)."""
    out = []
    for label, conds in curves:
        means, ns = [], []
        for c in conds:
            st = stat(ds.values("rmse_position_m", est, **c).values())
            if st.n:
                means.append(st.mean)
                ns.append(st.n)
        if len(means) == len(conds) and min(means) > 0:
            out.append((label, max(means) / min(means), runs_range(ns)))
    return out


def flat_claim(ds, curves, ref=PAPER_LMKF):
    lm = dict((lab, f) for lab, f, _ in flatness(ds, ref, curves))
    if not lm:
        return None
    base = {b: dict((lab, f) for lab, f, _ in flatness(ds, b, curves)) for b in PAPER_BASELINES}
    flatter = []
    for lab, f in lm.items():
        others = [base[b][lab] for b in PAPER_BASELINES if lab in base[b]]
        flatter.append(bool(others) and all(f < o for o in others))
    frac = float(np.mean(flatter))
    verdict = flat_verdict(list(lm.values()), flatter)
    worst_base = {b: (max(v.values()) if v else float("nan")) for b, v in base.items()}
    return dict(verdict=verdict, lmkf_max=max(lm.values()), lmkf_min=min(lm.values()), frac_flatter=frac,
                n_curves=len(lm), base_max=worst_base,
                base_min={b: (min(v.values()) if v else float("nan")) for b, v in base.items()})


def flat_verdict(lmkf_ratios, flatter) -> str:
    """The flatness rule: LMKF's max/min per curve, and per curve whether it is flatter than
    every baseline. Both halves: confirmed; one half (flat everywhere, or flatter in >= 80 %
    of the curves): partly."""
    nearly = all(f <= FLAT for f in lmkf_ratios)
    frac = float(np.mean(np.asarray(flatter, dtype=bool)))
    if nearly and all(flatter):
        return "confirmed"
    if nearly or frac >= 0.8:
        return "partly"
    return "not confirmed"


def speed_curves(scenario):
    return [(f"{scenario} sigma={s:g}", [conditions(scenario=scenario, speed_mps=v, sigma_v_mps=0.1, **sigma_conditions(s))
                                         for v in SPEEDS_MPS]) for s in SIGMAS_DEG]


def sigma_curves(scenario):
    return [(f"{scenario} v={v:g}", [conditions(scenario=scenario, speed_mps=v, sigma_v_mps=0.1, **sigma_conditions(s))
                                     for s in SIGMAS_DEG]) for v in SPEEDS_MPS]


def sigma_v_curves(scenario):
    return [(f"{scenario} sigma={s:g}", [conditions(scenario=scenario, speed_mps=2.0, sigma_v_mps=sv, **sigma_conditions(s))
                                         for sv in SIGMA_V_MPS]) for s in SIGMAS_DEG]


def spread_verdict(wins: int, total: int) -> str:
    return "confirmed" if wins == total else "partly" if wins >= total / 2 else "not confirmed"


def spread_claim(ds, ref=PAPER_LMKF):
    wins, total, ns, detail = 0, 0, [], []
    for scenario in PATHS:
        for v, s, cond in grid_cells(scenario):
            stds = {e: stat(ds.values("rmse_position_m", e, **cond).values()) for e in (ref,) + PAPER_BASELINES}
            if any(st.n < 2 for st in stds.values()):
                continue
            total += 1
            ns += [st.n for st in stds.values()]
            best = min(stds, key=lambda e: stds[e].std)
            wins += best == ref
            detail.append((scenario, v, s, stds))
    if not total:
        return None
    verdict = spread_verdict(wins, total)
    return dict(verdict=verdict, wins=wins, total=total, runs=runs_range(ns), detail=detail)


def closed_loop_claim(ds, ref=PAPER_LMKF):
    """Closed loop: the advantage over each paper baseline is smaller than in open loop."""
    parts, runs, holds = [], [], []
    for est, _lo, _hi in OPEN_LOOP_CLAIMS:
        co = ratio_claim(ds, "closed_loop", est, 1, float("inf"), ref=ref)
        op = ratio_claim(ds, "open_loop", est, 1, float("inf"), ref=ref)
        if co is None or op is None:
            continue
        runs.append(co["runs"])
        parts.append(f"{LABELS[est]} {co['median']:.2f}x closed vs {op['median']:.2f}x open "
                     f"(LMKF significantly better in {co['n_sig']}/{co['n_cells']} closed-loop cells)")
        holds.append(co["median"] < op["median"] and co["n_sig"] >= 0.8 * co["n_cells"])
    verdict = closed_loop_verdict(holds, len(OPEN_LOOP_CLAIMS))
    return dict(verdict=verdict, text="; ".join(parts) or "no data", runs=", ".join(sorted(set(runs))) or "0")


def closed_loop_verdict(holds, n_baselines) -> str | None:
    if not holds:
        return None
    if all(holds) and len(holds) == n_baselines:
        return "confirmed"
    return "partly" if any(holds) else "not confirmed"
