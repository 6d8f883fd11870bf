"""Accuracy and consistency metrics shared by every estimator, replay and experiment.

Definitions (e_k = |p_hat_k - p_k| the robot position error at step k, run i of N):

* position RMSE per step over runs: RMSE_k = sqrt(mean_i e_{i,k}^2) (the paper's Fig. 3);
  time-averaged: mean_k RMSE_k (the paper's Figs. 4-7); for one run, sqrt(mean_k e_k^2);
* maximum absolute error: max_k e_k (the paper's Table 2 "MAE", a *maximum*, so the rows call
  it ``max_position_error_m``; databases written before the rename hold it as
  ``mae_position_m``, see :data:`LEGACY_KEYS`);
* landmark RMSE: sqrt(mean_j |l_hat_j - l_j|^2) over mapped landmarks, matched by id; with
  unknown ids each true landmark is matched to its nearest estimate inside a gate, and the
  unmatched true landmarks and the estimates matched by none are counted;
* NEES on the (x, y) marginal: eps_k = e_k^T P_k^-1 e_k with P_k the 2x2 position covariance
  (LMKF has no heading state, so every filter is compared on this marginal). A consistent
  filter has E[eps] = d = 2; the N-run average (1/N) sum_i eps_i is chi-square(N d)/N, with the
  two-sided 95 % bounds chi2.ppf([0.025, 0.975], N d) / N (Bar-Shalom, Li, Kirubarajan,
  "Estimation with Applications to Tracking and Navigation", 2001, Sec. 5.4.2);
* runtime per step: estimator wall time / number of control steps;
* absolute trajectory error ATE = sqrt(mean_k |T p_hat_k - p_k|^2) after an alignment T named
  by :data:`ALIGNMENTS` (:func:`ate`), and the relative pose error RPE over pose pairs (i, j)
  a fixed travelled distance or a fixed number of frames apart (:func:`rpe`), both in the
  definitions of Sturm et al., "A benchmark for the evaluation of RGB-D SLAM systems",
  IROS 2012, and of ``evo`` (Grupp 2017), which the tests check them against.

NaN errors (steps without truth) are ignored by every average.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle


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


def nees_2d(ex: float, ey: float, P) -> float:
    """:func:`nees` of one error (ex, ey) and one 2x2 covariance, in plain floats (no numpy
    overhead: the SLAM wrapper calls it every step). inf for a singular P."""
    a, b, c, d = float(P[0][0]), float(P[0][1]), float(P[1][0]), float(P[1][1])
    det = a * d - b * c
    if not det > 0:
        return math.inf
    return (d * ex * ex - (b + c) * ex * ey + a * ey * ey) / det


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


def landmark_rmse_by_id(ids, means, true_landmarks) -> float:
    """sqrt(mean_j |l_hat_j - l_{id_j}|^2) over the estimates whose id indexes ``true_landmarks``
    (the by-id RMSE of :func:`landmark_errors` without its bookkeeping: the SLAM wrapper
    computes it at every epoch); NaN when none does."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    truth = np.asarray(true_landmarks, dtype=float).reshape(-1, 2)
    ok = (ids >= 0) & (ids < truth.shape[0])
    if not ok.all():
        ids, means = ids[ok], means[ok]
    if ids.shape[0] == 0:
        return float("nan")
    d = means - truth[ids]
    return math.sqrt(float(np.einsum("ij,ij->", d, d)) / ids.shape[0])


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


#: metric keys renamed in result rows: old name -> new name (readers map the old one)
LEGACY_KEYS = {"mae_position_m": "max_position_error_m", "mae_ref_m": "max_ref_error_m"}


def upgrade_keys(row: dict) -> dict:
    """``row`` with the keys of :data:`LEGACY_KEYS` renamed (the new key wins if both exist)."""
    out = dict(row)
    for old, new in LEGACY_KEYS.items():
        if old in out:
            value = out.pop(old)
            if out.get(new) is None:
                out[new] = value
    return out


# -- trajectory alignment, ATE and RPE --------------------------------------------------------
#: alignments of :func:`ate`: ``none`` (the map frame fixed by the known initial pose; with a
#: compass the absolute heading is observable, so this is the headline number), ``origin``
#: (the first estimated pose moved onto the first true pose, evo's ``align_origin``), ``se2``
#: (the rotation and translation minimising the squared position errors: planar Umeyama /
#: Kabsch) and ``sim2`` (the same with a scale, Umeyama 1991).
ALIGNMENTS = ("none", "origin", "se2", "sim2")


@dataclass(frozen=True)
class Similarity2:
    """A planar similarity p -> s R(angle) p + t (``scale`` 1 for a rigid transform)."""

    angle_rad: float
    translation: np.ndarray
    scale: float = 1.0

    @property
    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        return np.array([[c, -s], [s, c]])

    def apply_xy(self, xy) -> np.ndarray:
        """Transform positions (..., 2)."""
        return self.scale * np.asarray(xy, dtype=float)[..., :2] @ self.rotation.T + self.translation

    def apply_pose(self, pose) -> np.ndarray:
        """Transform poses (..., 3): positions as :meth:`apply_xy`, headings + angle."""
        pose = np.asarray(pose, dtype=float)
        out = np.empty(pose.shape)
        out[..., :2] = self.apply_xy(pose)
        out[..., 2] = pose[..., 2] + self.angle_rad
        return out


IDENTITY = Similarity2(0.0, np.zeros(2), 1.0)


def fit_similarity_2d(source_xy, target_xy, *, with_scale: bool = False) -> Similarity2:
    """Least-squares planar fit of ``source`` onto ``target``: min sum |target - (s R source + t)|^2.

    Umeyama (1991), eqs. (34)-(43), in two dimensions: with the centred point sets P, G and the
    cross term H = sum_i P_i G_i^T, the rotation angle is atan2(sum (P_x G_y - P_y G_x),
    sum P . G) (a proper rotation, never a reflection), s = (sum of the rotated cross terms) /
    sum |P_i|^2 and t = mean(G) - s R mean(P). With a single point (or all points equal) the
    rotation is undetermined and angle 0 is returned (a pure translation).
    """
    p = np.asarray(source_xy, dtype=float).reshape(-1, 2)
    g = np.asarray(target_xy, dtype=float).reshape(-1, 2)
    if p.shape != g.shape:
        raise ValueError(f"source and target must have the same shape, got {p.shape} and {g.shape}")
    if p.shape[0] < 1 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(g))):
        raise ValueError(f"an alignment needs finite point pairs, got {p.shape[0]} (or non-finite ones)")
    pm, gm = p.mean(axis=0), g.mean(axis=0)
    P, G = p - pm, g - gm
    cross = float(np.sum(P[:, 0] * G[:, 1] - P[:, 1] * G[:, 0]))
    dot = float(np.sum(P * G))
    ang = float(np.arctan2(cross, dot))
    scale = 1.0
    if with_scale:
        var = float(np.sum(P * P))
        if not var > 0:
            raise ValueError("a scaled alignment needs points that are not all equal")
        scale = float(np.hypot(cross, dot)) / var
    c, s = np.cos(ang), np.sin(ang)
    R = np.array([[c, -s], [s, c]])
    return Similarity2(ang, gm - scale * R @ pm, scale)


def _finite_rows(estimated, reference):
    est = np.asarray(estimated, dtype=float)
    ref = np.asarray(reference, dtype=float)
    if est.shape != ref.shape or est.ndim != 2 or est.shape[1] not in (2, 3):
        raise ValueError(f"estimated and reference must both be (K, 3) poses or (K, 2) positions, "
                         f"got {est.shape} and {ref.shape}")
    ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(ref), axis=1)
    return est, ref, ok


def alignment(estimated, reference, method: str = "se2") -> Similarity2:
    """The transform of ``method`` (:data:`ALIGNMENTS`) that aligns ``estimated`` onto
    ``reference``, fitted on the rows where both are finite.

    ``origin`` needs poses (K, 3): T = Q_0 P_0^-1 (the first finite pair), so T P_0 = Q_0.
    """
    if method not in ALIGNMENTS:
        raise ValueError(f"unknown alignment {method!r}; valid choices: {', '.join(ALIGNMENTS)}")
    est, ref, ok = _finite_rows(estimated, reference)
    if method == "none":
        return IDENTITY
    if not ok.any():
        raise ValueError("no step where both the estimate and the reference are finite")
    if method == "origin":
        if est.shape[1] != 3:
            raise ValueError("origin alignment needs poses (K, 3) with headings")
        i = int(np.argmax(ok))
        ang = float(ref[i, 2] - est[i, 2])
        c, s = np.cos(ang), np.sin(ang)
        t = ref[i, :2] - np.array([[c, -s], [s, c]]) @ est[i, :2]
        return Similarity2(ang, t, 1.0)
    return fit_similarity_2d(est[ok, :2], ref[ok, :2], with_scale=(method == "sim2"))


@dataclass(frozen=True)
class TrajectoryError:
    """ATE or RPE of one trajectory: RMSE of the errors, and the errors themselves."""

    rmse: float
    errors: np.ndarray          # one per compared step (ATE) or pose pair (RPE)
    transform: Similarity2 = IDENTITY  # ATE: the alignment applied to the estimate
    pairs: np.ndarray | None = None    # RPE: (n, 2) indices into the input rows


def ate(estimated, reference, alignment_method: str = "none") -> TrajectoryError:
    """Absolute trajectory error: position errors after the alignment of ``alignment_method``.

    ``estimated`` and ``reference`` are (K, 3) poses or (K, 2) positions at the same steps;
    rows where either is not finite are left out (and out of the fit). Equals evo's APE
    (translation part) with the matching alignment; ``none`` equals :func:`rmse` of
    :func:`position_errors`.
    """
    T = alignment(estimated, reference, alignment_method)
    est, ref, ok = _finite_rows(estimated, reference)
    e = position_errors(T.apply_xy(est[ok]), ref[ok])
    return TrajectoryError(rmse(e), e, T)


#: units of the RPE interval
RPE_UNITS = ("m", "frames")


def rpe_pairs(reference, delta: float, unit: str = "m") -> np.ndarray:
    """Consecutive pose pairs (i, j) of the relative pose error (evo's consecutive pairs).

    ``unit='frames'``: (0, d), (d, 2d), ...; ``unit='m'``: starting from i = 0, j is the first
    step at which the path travelled along ``reference`` since i reaches ``delta`` metres, and
    the next pair starts at j (evo's ``filter_pairs_by_path`` with ``pairs_from_reference``).
    The path is measured on the reference (the truth), so every estimator is compared over the
    same pairs.
    """
    if unit not in RPE_UNITS:
        raise ValueError(f"unknown RPE unit {unit!r}; valid choices: {', '.join(RPE_UNITS)}")
    ref = np.asarray(reference, dtype=float)
    K = ref.shape[0]
    if unit == "frames":
        if int(delta) != delta or delta < 1:
            raise ValueError(f"an RPE interval in frames must be a whole number >= 1, got {delta!r}")
        ids = np.arange(0, K, int(delta))
        return np.stack([ids[:-1], ids[1:]], axis=1).astype(np.int64)
    if not (np.isfinite(delta) and delta > 0):
        raise ValueError(f"an RPE interval in metres must be > 0, got {delta!r}")
    step = np.hypot(*np.diff(ref[:, :2], axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(step)])
    ids = [0]
    while True:
        j = int(np.searchsorted(cum, cum[ids[-1]] + delta, side="left"))
        if j >= K:
            break
        ids.append(max(j, ids[-1] + 1))
    ids = np.asarray(ids, dtype=np.int64)
    return np.stack([ids[:-1], ids[1:]], axis=1)


def _relative(pose, pairs):
    """Relative motions P_i^-1 P_j of poses (K, 3) over pairs: (n, 2) translations, (n,) angles."""
    a, b = pose[pairs[:, 0]], pose[pairs[:, 1]]
    d = b[:, :2] - a[:, :2]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    t = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
    return t, b[:, 2] - a[:, 2]


def rpe(estimated, reference, delta: float = 10.0, unit: str = "m") -> tuple[TrajectoryError, TrajectoryError]:
    """Relative pose error over the pairs of :func:`rpe_pairs`: (translation, heading).

    For a pair (i, j), with relative motions Q = Q_i^-1 Q_j of the reference and
    P = P_i^-1 P_j of the estimate, E = Q^-1 P (Sturm et al. 2012, eq. (1)); the translation
    error is |t(E)| = |t(P) - t(Q)| (m) and the heading error |wrap(angle(P) - angle(Q))| (rad),
    evo's RPE with ``translation_part`` and ``rotation_angle_rad``. Needs poses (K, 3); rows
    where either is not finite are dropped before the pairs are formed. With no pair (a path
    shorter than ``delta``) both RMSEs are NaN.
    """
    est, ref, ok = _finite_rows(estimated, reference)
    if est.shape[1] != 3:
        raise ValueError("RPE needs poses (K, 3) with headings")
    est, ref = est[ok], ref[ok]
    pairs = rpe_pairs(ref, delta, unit) if ref.shape[0] else np.zeros((0, 2), dtype=np.int64)
    rows = np.flatnonzero(ok)[pairs] if pairs.size else pairs
    tq, aq = _relative(ref, pairs)
    tp, ap = _relative(est, pairs)
    et = np.hypot(*(tp - tq).T) if pairs.shape[0] else np.zeros(0)
    eh = np.abs(wrap_angle(ap - aq)) if pairs.shape[0] else np.zeros(0)
    return (TrajectoryError(rmse(et), et, IDENTITY, rows), TrajectoryError(rmse(eh), eh, IDENTITY, rows))


def rpe_point_distance(estimated, reference, delta: float = 10.0) -> TrajectoryError:
    """RPE on positions only (no heading needed, e.g. against GPS): for the pairs of
    :func:`rpe_pairs` (``delta`` metres along ``reference``), the error
    | |q_j - q_i| - |p_j - p_i| | (m), evo's RPE with ``point_distance``. Rows where either
    is not finite are dropped first."""
    est, ref, ok = _finite_rows(np.asarray(estimated, dtype=float)[:, :2], np.asarray(reference, dtype=float)[:, :2])
    est, ref = est[ok], ref[ok]
    pairs = rpe_pairs(ref, delta, "m") if ref.shape[0] else np.zeros((0, 2), dtype=np.int64)
    if pairs.shape[0] == 0:
        return TrajectoryError(float("nan"), np.zeros(0), IDENTITY, pairs)
    dq = np.hypot(*(ref[pairs[:, 1]] - ref[pairs[:, 0]]).T)
    dp = np.hypot(*(est[pairs[:, 1]] - est[pairs[:, 0]]).T)
    e = np.abs(dq - dp)
    return TrajectoryError(rmse(e), e, IDENTITY, np.flatnonzero(ok)[pairs])


def trajectory_metrics(estimated, reference, *, rpe_distance_m: float = 10.0) -> dict:
    """The trajectory columns of a result row, each named after its alignment or interval:

    ``ate_none_m``, ``ate_se2_m`` (:func:`ate`), ``rpe_{D}m_m`` / ``rpe_{D}m_heading_rad`` (RPE
    over pairs ``rpe_distance_m`` apart along the reference) and ``rpe_frame_m`` /
    ``rpe_frame_heading_rad`` (consecutive frames). Poses (K, 3); NaN where undefined.
    """
    est = np.asarray(estimated, dtype=float)
    ref = np.asarray(reference, dtype=float)
    out = {}
    for method in ("none", "se2"):
        try:
            out[f"ate_{method}_m"] = ate(est, ref, method).rmse
        except ValueError:      # fewer than 2 finite pairs
            out[f"ate_{method}_m"] = float("nan")
    d = f"{rpe_distance_m:g}".replace(".", "p")
    for key, (delta, unit) in ((f"rpe_{d}m", (rpe_distance_m, "m")), ("rpe_frame", (1, "frames"))):
        tr, hd = rpe(est, ref, delta, unit)
        out[f"{key}_m"] = tr.rmse
        out[f"{key}_heading_rad"] = hd.rmse
    return out


class _quiet:
    """Silence numpy's 'mean of empty slice' warnings inside nan-reductions."""

    def __enter__(self):
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)
