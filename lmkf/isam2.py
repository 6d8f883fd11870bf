"""A smoothing reference: planar SLAM as a factor graph solved by iSAM2 (GTSAM), on the same
inputs as the filters. Registered as ``"isam2"`` when the optional ``gtsam`` extra is installed.

Variables: the pose x_k = (x, y, theta) (a ``gtsam.Pose2``) at every control step k that has a
measurement (an observation epoch or a compass reading; see "Odometry between poses") and every
mapped landmark l_j (a 2-D point). Factors, each with the noise the filters assume
(:class:`lmkf.config.FilterConfig`):

* a prior on x_0 at the known initial pose (standard deviation ``prior_sigma``: the filters
  start with P = 0, the map frame);
* an odometry between-factor x_k -> x_{k+1} from eq. (1) of the paper (:mod:`lmkf.vehicle`).
  In the frame of x_k the motion over dt is independent of theta::

      u = (v dt cos G, v dt sin G, v dt sin(G) / D)

  with covariance J Q J^T, Q = diag(sigma_v^2, sigma_G^2) and J = du/d(v, G) expressed in
  the tangent space of u (translation rotated by -u_theta); J Q J^T has rank 2 (the motion
  has 2 inputs for 3 coordinates), so ``motion_floor_sigma^2`` is added on the diagonal;
* the compass reading theta_c of step k as a heading prior on x_k (``PoseRotationPrior2D``,
  sigma_theta): exactly the information LMKF and ``ekf_compass`` use (a NaN reading adds
  none);
* a bearing-range factor per detection (sigma_phi, sigma_r), from the pose of the sensor:
  with a lever arm o (Victoria Park) an auxiliary sensor pose s_k = x_k * (o, 0) is tied to
  x_k by a between-factor of standard deviation ``lever_arm_sigma`` (once: a second epoch at
  the same step, i.e. two updates without a predict between them, reuses s_k).

Odometry between poses: a step without a measurement gets no pose variable. The odometry from
the newest pose variable x_a to the next measured step k enters the graph as one between-factor
x_a -> x_k whose mean is the composition u_a ... u_{k-1} and whose covariance is propagated with
right perturbations (u = u' u'', Sigma = Ad(u''^-1) Sigma' Ad(u''^-1)^T + Sigma''): the first-order
marginal of the intermediate poses, which no factor constrains. With a compass reading at every
step (the simulator's logs) every step keeps its variable and the graph is the one with a pose per
step; on Victoria Park (compass and laser only at the 7,230 scans of 73,165 steps) it holds one
pose per scan, as the issue 23 sec. 6 profile asked (the iSAM2 update and the landmark marginals
grew with the 10x longer pose chain). :meth:`ISAM2SLAM.batch_solve` fills the steps between pose
variables by composing their odometry onto the optimum of the variable before them.

iSAM2 (Kaess et al., "iSAM2: Incremental smoothing and mapping using the Bayes tree", IJRR
2012) is updated once at every observation epoch with the factors gathered since the last one.
Between epochs the current pose and its covariance are predicted as a filter would (eq. (1)
on the mean, P <- Gv P Gv^T + Gu Q Gu^T, and the scalar compass update on the 3x3 pose
marginal), starting from iSAM2's estimate and marginal of the epoch's pose. So ``pose`` and
``pose_cov`` are *causal* (the pose at step k given the data up to k), comparable with the
filters' estimates like for like. :meth:`ISAM2SLAM.batch_solve` optimises the whole graph
with Levenberg-Marquardt at the end (from the iSAM2 estimate): the smoothed optimum.

Association: known ids when the detections carry them (``known_association``); otherwise
Bailey's gated nearest neighbour (:mod:`lmkf.association`) with S = Hv P_x Hv^T +
Hf P_l Hf^T + R built from the *marginals* of the current pose (the prediction above) and of
each landmark (iSAM2's marginal covariance, in the world frame), without the pose-landmark
cross-covariance that a smoother does not keep at hand; only landmarks within
``candidate_range_m`` of the sensor are candidates. iSAM2's marginals cost milliseconds each
and grow with the Bayes tree (computing every candidate's at every epoch took 68 % of the
Victoria Park run, 3.5 ms each at 100 landmarks), so each candidate's NIS is first computed
with the last marginal computed for it: a marginal only shrinks as factors are added, so that
NIS is a lower bound of the exact one, and a candidate whose bound exceeds ``gate_augment``
for every detection cannot match, nor keep a detection from being new, with the exact marginal
either. Only the others get this epoch's marginal (and their NIS again): the decisions are
those of exact marginals for every candidate (up to relinearisation, which can move a marginal
either way by round-off). A known id seen twice in one epoch:
the first detection counts, the others are dropped (the one rule of :mod:`lmkf.association`).

Covariances: GTSAM's Pose2 marginals are in the body frame (x * Exp(xi)); they are rotated to
the world frame (blkdiag(R(theta), 1)) before they are returned or used.

Guarded update (issue 12: valid input never makes it raise a gtsam error or return a non-finite
or non-PSD covariance; every repair is counted in ``stats``, an :class:`ISAM2Stats`):

* a detection nearer than ``MIN_RANGE_M`` = 1e-4 m is dropped (``near_detections_dropped``,
  also in ``detections_dropped``), and a landmark that near the sensor is no association
  candidate: GTSAM's bearing of a point within 1e-5 m is 0 with a zero Jacobian
  (``Rot2::relativeBearing``), so iSAM2 stopped as indeterminate near the landmark (r = 1e-12
  m at bearing pi) or returned NaN means and marginals (r = 1e-148 m at bearing 0);
* when iSAM2 still raises (``RuntimeError``, e.g. IndeterminantLinearSystemException) or
  returns a non-finite pose, marginal or landmark, the epoch is retried (``solver_retries``):
  iSAM2 is rebuilt from the whole graph, linearised afresh at the last finite estimate, with
  every odometry covariance whose eigenvalues span more than ``MAX_ODOMETRY_COND`` = 1e8 given
  (largest eigenvalue / 1e8) on its diagonal (``factors_floored``; seen: sigma_G = 10 rad over
  v dt = 5 km, ~1e17 against the 1e-4 m floor, indeterminate near x_1). If the rebuilt graph
  fails too, it is rebuilt once more without the epoch's landmark factors and the landmarks
  they created (``epoch_factors_skipped``; the detections are then not counted as used).
  :class:`SmootherFailure` (documented, never seen in the property tests) only if that fails;
* a returned pose covariance whose smallest eigenvalue is below -``PSD_TOL`` (1e-12) of its
  largest has its negative eigenvalues clipped to 0 (``covariance_repairs``; seen: the compass
  update of the causal marginal with sigma_theta = 1e-6 against P_thth ~ 1e7 cancelled to a
  relative eigenvalue of -1).

None of these fires on normal input, whose results are unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.association import DROP, NEW, associate_nearest, nis_and_logdet
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator, EstimatorStats
from lmkf_gym.lmkf.landmarks import initialise_landmark
from lmkf_gym.lmkf.validation import begin_update, check_control
from lmkf_gym.lmkf.vehicle import motion, motion_jacobians, observe_jacobians

try:
    import gtsam
except ImportError as exc:  # pragma: no cover - the registry checks before importing
    raise ImportError("lmkf.isam2 needs the optional extra 'gtsam': pip install 'lmkf-gym[gtsam]'") from exc


@dataclass(frozen=True)
class ISAM2Config(FilterConfig):
    """Configuration of :class:`ISAM2SLAM`: the noise it assumes (the :class:`FilterConfig`
    fields) and the solver's settings.

    Attributes
    ----------
    relinearize_threshold : iSAM2's relinearisation threshold (tangent-space step size);
        GTSAM's default. On the closed-loop log 0.01 with relinearisation at every update gave
        the same RMSE to 0.3 mm and took three times as long.
    relinearize_skip : relinearise every this many updates (GTSAM's default).
    factorization : iSAM2's elimination, "QR" or "CHOLESKY" (GTSAM's default). With the
        rank-2 odometry and its 1e-4 floor the information spans ~8 orders of magnitude, and
        Cholesky stopped as "indeterminate" on 4 of the first 24 sweep runs (open loop at
        3 m/s, sigma 3-5 deg); QR eliminates the same system without squaring it.
    iterations_per_epoch : iSAM2 updates per observation epoch; each does one Gauss-Newton
        step, so values > 1 (extra updates without new factors) iterate closer to the optimum
        of the graph so far.
    motion_floor_sigma : standard deviation (m, m, rad) added to the rank-2 odometry
        covariance so that it can be inverted.
    prior_sigma : standard deviation of the initial-pose prior.
    lever_arm_sigma : standard deviation of the tie between a pose and its sensor pose (a
        tighter one makes iSAM2's linear systems too ill-conditioned to factor on Victoria Park).
    candidate_range_m : landmarks farther than this from the sensor are not association
        candidates (unknown ids only).
    """

    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10
    iterations_per_epoch: int = 1
    factorization: str = "QR"
    motion_floor_sigma: float = 1e-4
    prior_sigma: float = 1e-6
    lever_arm_sigma: float = 1e-3
    candidate_range_m: float = 60.0

    def __post_init__(self):
        super().__post_init__()
        cls = type(self).__name__
        for name in ("relinearize_threshold", "motion_floor_sigma", "prior_sigma", "lever_arm_sigma",
                     "candidate_range_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{cls}.{name} must be a finite number > 0, got {v!r}")
        if self.factorization not in ("QR", "CHOLESKY"):
            raise ValueError(f"{cls}.factorization must be 'QR' or 'CHOLESKY', got {self.factorization!r}")
        for name in ("relinearize_skip", "iterations_per_epoch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{cls}.{name} must be an integer >= 1, got {v!r}")


#: GTSAM's bearing of a point within 1e-5 m of the sensor is 0 with a zero Jacobian
#: (``Rot2::relativeBearing``): such a factor leaves the landmark's tangential coordinate free
#: (IndeterminantLinearSystemException) or NaN. Detections nearer than this are dropped.
MIN_RANGE_M = 1e-4


#: in a retry (module docstring, "Guarded update"), an odometry covariance whose eigenvalues
#: span more than this ratio gets (largest eigenvalue / MAX_ODOMETRY_COND) added on its diagonal
MAX_ODOMETRY_COND = 1e8

#: a returned covariance whose smallest eigenvalue is below -PSD_TOL x its largest is repaired
#: (eigenvalues clipped at 0) and counted in ``stats.covariance_repairs``
PSD_TOL = 1e-12


class SmootherFailure(RuntimeError):
    """iSAM2 failed on an epoch even after every repair of the guarded update (module
    docstring); not seen on any input of the property tests."""


class _Unusable(Exception):
    """iSAM2 returned a non-finite estimate or marginal."""


@dataclass
class ISAM2Stats(EstimatorStats):
    """:class:`EstimatorStats` plus the smoother's repairs (module docstring, "Guarded update")."""

    near_detections_dropped: int = 0   # range < MIN_RANGE_M (also in detections_dropped)
    solver_retries: int = 0            # updates retried after iSAM2 failed
    factors_floored: int = 0           # odometry factors whose covariance was floored in a retry
    epoch_factors_skipped: int = 0     # landmark factors of an epoch left out when a retry failed too


def _X(k: int) -> int:
    return gtsam.symbol("x", k)


def _L(j: int) -> int:
    return gtsam.symbol("l", j)


def _S(k: int) -> int:
    return gtsam.symbol("s", k)


def _psd(M: np.ndarray) -> tuple[np.ndarray, bool]:
    """(M, False) when the symmetric M is PSD within PSD_TOL, else (M with its negative
    eigenvalues set to 0, True)."""
    w, V = np.linalg.eigh(M)
    if w[0] >= -PSD_TOL * max(abs(w[0]), abs(w[-1])):
        return M, False
    M = (V * np.maximum(w, 0.0)) @ V.T
    return 0.5 * (M + M.T), True


def _to_world(cov_body: np.ndarray, theta: float) -> np.ndarray:
    """A Pose2 covariance from GTSAM's body-frame tangent to world (x, y, theta)."""
    c, s = math.cos(theta), math.sin(theta)
    A = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return A @ cov_body @ A.T


class ISAM2SLAM(Estimator):
    """Smoothing-based planar SLAM with iSAM2 (module docstring). Registered as ``"isam2"``."""

    name = "isam2"
    label = "iSAM2 (smoother)"
    config_class = ISAM2Config
    has_heading_state = True
    uses_compass = True
    compass_is_measurement = True   # heading prior factors: a noisy measurement of the pose
    opt_in = True                   # a costly reference: run when named
    map_fixed_in_predict = True
    uses_rng = False
    is_smoother = True              # batch_solve(): the batch optimum of the whole graph

    def __init__(self, config: ISAM2Config | None = None):
        super().__init__()
        self.stats = ISAM2Stats()
        cfg = config or self.config_class()
        self.config = cfg
        self.offset = tuple(cfg.sensor_offset_m)
        self._has_offset = any(abs(o) > 0 for o in self.offset)
        self.Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
        self.R = np.diag([cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2])
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(cfg.relinearize_threshold)
        params.relinearizeSkip = cfg.relinearize_skip
        params.setFactorization(cfg.factorization)
        self._params = params
        self._isam = gtsam.ISAM2(params)
        self._graph = gtsam.NonlinearFactorGraph()        # every factor (for the batch solve)
        self._initial = gtsam.Values()                    # every initial value
        self._odometry: dict[int, tuple] = {}             # graph index -> (a, b, u, cov) of each odometry factor
        self._steps: list[tuple] = []                     # (v dt cos G, v dt sin G, dtheta) of every step
        self._anchor = 0                                  # the step of the newest pose variable
        self._pending: tuple | None = None                # (u, cov) from the anchor to step k, not in the graph
        self._n_poses = 1                                 # pose variables in the graph (x_0 ...)
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._compass_noise = gtsam.noiseModel.Isotropic.Sigma(1, cfg.sigma_theta_rad)
        self._br_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([cfg.sigma_phi_rad, cfg.sigma_r_m]))
        self._tight = gtsam.noiseModel.Isotropic.Sigma(3, cfg.prior_sigma)
        self._arm = gtsam.noiseModel.Isotropic.Sigma(3, cfg.lever_arm_sigma)
        self._k = 0
        self._x = np.array(cfg.initial_pose, dtype=float)
        self._P = np.zeros((3, 3))
        self._ids: list[int] = []                         # landmark id of map index j
        self._index_of: dict[int, int] = {}
        self._lm = np.zeros((0, 2))                       # landmark means (latest estimate)
        self._lm_cov = np.zeros((0, 2, 2))                # cached world-frame marginals
        self._lm_cov_epoch = np.zeros(0, dtype=np.int64)  # the epoch each was computed in (-1: none)
        self._epoch = 0                                   # epochs solved
        self._add(gtsam.PriorFactorPose2(_X(0), gtsam.Pose2(*self._x), self._tight))
        self._insert(_X(0), gtsam.Pose2(*self._x))
        self._solved = False
        self._heading_fused = False                       # this step's compass prior added
        self.solve_time_s = 0.0                           # time spent inside iSAM2 updates

    # -- graph bookkeeping ----------------------------------------------------------------
    def _add(self, factor) -> None:
        self._new_factors.add(factor)
        self._graph.add(factor)

    def _insert(self, key, value) -> None:
        self._new_values.insert(key, value)
        self._initial.insert(key, value)

    # -- prediction ---------------------------------------------------------------------------
    def _pose_variable(self) -> int:
        """The key of x_k, the pose of the current step, created if it does not exist yet: the
        odometry since the newest pose variable x_a enters the graph as one between-factor
        x_a -> x_k (module docstring, "Odometry between poses")."""
        k = self._k
        if self._pending is not None:
            u, cov = self._pending
            a = self._anchor
            self._odometry[self._graph.size()] = (a, k, u, cov)
            self._add(gtsam.BetweenFactorPose2(_X(a), _X(k), u, gtsam.noiseModel.Gaussian.Covariance(cov)))
            self._insert(_X(k), gtsam.Pose2(*self._x))
            self._pending = None
            self._anchor = k
            self._n_poses += 1
        return _X(k)

    def predict(self, control: Control, dt: float) -> None:
        check_control(control, dt)
        cfg = self.config
        v, G, dt = float(control.speed_mps), float(control.steering_rad), float(dt)
        k = self._k
        if not self._heading_fused:
            self.compass(float(control.heading_rad))
        self._heading_fused = False
        D = cfg.wheelbase_m
        dth = v * dt * math.sin(G) / D
        u = gtsam.Pose2(v * dt * math.cos(G), v * dt * math.sin(G), dth)
        # J = du/d(v, G) in the tangent space of u: translation rows rotated by -u_theta
        Jw = np.array([[dt * math.cos(G), -v * dt * math.sin(G)],
                       [dt * math.sin(G), v * dt * math.cos(G)],
                       [dt * math.sin(G) / D, v * dt * math.cos(G) / D]])
        c, s = math.cos(dth), math.sin(dth)
        J = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ Jw
        cov = J @ self.Q @ J.T + cfg.motion_floor_sigma ** 2 * np.eye(3)
        if self._pending is None:
            self._pending = (u, cov)
        else:                      # compose: x_a^-1 x_k+1 = (x_a^-1 x_k) u, right perturbations
            u0, cov0 = self._pending
            A = u.inverse().AdjointMap()
            self._pending = (u0.compose(u), A @ cov0 @ A.T + cov)
        self._steps.append((u.x(), u.y(), u.theta()))
        # the causal prediction of the pose and its marginal (as a filter's predict)
        Gv, Gu = motion_jacobians(self._x[2], v, G, dt, D)
        self._P = Gv @ self._P @ Gv.T + Gu @ self.Q @ Gu.T
        self._x = motion(self._x, v, G, dt, D)
        self._k = k + 1
        self.stats.predictions += 1

    def compass(self, heading_rad: float) -> None:
        """This step's compass reading: a rotation prior on the pose x_k and the same scalar
        update of the causal marginal, once per step (before the step's detections when the
        feeding loop calls it; else at the next :meth:`predict`). NaN: no reading."""
        heading = float(heading_rad)
        if self._heading_fused or not math.isfinite(heading):
            return
        self._add(gtsam.PoseRotationPrior2D(self._pose_variable(), gtsam.Rot2(heading), self._compass_noise))
        self._fuse_heading(heading)
        self._heading_fused = True

    def _fuse_heading(self, heading: float) -> None:
        """Scalar compass update of the 3x3 pose marginal (as EKF+compass does on its pose)."""
        S = self._P[2, 2] + self.config.sigma_theta_rad ** 2
        K = self._P[:, 2] / S
        self._x = self._x + K * wrap_angle(heading - self._x[2])
        self._x[2] = wrap_angle(self._x[2])
        self._P = self._P - np.outer(K, self._P[2, :])
        self._P, repaired = _psd(0.5 * (self._P + self._P.T))   # cancellation when sigma_theta << P_thth
        self.stats.covariance_repairs += repaired

    # -- update ---------------------------------------------------------------------------------
    def update(self, detections: Detections) -> None:
        r, b, ids = begin_update(self, detections)
        near = r < MIN_RANGE_M
        if near.any():
            keep = ~near
            r, b, ids = r[keep], b[keep], ids[keep]
            self.stats.detections_dropped += int(near.sum())
            self.stats.near_detections_dropped += int(near.sum())
        k = self._k
        n0 = len(self._ids)
        epoch: list = []            # this epoch's landmark factors and the values they add
        epoch_values: list = []
        key = self._pose_variable()  # the epoch's pose, read back after the solve
        if r.shape[0]:
            dec, new_ids = self._associate(r, b, ids)
            if self._has_offset:
                key = _S(k)
                if not self._initial.exists(key):     # a second epoch at step k reuses s_k
                    o = gtsam.Pose2(self.offset[0], self.offset[1], 0.0)
                    epoch.append(gtsam.BetweenFactorPose2(_X(k), key, o, self._arm))
                    epoch_values.append((key, gtsam.Pose2(*self._x).compose(o)))
            for rr, bb, d, nid in zip(r.tolist(), b.tolist(), dec.tolist(), new_ids.tolist()):
                if d == DROP:
                    continue
                if d == NEW:
                    d = len(self._ids)
                    self._ids.append(int(nid))
                    if nid >= 0 and self.config.known_association:
                        self._index_of[int(nid)] = d
                    l, _, _ = initialise_landmark(self._x, rr, bb, self.offset)
                    epoch_values.append((_L(d), gtsam.Point2(*l)))
                    self._lm = np.vstack([self._lm, l])
                    self.stats.landmarks_added += 1
                epoch.append(gtsam.BearingRangeFactor2D(key, _L(d), gtsam.Rot2(bb), rr, self._br_noise))
                self.stats.detections_used += 1
            self.stats.associations_rejected += int((dec == DROP).sum())
        self._solve(epoch, epoch_values, n0)

    def _associate(self, r, b, ids):
        """Decisions (map index, NEW or DROP) and the id each NEW landmark gets."""
        cfg = self.config
        m = r.shape[0]
        dec = np.full(m, NEW, dtype=np.int64)
        known = (ids >= 0) if cfg.known_association else np.zeros(m, dtype=bool)
        for i in np.flatnonzero(known):
            dec[i] = self._index_of.get(int(ids[i]), NEW)
        unknown = ~known
        if unknown.any() and self._lm.shape[0]:
            cand = self._candidates()
            if cand.size:
                dec_u = self._nearest(r[unknown], b[unknown], cand)
                dec[unknown] = dec_u
        new_ids = np.full(m, -1, dtype=np.int64)
        if cfg.known_association:
            new_ids[known] = ids[known]   # a repeated id never gets here (clean_detections)
        else:
            q = np.flatnonzero(dec == NEW)
            new_ids[q] = len(self._ids) + np.arange(q.shape[0])
        return dec, new_ids

    def _candidates(self) -> np.ndarray:
        c, s = math.cos(self._x[2]), math.sin(self._x[2])
        sx = self._x[0] + c * self.offset[0] - s * self.offset[1]
        sy = self._x[1] + s * self.offset[0] + c * self.offset[1]
        d = np.hypot(self._lm[:, 0] - sx, self._lm[:, 1] - sy)
        return np.flatnonzero((d <= self.config.candidate_range_m) & (d >= MIN_RANGE_M))

    def _nearest(self, r, b, cand):
        """Gated nearest neighbour against the candidates (module docstring, "Association").
        Each candidate's NIS is first computed with its last marginal (an upper bound of the
        current one); only a candidate that some detection could then still match or that
        could keep it from being new (NIS <= ``gate_augment``) gets this epoch's marginal, and
        its NIS again: the others cannot take part in a decision with the exact marginal either."""
        lm = self._lm[cand]
        zhat, Hv, Hf = observe_jacobians(self._x, lm, self.offset)
        HPH = Hv @ self._P @ np.swapaxes(Hv, 1, 2) + self.R
        nu = np.empty((r.shape[0], cand.shape[0], 2))
        nu[..., 0] = r[:, None] - zhat[None, :, 0]
        nu[..., 1] = wrap_angle(b[:, None] - zhat[None, :, 1])

        def nis_of(Pl):
            S = HPH + Hf @ Pl @ np.swapaxes(Hf, 1, 2)
            return nis_and_logdet(nu, np.broadcast_to(S[None], nu.shape + (2,)))

        Pl = np.stack([self._landmark_cov(int(j), fresh=False) for j in cand])
        nis, logdet = nis_of(Pl)
        stale = np.flatnonzero((nis.min(axis=0) <= self.config.gate_augment)
                               & (self._lm_cov_epoch[cand] != self._epoch))
        if stale.size:
            for i in stale.tolist():
                Pl[i] = self._landmark_cov(int(cand[i]), fresh=True)
            nis, logdet = nis_of(Pl)
        local = associate_nearest(nis, logdet, self.config.gate_reject, self.config.gate_augment)
        return np.where(local >= 0, cand[np.maximum(local, 0)], local)

    def _landmark_cov(self, j: int, fresh: bool = True) -> np.ndarray:
        """Landmark j's world-frame marginal covariance: this epoch's (computed by iSAM2 unless
        already computed in this epoch), or with ``fresh=False`` the last one computed (the
        current one the first time)."""
        n = self._lm.shape[0]
        if self._lm_cov.shape[0] < n:
            k = n - self._lm_cov.shape[0]
            self._lm_cov = np.concatenate([self._lm_cov, np.full((k, 2, 2), np.nan)])
            self._lm_cov_epoch = np.concatenate([self._lm_cov_epoch, np.full(k, -1, dtype=np.int64)])
        if self._lm_cov_epoch[j] < 0 or (fresh and self._lm_cov_epoch[j] != self._epoch):
            if self._isam.valueExists(_L(j)):
                self._lm_cov[j] = self._isam.marginalCovariance(_L(j))
                self._lm_cov_epoch[j] = self._epoch
            else:       # created in this epoch: its initialisation covariance is not needed
                self._lm_cov[j] = np.eye(2) * 1e6
        return self._lm_cov[j]

    def _solve(self, epoch: list, epoch_values: list, n0: int) -> None:
        """The guarded update (module docstring): iSAM2 with the factors since the last epoch;
        if it raises or returns a non-finite estimate, :meth:`_repair`."""
        t0 = time.perf_counter()
        for f in epoch:
            self._new_factors.add(f)
        for key, value in epoch_values:
            self._new_values.insert(key, value)
        try:
            self._isam.update(self._new_factors, self._new_values)
            for _ in range(self.config.iterations_per_epoch - 1):
                self._isam.update()
            state = self._read(self._isam, len(self._ids))
        except (RuntimeError, _Unusable):
            state = self._repair(epoch, epoch_values, n0)
            rebuilt = True
        else:
            self._commit(epoch, epoch_values)
            rebuilt = False
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._x, self._P, self._lm = state
        if rebuilt:               # landmarks may have been dropped and their indices reused
            self._lm_cov_epoch[:] = -1
        self._epoch += 1
        self._solved = True
        self.solve_time_s += time.perf_counter() - t0

    def _commit(self, epoch: list, epoch_values: list) -> None:
        for f in epoch:
            self._graph.add(f)
        for key, value in epoch_values:
            self._initial.insert(key, value)

    def _read(self, isam, n: int):
        """(pose, world-frame pose marginal, landmark means) of the current step from ``isam``;
        _Unusable when any is not finite."""
        p = isam.calculateEstimatePose2(_X(self._k))
        x = np.array([p.x(), p.y(), p.theta()])
        P = isam.marginalCovariance(_X(self._k))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise _Unusable
        P, repaired = _psd(_to_world(P, x[2]))
        self.stats.covariance_repairs += repaired
        if n:
            point = isam.calculateEstimatePoint2
            lm = np.array([point(_L(j)) for j in range(n)], dtype=float).reshape(n, 2)
            if not np.all(np.isfinite(lm)):
                raise _Unusable
        else:
            lm = np.zeros((0, 2))
        return x, P, lm

    def _repair(self, epoch: list, epoch_values: list, n0: int):
        """iSAM2 failed on this epoch. Rebuild it from the whole graph, linearised afresh at the
        last finite estimate (the initial guess where there is none), with every odometry
        covariance conditioned to at most MAX_ODOMETRY_COND (counted in ``factors_floored``);
        if that fails too, rebuild again without this epoch's landmark factors and the
        landmarks they created (counted in ``epoch_factors_skipped``)."""
        self.stats.solver_retries += 1
        start = self._last_estimate()
        self._floor_odometry()
        for with_epoch in (True, False):
            isam = gtsam.ISAM2(self._params)
            graph = gtsam.NonlinearFactorGraph(self._graph)
            values = gtsam.Values(start)
            if with_epoch:
                for f in epoch:
                    graph.add(f)
                for key, value in epoch_values:
                    values.insert(key, value)
            n = len(self._ids) if with_epoch else n0
            try:
                isam.update(graph, values)
                for _ in range(self.config.iterations_per_epoch - 1):
                    isam.update()
                state = self._read(isam, n)
            except (RuntimeError, _Unusable):
                continue
            if with_epoch:
                self._commit(epoch, epoch_values)
            else:
                self._drop_epoch_landmarks(n0)
                n_br = sum(isinstance(f, gtsam.BearingRangeFactor2D) for f in epoch)
                self.stats.detections_used -= n_br
                self.stats.epoch_factors_skipped += n_br
            self._isam = isam
            return state
        raise SmootherFailure(f"iSAM2 failed at step {self._k} even without the epoch's landmark factors")

    def _last_estimate(self) -> gtsam.Values:
        """A value for every committed key: iSAM2's estimate where it is finite, else the initial
        guess."""
        try:
            est = self._isam.calculateEstimate() if self._solved else gtsam.Values()
        except RuntimeError:
            est = gtsam.Values()
        out = gtsam.Values()
        for key in self._initial.keys():
            is_point = gtsam.Symbol(key).chr() == ord("l")
            value = None
            if est.exists(key):
                value = est.atPoint2(key) if is_point else est.atPose2(key)
                vec = value if is_point else np.array([value.x(), value.y(), value.theta()])
                if not np.all(np.isfinite(vec)):
                    value = None
            if value is None:
                value = self._initial.atPoint2(key) if is_point else self._initial.atPose2(key)
            out.insert(key, value)
        return out

    def _floor_odometry(self) -> None:
        """Replace (in the graph) each odometry factor whose covariance is conditioned worse than
        MAX_ODOMETRY_COND by one with (largest eigenvalue / MAX_ODOMETRY_COND) added on its
        diagonal."""
        for index, (a, b, u, cov) in self._odometry.items():
            w = np.linalg.eigvalsh(cov)
            if w[-1] <= MAX_ODOMETRY_COND * w[0]:
                continue
            cov = cov + (w[-1] / MAX_ODOMETRY_COND) * np.eye(3)
            self._odometry[index] = (a, b, u, cov)
            self._graph.replace(index, gtsam.BetweenFactorPose2(
                _X(a), _X(b), u, gtsam.noiseModel.Gaussian.Covariance(cov)))
            self.stats.factors_floored += 1

    def _drop_epoch_landmarks(self, n0: int) -> None:
        """Forget the landmarks created in an epoch whose landmark factors were skipped."""
        n_new = len(self._ids) - n0
        for nid in self._ids[n0:]:
            if self._index_of.get(nid) is not None and self._index_of[nid] >= n0:
                del self._index_of[nid]
        del self._ids[n0:]
        self._lm = self._lm[:n0]
        self.stats.landmarks_added -= n_new

    # -- the smoothed optimum --------------------------------------------------------------------
    def batch_solve(self, max_iterations: int = 100):
        """Levenberg-Marquardt on the whole graph (every factor so far), from iSAM2's estimate
        (pending factors included). Returns (poses (k+1, 3) of x_0..x_k, landmark ids (n,),
        landmark means (n, 2)). A step without a pose variable (module docstring, "Odometry
        between poses") gets the optimum of the variable before it composed with its odometry."""
        self._pose_variable()
        values = gtsam.Values(self._isam.calculateEstimate()) if self._solved else gtsam.Values()
        for key in self._initial.keys():
            if not values.exists(key):
                values.insert(key, self._initial.atPose2(key) if gtsam.Symbol(key).chr() != ord("l")
                              else self._initial.atPoint2(key))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(int(max_iterations))
        params.setRelativeErrorTol(1e-10)
        params.setAbsoluteErrorTol(1e-10)
        res = gtsam.LevenbergMarquardtOptimizer(self._graph, values, params).optimize()
        poses = np.empty((self._k + 1, 3))
        q = res.atPose2(_X(0))
        for i in range(self._k + 1):
            if i and res.exists(_X(i)):
                q = res.atPose2(_X(i))
            elif i:
                q = q.compose(gtsam.Pose2(*self._steps[i - 1]))
            poses[i] = q.x(), q.y(), q.theta()
        n = len(self._ids)
        lm = np.array([res.atPoint2(_L(j)) for j in range(n)], dtype=float).reshape(n, 2)
        return poses, np.asarray(self._ids, dtype=np.int64), lm

    # -- views ------------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        return self._x.copy()

    @property
    def pose_cov(self) -> np.ndarray:
        return self._P.copy()

    @property
    def landmark_ids(self) -> np.ndarray:
        return np.asarray(self._ids, dtype=np.int64)

    @property
    def landmark_means(self) -> np.ndarray:
        return self._lm.copy()

    @property
    def landmark_covs(self) -> np.ndarray:
        n = self._lm.shape[0]
        return (np.stack([self._landmark_cov(j) for j in range(n)]) if n else np.zeros((0, 2, 2))).copy()

    @property
    def state_size(self) -> int:
        """3 per pose variable (module docstring, "Odometry between poses") + 2 per landmark."""
        return 3 * (self._n_poses + (self._pending is not None)) + 2 * len(self._ids)
