"""Accuracy and consistency metrics shared by every estimator, replay and experiment.

Definitions (e_k = |p_hat_k - p_k| the robot position error at step k, run i of N):

* position RMSE per step over runs: RMSE_k = sqrt(mean_i e_{i,k}^2) (the paper's Fig. 3);
  time-averaged: mean_k RMSE_k (the paper's Figs. 4-7); for one run, sqrt(mean_k e_k^2);
* maximum absolute error: max_k e_k (the paper's Table 2 "MAE");
* landmark RMSE: sqrt(mean_j |l_hat_j - l_j|^2) over mapped landmarks, matched by id; with
  unknown ids each true landmark is matched to its nearest estimate inside a gate, and the
  unmatched true landmarks and the estimates matched by none are counted;
* NEES on the (x, y) marginal: eps_k = e_k^T P_k^-1 e_k with P_k the 2x2 position covariance
  (LMKF has no heading state, so every filter is compared on this marginal). A consistent
  filter has E[eps] = d = 2; the N-run average (1/N) sum_i eps_i is chi-square(N d)/N, with the
  two-sided 95 % bounds chi2.ppf([0.025, 0.975], N d) / N (Bar-Shalom, Li, Kirubarajan,
  "Estimation with Applications to Tracking and Navigation", 2001, Sec. 5.4.2);
* runtime per step: estimator wall time / number of control steps.

NaN errors (steps without truth) are ignored by every average.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def position_errors(estimated_xy, true_xy) -> np.ndarray:
    """Euclidean position error per step, shape (...,); NaN where the truth is NaN."""
    d = np.asarray(estimated_xy, dtype=float)[..., :2] - np.asarray(true_xy, dtype=float)[..., :2]
    return np.hypot(d[..., 0], d[..., 1])


def rmse(errors) -> float:
    """sqrt(mean e^2) over all finite entries (one run: the time RMSE); NaN if none."""
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def rmse_per_step(errors) -> np.ndarray:
    """RMSE over runs at each step: errors (N, K) -> (K,)."""
    e = np.asarray(errors, dtype=float)
    with np.errstate(invalid="ignore"), _quiet():
        return np.sqrt(np.nanmean(e * e, axis=0))


def time_averaged_rmse(errors) -> float:
    """mean over steps of :func:`rmse_per_step` (errors (N, K))."""
    r = rmse_per_step(np.atleast_2d(errors))
    r = r[np.isfinite(r)]
    return float(r.mean()) if r.size else float("nan")


def max_abs_error(errors) -> float:
    """Maximum absolute position error over the finite entries (NaN if none)."""
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    return float(e.max()) if e.size else float("nan")


def nees(errors_xy, covariances) -> np.ndarray:
    """NEES eps = e^T P^-1 e for position errors (..., 2) and covariances (..., 2, 2).

    Closed-form 2x2 inverse. A singular covariance gives inf, or NaN (undefined, left out of
    averages) when the error is exactly zero too (the known start pose); a NaN error gives NaN.
    """
    e = np.asarray(errors_xy, dtype=float)
    P = np.asarray(covariances, dtype=float)
    a, b, c, d = P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1]
    det = a * d - b * c
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (d * e[..., 0] ** 2 - (b + c) * e[..., 0] * e[..., 1] + a * e[..., 1] ** 2) / det
    singular = ~(det > 0) & np.isfinite(e).all(axis=-1)
    # singular covariance: NaN (undefined) for a zero error (e.g. the known start), else inf
    zero = (e[..., 0] == 0) & (e[..., 1] == 0)
    return np.where(singular, np.where(zero, np.nan, np.inf), q)


def nees_bounds(n_runs: int, dim: int = 2, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square bounds of the N-run average NEES: chi2.ppf(., N d) / N.

    >>> [round(v, 2) for v in nees_bounds(50, 2)]
    [1.48, 2.59]
    """
    n_runs, dim = int(n_runs), int(dim)
    if n_runs < 1 or dim < 1:
        raise ValueError(f"n_runs and dim must be >= 1, got {n_runs} and {dim}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    from scipy.stats import chi2  # lazy: keeps `import lmkf` light

    a = (1.0 - confidence) / 2.0
    dof = n_runs * dim
    return float(chi2.ppf(a, dof) / n_runs), float(chi2.ppf(1.0 - a, dof) / n_runs)


@dataclass(frozen=True)
class Consistency:
    """NEES over N runs: time-averaged mean, the N-run bounds, the share of steps inside."""

    mean: float
    lower: float
    upper: float
    fraction_inside: float
    n_runs: int

    @property
    def inside(self) -> bool:
        return self.lower <= self.mean <= self.upper


def nees_consistency(nees_runs, dim: int = 2, confidence: float = 0.95) -> Consistency:
    """Consistency test of NEES values (N, K) from N independent runs.

    The N-run average NEES at each step is compared with :func:`nees_bounds`; ``mean`` is its
    time average (steps where any run is not finite are left out).
    """
    eps = np.atleast_2d(np.asarray(nees_runs, dtype=float))
    N = eps.shape[0]
    ok = np.isfinite(eps).all(axis=0)
    avg = eps[:, ok].mean(axis=0)
    lo, hi = nees_bounds(N, dim, confidence)
    if avg.size == 0:
        return Consistency(float("nan"), lo, hi, float("nan"), N)
    inside = float(np.mean((avg >= lo) & (avg <= hi)))
    return Consistency(float(avg.mean()), lo, hi, inside, N)


@dataclass(frozen=True)
class LandmarkMatch:
    """Landmark accuracy of one map: RMSE over matched landmarks and the bookkeeping."""

    rmse_m: float
    matched: int
    unmatched_true: int    # true landmarks with no estimate (by id) / none inside the gate
    spurious: int          # estimates matched to no true landmark


def landmark_errors(ids, means, true_landmarks, *, by_id: bool = True, gate_m: float = 5.0,
                    true_ids=None) -> LandmarkMatch:
    """Landmark RMSE of an estimated map against the true landmark positions.

    Parameters
    ----------
    ids, means : the map (n,) and (n, 2).
    true_landmarks : (L, 2) true positions, row = id.
    by_id : match by id (ids >= 0 index ``true_landmarks``; ids < 0 are spurious). When False,
        each true landmark is matched to its nearest estimate within ``gate_m`` metres,
        one to one (greedily, closest pairs first), so one estimate never serves two trees.
    true_ids : the true landmarks that count (e.g. those the sensor ever saw); default all.
    """
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    truth = np.asarray(true_landmarks, dtype=float).reshape(-1, 2)
    L = truth.shape[0]
    consider = np.arange(L) if true_ids is None else np.unique(np.asarray(true_ids, dtype=np.int64))
    consider = consider[(consider >= 0) & (consider < L)]
    if by_id:
        valid = (ids >= 0) & (ids < L)
        d = means[valid] - truth[ids[valid]]
        sq = np.sum(d * d, axis=1)
        matched_ids = np.unique(ids[valid])
        unmatched = int(np.setdiff1d(consider, matched_ids).size)
        spurious = int((~valid).sum())
        r = float(np.sqrt(sq.mean())) if sq.size else float("nan")
        return LandmarkMatch(r, int(valid.sum()), unmatched, spurious)
    if means.shape[0] == 0 or consider.size == 0:
        return LandmarkMatch(float("nan"), 0, int(consider.size), int(means.shape[0]))
    # one-to-one greedy matching: closest (true, estimate) pairs inside the gate first
    t = truth[consider]
    d2 = np.sum((t[:, None, :] - means[None, :, :]) ** 2, axis=2)
    ti, ei = np.nonzero(d2 <= gate_m * gate_m)
    order = np.argsort(d2[ti, ei], kind="stable")
    t_used = np.zeros(t.shape[0], dtype=bool)
    e_used = np.zeros(means.shape[0], dtype=bool)
    sq = []
    for q in order:
        a, b = ti[q], ei[q]
        if not (t_used[a] or e_used[b]):
            t_used[a] = e_used[b] = True
            sq.append(d2[a, b])
    r = float(np.sqrt(np.mean(sq))) if sq else float("nan")
    return LandmarkMatch(r, len(sq), int((~t_used).sum()), int((~e_used).sum()))


class _quiet:
    """Silence numpy's 'mean of empty slice' warnings inside nan-reductions."""

    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)
