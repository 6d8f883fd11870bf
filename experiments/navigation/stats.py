"""Statistics of policy evaluations: bootstrap intervals over episodes, IQM over training seeds.

* Per policy (one training seed): the success rate, collision rate, mean time to goal (over the
  successful episodes) and mean true cross-track error over N test episodes, each with a 95 %
  percentile bootstrap interval over episodes (:func:`bootstrap_ci`, 2,000 resamples).
* Over training seeds (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice"):
  the interquartile mean (IQM) of the per-run scores (rliable's ``metrics.aggregate_iqm``)
  (the mean of the middle 50 % of the runs x tasks scores, ``scipy.stats.trim_mean(..., 0.25)``),
  with a 95 % stratified-bootstrap percentile interval (:func:`iqm_ci`): runs are resampled with
  replacement within each task (here: each world set), as ``rliable.library.
  StratifiedBootstrap`` does; performance profiles (:func:`performance_profile`) and the
  probability of improvement (:func:`probability_of_improvement`) likewise.
* Why not rliable itself: ``rliable.library`` (1.2.0) does not import with arch 7.2 under pandas 3
  (``deprecate_kwarg`` changed signature), and arch 8 drops the ``random_state`` keyword rliable
  passes; it imports and runs with pandas 2.3. These functions are the same statistics in numpy
  (vectorised, no pandas); tests/experiments/test_policy_stats.py checks them against rliable's
  own results on a committed fixture (tests/experiments/data/rliable_reference.json, written by
  rliable 1.2.0 under pandas 2.3.3 with tests/experiments/data/make_rliable_reference.py).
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


def _matrix(scores, name="scores") -> np.ndarray:
    """A (runs, tasks) float matrix (a 1-D input is one task); refuses NaN and empty input."""
    s = np.asarray(scores, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"{name} must be a non-empty (runs, tasks) matrix, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"{name} holds NaN or inf: every (run, task) needs a finite score")
    return s


def iqm(scores) -> float:
    """Interquartile mean of a (runs, tasks) score matrix: the mean of its middle 50 % of
    scores, ``scipy.stats.trim_mean(scores, 0.25, axis=None)`` (rliable's ``aggregate_iqm``)."""
    return float(_iqm_rows(_matrix(scores).reshape(1, -1))[0])


def _iqm_rows(flat: np.ndarray) -> np.ndarray:
    """The IQM of each row of a (B, N) array (trim_mean's rule: cut int(0.25 N) at each end)."""
    n = flat.shape[1]
    cut = int(0.25 * n)
    return np.sort(flat, axis=1)[:, cut:n - cut].mean(axis=1)


def stratified_resample(scores, n_boot: int, rng) -> np.ndarray:
    """``n_boot`` stratified bootstrap resamples of a (runs, tasks) matrix, shape (n_boot, runs, tasks):
    within each task (column) the runs are drawn with replacement, independently of the other
    tasks (rliable's ``StratifiedBootstrap`` with ``task_bootstrap=False``)."""
    s = _matrix(scores)
    n_runs, n_tasks = s.shape
    rows = rng.integers(0, n_runs, size=(int(n_boot), n_runs, n_tasks))
    return s[rows, np.arange(n_tasks)[None, None, :]]


def _percentile_interval(boots, alpha):
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2], axis=0)
    return lo, hi


def iqm_ci(scores, *, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05):
    """(IQM, low, high) of a (runs, tasks) score matrix with a 95 % stratified-bootstrap
    percentile interval (rliable's ``get_interval_estimates`` with ``aggregate_iqm``)."""
    s = _matrix(scores)
    boots = stratified_resample(s, n_boot, np.random.default_rng(seed))
    lo, hi = _percentile_interval(_iqm_rows(boots.reshape(len(boots), -1)), alpha)
    return (iqm(s), float(lo), float(hi))


def score_distribution(scores, taus) -> np.ndarray:
    """The performance profile of a (runs, tasks) matrix: for each threshold tau, the fraction of
    all (run, task) scores above tau, ``mean(scores > tau)`` (rliable's ``score_distributions``)."""
    s = _matrix(scores)
    t = np.asarray(taus, dtype=float)
    return (s.reshape(1, -1) > t[:, None]).mean(axis=1)


def performance_profile(scores, taus, *, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05):
    """(profile, low, high) at each tau, with stratified-bootstrap percentile intervals
    (rliable's ``create_performance_profile``)."""
    s = _matrix(scores)
    t = np.asarray(taus, dtype=float)
    boots = stratified_resample(s, n_boot, np.random.default_rng(seed)).reshape(int(n_boot), 1, -1)
    lo, hi = _percentile_interval((boots > t[None, :, None]).mean(axis=2), alpha)
    return score_distribution(s, t), lo, hi


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per task, averaged over tasks, of (..., runs_x, tasks) and
    (..., runs_y, tasks) arrays: the Mann-Whitney U statistic over runs_x * runs_y."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (gt + 0.5 * eq).mean(axis=-1)


def probability_of_improvement(scores_x, scores_y, *, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05):
    """(P(X > Y), low, high): the probability that a run of X scores above a run of Y on a task
    (ties count 1/2), averaged over tasks (Agarwal et al. 2021, rliable's
    ``probability_of_improvement``), with a percentile interval of a bootstrap that resamples the
    runs of X and of Y independently within each task (rliable's ``StratifiedIndependentBootstrap``)."""
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"scores_x and scores_y must have the same tasks (columns), got {x.shape[1]} "
                         f"and {y.shape[1]}")
    rng = np.random.default_rng(seed)
    bx, by = stratified_resample(x, n_boot, rng), stratified_resample(y, n_boot, rng)
    lo, hi = _percentile_interval(_poi(bx, by), alpha)
    return (float(_poi(x, y)), float(lo), float(hi))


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
