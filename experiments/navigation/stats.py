"""Statistics of policy evaluations: bootstrap intervals over episodes, IQM over training seeds.

* Per policy (one training seed): the success rate, collision rate, mean time to goal (over the
  successful episodes) and mean true cross-track error over N test episodes, each with a 95 %
  percentile bootstrap interval over episodes (:func:`bootstrap_ci`, 2,000 resamples).
* Over training seeds (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice"):
  the interquartile mean (IQM) of the per-run scores, computed by ``rliable.metrics.aggregate_iqm``
  (the mean of the middle 50 % of the runs x tasks scores, ``scipy.stats.trim_mean(..., 0.25)``),
  with a 95 % stratified-bootstrap percentile interval (:func:`iqm_ci`): runs are resampled with
  replacement within each task (here: each world set), as ``rliable.library.
  StratifiedBootstrap`` does. rliable's own ``library`` module does not import with arch 7.2 and
  pandas 3 (``deprecate_kwarg`` changed signature), so the resampling is done here with numpy;
  the statistic is rliable's.
"""

from __future__ import annotations

import math

import numpy as np


def bootstrap_ci(values, statistic=np.mean, *, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05):
    """(estimate, low, high): the statistic of ``values`` and its percentile bootstrap interval.

    Empty input gives (nan, nan, nan).
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(int(n_boot), x.size))
    boots = np.array([statistic(x[i]) for i in idx])
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return (float(statistic(x)), float(lo), float(hi))


def iqm(scores) -> float:
    """Interquartile mean of a (runs, tasks) score matrix (rliable's ``aggregate_iqm``)."""
    # optional extra: rliable (lmkf-gym[rl])
    from rliable.metrics import aggregate_iqm

    s = np.asarray(scores, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    return float(aggregate_iqm(s))


def iqm_ci(scores, *, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05):
    """(IQM, low, high) of a (runs, tasks) score matrix with a stratified bootstrap interval."""
    s = np.asarray(scores, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    if s.size == 0:
        return (math.nan, math.nan, math.nan)
    rng = np.random.default_rng(seed)
    n_runs, n_tasks = s.shape
    boots = np.empty(int(n_boot))
    cols = np.arange(n_tasks)[None, :]
    for b in range(int(n_boot)):
        rows = rng.integers(0, n_runs, size=(n_runs, n_tasks))  # resample runs within each task
        boots[b] = iqm(s[rows, cols])
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return (iqm(s), float(lo), float(hi))


def summarise(episodes: list[dict], *, n_boot: int = 2000, seed: int = 0) -> dict:
    """The evaluation summary of episode rows (see :func:`experiments.navigation.evaluate.run_episode`).

    Returns the ``--json`` keys (success_rate, collision_rate, mean_time_to_goal_s,
    mean_cross_track_m, episodes) and ``ci95`` with [low, high] of each.
    """
    succ = [float(e["success"]) for e in episodes]
    coll = [float(e["collision"]) for e in episodes]
    ttg = [e["time_s"] for e in episodes if e["success"]]
    xt = [e["mean_cross_track_m"] for e in episodes]
    out, ci = {}, {}
    for key, vals in (("success_rate", succ), ("collision_rate", coll), ("mean_time_to_goal_s", ttg),
                      ("mean_cross_track_m", xt)):
        est, lo, hi = bootstrap_ci(vals, n_boot=n_boot, seed=seed)
        out[key] = est
        ci[key] = [lo, hi]
    out["episodes"] = len(episodes)
    out["ci95"] = ci
    return out


def paired(episodes: list[dict], reference: list[dict], *, n_boot: int = 2000, seed: int = 0) -> dict:
    """This evaluation against a reference on the same episodes (same ``episode`` and
    ``world_seed``: same world, same noise).

    Returns the success and collision rate differences (this - reference) with bootstrap
    intervals over the paired episodes, the counts of episodes only one of them reached, and
    the mean paired time-to-goal difference (this - reference, negative: this is faster) over
    the episodes both reached, with its interval.

    Raises ValueError if the two do not hold the same episodes.
    """
    ref = {int(r["episode"]): r for r in reference}
    mine = {int(r["episode"]): r for r in episodes}
    if set(ref) != set(mine) or any(int(ref[k]["world_seed"]) != int(mine[k]["world_seed"]) for k in mine):
        raise ValueError("the paired evaluation must hold the same episodes (episode numbers and world_seed); "
                         "evaluate both with the same --difficulty, --world-split, --episodes and --seed0")
    keys = sorted(mine)
    ds = [float(_flag(mine[k]["success"])) - float(_flag(ref[k]["success"])) for k in keys]
    dc = [float(_flag(mine[k]["collision"])) - float(_flag(ref[k]["collision"])) for k in keys]
    both = [k for k in keys if _flag(mine[k]["success"]) and _flag(ref[k]["success"])]
    dt = [float(mine[k]["time_s"]) - float(ref[k]["time_s"]) for k in both]
    out = dict(episodes=len(keys), both_reached=len(both),
               only_this_reached=sum(1 for d in ds if d > 0), only_reference_reached=sum(1 for d in ds if d < 0))
    for key, vals in (("success_rate_diff", ds), ("collision_rate_diff", dc), ("time_to_goal_diff_s", dt)):
        est, lo, hi = bootstrap_ci(vals, n_boot=n_boot, seed=seed)
        out[key] = est
        out[key + "_ci95"] = [lo, hi]
    return out


def _flag(v) -> bool:
    return v is True or v == "True" or (not isinstance(v, str) and bool(v))
