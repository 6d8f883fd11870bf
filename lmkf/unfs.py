"""Unscented FastSLAM (Kim, Sakthivel and Chung), vectorised over particles.

References
----------
C. Kim, R. Sakthivel, W. K. Chung, "Unscented FastSLAM: a robust and efficient solution to the
SLAM problem", IEEE Trans. Robotics 24(4):808-820, 2008 (and ICRA 2007); their public MATLAB
code, OpenSLAM ``ufastslam`` (``uslam.m``, ``predictACFRu.m``, ``sample_proposaluf.m``,
``feature_updateu.m``, ``resample_particles.m``, ``setconfigfile.m``).

What is implemented (per particle i, all particles at once as stacked arrays)
----------------------------------------------------------------------------
Each particle carries a Gaussian over the vehicle pose (x_v, P_v), a log-weight and a map of
independent 2-D Gaussian landmarks (x_f, P_f). The scaled unscented transform (SUT) with
``lambda = alpha^2 (n + kappa) - n`` and weights

    W_m^0 = lambda / (n + lambda),  W_c^0 = W_m^0 + 1 - alpha^2 + beta,
    W_m^k = W_c^k = 1 / (2 (n + lambda)),  k = 1..2n,

sigma points x, x +- columns of chol((n + lambda) P + eps I) (the code adds ``eps I``), is used
in four places, as in the code:

1. **Vehicle prediction** (``predictACFRu.m``), every control step: SUT of the augmented state
   [x_v; v; G] ~ N([x_v; v_meas; G_meas], blkdiag(P_v, Q)), n = 5, through eq. (1)
   (:func:`lmkf.vehicle.motion`, evaluated inline as increments on x_v); x_v, P_v <- mean and
   covariance of the transformed points.
   P_v accumulates the motion uncertainty between observation epochs.
2. **Proposal** (``sample_proposaluf.m``), for each detection associated with landmark j:
   SUT of [x_v; x_f,j] ~ N(., blkdiag(P_v, P_f,j)), n = 5, through the observation model
   (:func:`lmkf.vehicle.observe`); S = sum W_c (z_k - z_hat)(z_k - z_hat)^T + R,
   U = sum W_c (x_v,k - x_v)(z_k - z_hat)^T, K = U S^-1, x_v += K nu, P_v -= K U^T.
   The particle's log-weight gains log N(nu; 0, S) (the innovation likelihood). Then the pose is
   **sampled** from the refined proposal, x_v ~ N(x_v, P_v), and P_v <- eps I.
3. **Landmark update** (``feature_updateu.m``), with the sampled pose held exact: SUT of
   [x_f,j; w], w ~ N(0, R), n = 4, through z = h(x_v, x_f) + w; S_t = sum W_c dz dz^T (the
   noise is in the sigma points), Sigma = sum W_c (x_f,k - x_f)(dz)^T, K = Sigma S_t^-1,
   x_f += K nu, P_f -= K S_t K^T.
4. **New landmarks**: SUT of the detection z ~ N([r, b], R), n = 2, through the inverse
   observation (:func:`lmkf.landmarks.landmark_position`) from the particle's sampled pose.

After the landmark updates the weights are normalised (log-sum-exp) and the particles are
resampled (stratified by default) when N_eff = 1 / sum w^2 < ``resample_threshold`` * N;
resampled particles get equal weights. New landmarks are added after resampling, as in
``uslam.m``; a particle that had no associated detection samples its pose first.

Defaults are the code's (``setconfigfile.m``): alpha = 0.9, beta = 2, kappa = 0 for every SUT;
for the two SUTs that leave the observation noise out of the sigma points (prediction and
proposal) the code adds dim(R) = 2 to lambda ("to obtain an equivalent effect with full
augmentation"); ``lambda_shift_code=True`` does the same. That equals filterpy's
``MerweScaledSigmaPoints(5, alpha, beta, kappa + 2 / alpha^2)``, which the tests check.

Where this deviates from the public code (deliberately; each is a documented choice)
----------------------------------------------------------------------------------
* Motion and observation models are this project's shared eq. (1) front-axle model and
  range-bearing model with lever arm (``lmkf.vehicle``), not the code's ACFR Victoria Park model.
* Proposal (``proposal``): the code stacks the sigma deviations of all features of an epoch
  into one batch update using the *same* sigma columns for the landmark parts of different
  features, which correlates the innovations of distinct, independent landmarks (its own
  comment marks the line "ISSUE"). By default (``"sequential"``) the proposal is refined one
  associated landmark at a time, each with sigma points of [pose; that landmark] (the paper's
  per-landmark recursion), and the product of the per-landmark likelihoods is the particle's
  weight factor. ``proposal="batch"`` is the code's form (:meth:`_proposals_batch`). Measured
  on the closed-loop route (kinematic log, 139 landmarks, 674 epochs, Table 1 noise, known
  association, 10 paired seeds; ``python -m experiments.bench.unfs_proposal --runs 10 --log
  kinematic``): position RMSE 3.25 +- 0.58 m sequential, 3.84 +- 0.56 m batch, paired ratio
  batch / sequential 1.32 (95 % CI 0.99-1.64), batch lower in 3 of 10 runs; on the MuJoCo log
  of the same route (``--log mujoco``, 675 epochs): 2.69 +- 0.30 m sequential, 3.66 +- 0.56 m
  batch, ratio 1.49 (95 % CI 0.98-2.01), batch lower in 3 of 10. Not significant at 10 seeds;
  if anything the batch form (with its cross-terms) is worse, so the default stays sequential.
* Weight: the exact Gaussian density log N(nu; 0, S) = -(nu^T S^-1 nu + log det S)/2 - log 2 pi
  (the code's normaliser sqrt(2 pi det S) differs by a constant factor that only matters when
  particles associate different numbers of detections).
* Bearing wrapping: the code's sign-unification of sigma-point bearings is replaced by taking
  every sigma point's bearing relative to the central one, wrapped; equal for spreads < pi.
* New landmarks: Kim's ``add_feature.m`` (public in ``OpenSLAM-org/openslam_ufastslam``)
  initialises linearly, as Bailey's EKF-SLAM does: x_f = x_v + r [cos, sin](theta + b),
  P_f = G_z R G_z^T with G_z = [[c, -r s], [s, r c]]. Ours uses the SUT of the inverse
  observation (item 4: ``setconfigfile.m`` sets SUT parameters for "feature initialization",
  n = 2), which keeps the mean and covariance of the bent range-bearing uncertainty to
  second order where the code linearises; the two agree as sigma_phi -> 0.
* Data association uses the project's one association path (:mod:`lmkf.association`): known
  ids through ``associate_known``; otherwise, per particle, gated nearest neighbour on the NIS
  of the linearised innovation (``nis_and_logdet`` + ``associate_nearest``). The code
  (``data_associateNN.m``) gates with S_f = H_f P_f H_f^T + R only;
  ``association_pose_cov=True`` (default) adds H_v P_v H_v^T, the pose uncertainty accumulated
  since the last epoch (``False`` reproduces the code's S_f).
* Resampling: filterpy's ``stratified_resample`` / ``systematic_resample`` draw from NumPy's
  global random state, which would break per-estimator seeding; :func:`resample_indices` draws
  the positions from the estimator's own Generator and maps them to indices exactly as filterpy
  does (tested against filterpy). The threshold test is strict (N_eff < 0.5 N; the code uses <=).

Interface views
---------------
``pose`` is the weighted mean over particles (circular mean of theta) and ``pose_cov`` the
covariance of the weighted mixture of the particles' pose Gaussians,
sum_i w_i (P_v,i + d_i d_i^T), d_i = x_v,i - mean (theta wrapped). Between an update and the next
prediction the components are the refined proposals N(x_v,i, P_v,i) the particles were just
drawn from (Rao-Blackwellised; re-indexed through resampling), because the 5 samples themselves,
often duplicated by resampling and with P_v = eps I, would give a near-singular covariance.
After a prediction they are the propagated particles. The map (``landmark_ids/means/covs``)
is the **highest-weight particle's** map; ``state_size`` is 3 + 2 n of that particle.

Cost (issue 11 sec. 3)
----------------------
The particles are stacked arrays, so each step is a fixed number of numpy calls on N x 11 sigma
points; at N = 5 the per-call overhead (0.5-1.5 us a call), not the arithmetic, is the cost. The
sigma points are kept relative to x_v in component-major scratch arrays and observed inline, 2x2
innovation covariances are inverted in closed form (LAPACK when one is not positive definite, as
before), bearings are wrapped only when a spread reaches pi: the same numbers to round-off as
the straightforward form (tests/lmkf/test_unfs_equals_previous.py: <= 1e-9 against the previous
implementation, 1.8e-11 over the MuJoCo closed-loop log). One replay of that log (13,492 steps,
675 epochs, 4.3 detections each; ``lmkf-gym bench filters --profile``, docs/benchmarks.md): the
prediction about 45 % (one batched 3x3 Cholesky factorisation and ~22 vectorised operations per
step, ~30 us), the update about 40 % (the sequential proposal, ~35 calls per detection, about
half of it; the landmark update, association, sampling, resampling), the recorded estimate
(:meth:`estimate_row`) about 8 %; the 18,307 Cholesky factorisations (numpy's wrapper around
LAPACK, ~5 us each) are 15-20 % of the whole. Inherent at this level: a 5-D SUT per particle at
every control step (EKF predicts in O(1) Python floats) and a sequential loop over each epoch's
detections (the per-landmark recursion); hence about 4.3x EKF's replay time, not <= 3x.

Known limits (of the algorithm with 5 particles, measured, not bugs): the particle set
collapses at resampling, so ``pose_cov`` is much smaller than the actual error over long runs
(mean NEES >> 2; with 300 particles on a short log it comes back to 1.4-5.6), and with unknown
association a drifted particle can map a revisited landmark twice at a loop closure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.association import DROP, NEW, associate_known, associate_nearest, nis_and_logdet
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator, EstimatorStats
from lmkf_gym.lmkf.landmarks import landmark_position
from lmkf_gym.lmkf.validation import begin_update, check_control, check_step_length, real_number
from lmkf_gym.lmkf.vehicle import observe, observe_jacobians

EPS = np.finfo(float).eps
RESAMPLING = ("stratified", "systematic")
PROPOSALS = ("sequential", "batch")
_LOG_2PI = math.log(2.0 * math.pi)
_EPS_EYE = {n: EPS * np.eye(n) for n in (2, 3, 4, 5)}
_MAX = np.maximum.reduce
_MIN = np.minimum.reduce
#: relative floor of the smallest eigenvalue of every particle covariance (UnscentedFastSLAM._keep_psd)
PSD_FLOOR = 1e-12


@dataclass(frozen=True)
class UnFSConfig(FilterConfig):
    """Unscented FastSLAM settings (on top of :class:`lmkf.config.FilterConfig`).

    Attributes
    ----------
    n_particles : number of particles N (5, as the LMKF paper runs UnFS).
    alpha, beta, kappa : scaled-unscented-transform parameters of every SUT (the code's 0.9, 2, 0).
    lambda_shift_code : add dim(R) = 2 to lambda of the prediction and proposal SUTs, as
        ``setconfigfile.m`` does.
    resampling : "stratified" (the code's) or "systematic".
    resample_threshold : resample when N_eff < resample_threshold * N (the code's 0.5).
    association_pose_cov : include the pose covariance in the association NIS (see module doc).
    proposal : "sequential" (one associated landmark at a time, default) or "batch" (Kim's
        code: all landmarks of the epoch in one update; see the module docstring).
    seed : seed of the estimator's own random generator (pose sampling and resampling).
    """

    n_particles: int = 5
    alpha: float = 0.9
    beta: float = 2.0
    kappa: float = 0.0
    lambda_shift_code: bool = True
    resampling: str = "stratified"
    resample_threshold: float = 0.5
    association_pose_cov: bool = True
    proposal: str = "sequential"
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        cls = type(self).__name__
        if isinstance(self.n_particles, bool) or not isinstance(self.n_particles, (int, np.integer)) \
                or self.n_particles < 1:
            raise ValueError(f"{cls}.n_particles must be an integer >= 1, got {self.n_particles!r}")
        for name in ("alpha", "beta", "kappa", "resample_threshold"):
            object.__setattr__(self, name, real_number(cls, name, getattr(self, name)))
        if not 0 < self.alpha <= 1:
            raise ValueError(f"{cls}.alpha must be in (0, 1], got {self.alpha!r}")
        if not 0 <= self.resample_threshold <= 1:
            raise ValueError(f"{cls}.resample_threshold must be in [0, 1], got {self.resample_threshold!r}")
        if self.proposal not in PROPOSALS:
            raise ValueError(f"{cls}.proposal must be one of {list(PROPOSALS)}, got {self.proposal!r}")
        if self.resampling not in RESAMPLING:
            raise ValueError(f"{cls}.resampling must be one of {list(RESAMPLING)}, got {self.resampling!r}")
        for name in ("lambda_shift_code", "association_pose_cov"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{cls}.{name} must be True or False, got {getattr(self, name)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"{cls}.seed must be an integer >= 0, got {self.seed!r}")
        # The smallest SUT (n = 2) must have n + lambda = alpha^2 (2 + kappa) > 0.
        if self.alpha ** 2 * (2 + self.kappa) <= 0:
            raise ValueError(f"{cls}.kappa must be > -2, got {self.kappa!r}")


@dataclass
class UnFSStats(EstimatorStats):
    """:class:`EstimatorStats` plus the particle-weight resets (all weights underflowed)."""

    weight_resets: int = 0


def sut_weights(n, alpha, beta, kappa, lambda_shift=0.0):
    """Scaled-UT weights (Wm, Wc) and the spread c = n + lambda.

    lambda = alpha^2 (n + kappa) - n + lambda_shift (the code's ``lambda += dimR``).
    """
    lam = alpha ** 2 * (n + kappa) - n + lambda_shift
    c = n + lam
    wm = np.full(2 * n + 1, 1.0 / (2.0 * c))
    wm[0] = lam / c
    wc = wm.copy()
    wc[0] += 1.0 - alpha ** 2 + beta
    return wm, wc, c


def resample_indices(weights, positions):
    """Indices of the resampled particles for given positions in [0, 1).

    The mapping of filterpy's ``stratified_resample`` / ``systematic_resample``: index i is
    the first j with positions[i] < cumsum(weights)[j].
    """
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # guard against round-off
    return np.searchsorted(cumulative, positions, side="right")


def _wrapped(a):
    """``wrap_angle(a)``, skipped when every entry is already inside (-pi, pi) (the common case:
    spreads of sigma points and particles); equal to within the rounding of wrap_angle."""
    if _MAX(np.abs(a), axis=None) < np.pi:
        return a
    return wrap_angle(a)


def _sym(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


class UnscentedFastSLAM(Estimator):
    """Unscented FastSLAM (Kim et al. 2008) with N particles held in stacked arrays.

    State (``i`` = particle): ``xv`` (N, 3), ``Pv`` (N, 3, 3), ``logw`` (N,), landmark means
    ``lm`` (N, cap, 2) and covariances ``lP`` (N, cap, 2, 2) with ``nlm`` (N,) landmarks each
    (capacity grown geometrically), ``slot_id`` (N, cap) the true id of each landmark (-1 when
    made from a detection without id). Known ids map to per-particle slots through
    ``known_slots`` (K, N), indexed by :func:`lmkf.association.associate_known`.
    """

    name = "unfs"
    label = "UnFS"
    config_class = UnFSConfig
    uses_rng = True  # particle draws: UnFSConfig.seed
    map_fixed_in_predict = True  # resampling happens in update
    has_estimate_row = True

    def __init__(self, config: UnFSConfig | None = None):
        super().__init__()
        self.config = config = config or UnFSConfig()
        self.stats = UnFSStats()
        N = int(config.n_particles)
        self.rng = np.random.default_rng(int(config.seed))
        self.Q = np.diag([config.sigma_v_mps ** 2, config.sigma_G_rad ** 2])
        self.R = np.diag([config.sigma_r_m ** 2, config.sigma_phi_rad ** 2])
        self.offset = tuple(config.sensor_offset_m)
        shift = 2.0 if config.lambda_shift_code else 0.0
        a, b, k = config.alpha, config.beta, config.kappa
        self._w_pred = sut_weights(5, a, b, k, shift)     # [pose; v, G]
        self._w_prop = sut_weights(5, a, b, k, shift)     # [pose; landmark]
        self._w_feat = sut_weights(4, a, b, k)            # [landmark; range, bearing noise]
        self._w_init = sut_weights(2, a, b, k)            # [range, bearing]
        self.xv = np.tile(np.asarray(config.initial_pose, dtype=float), (N, 1))
        self.Pv = np.tile(EPS * np.eye(3), (N, 1, 1))     # the code's initial eps * I
        self.logw = np.full(N, -math.log(N))
        cap = 16
        self.lm = np.zeros((N, cap, 2))
        self.lP = np.tile(np.eye(2), (N, cap, 1, 1))
        self.nlm = np.zeros(N, dtype=np.int64)
        self.slot_id = np.full((N, cap), -1, dtype=np.int64)
        self.known_index: dict[int, int] = {}
        self.known_slots = np.zeros((0, N), dtype=np.int64)
        self.last_resampled = False
        self._post = None          # refined proposals of the last update (until the next predict)
        self._moments = None       # cached pose moments
        self._wcache = None        # (logw array, weights, sqrt weights), valid while logw is that array
        self._wlist = None         # (logw array, weights as a list), the same for estimate_row
        c = self._w_pred[2]
        sv = math.sqrt(c * self.Q[0, 0] + EPS)             # chol of the diagonal Q block (+ eps I)
        sg = math.sqrt(c * self.Q[1, 1] + EPS)
        wc = self._w_pred[1]
        self._swc_pred = np.sqrt(wc) if np.all(wc >= 0) else None
        self._sv_sg = (sv, sg)
        self._vdt = np.empty(11)                            # scratch of predict
        self._Gk = np.empty(11)
        self._inc = np.zeros(11)
        self._Sp = np.zeros((3, N, 11))                     # sigma deviations (pose points only)
        self._Dp = np.empty((3, N, 11))
        self._Sq = np.zeros((3, N, 11))                     # the same in the proposal
        wc = self._w_prop[1]
        self._swc_prop = np.sqrt(wc) if np.all(wc >= 0) else None
        wc, c = self._w_feat[1:]
        self._swc_feat = np.sqrt(wc) if np.all(wc >= 0) else None
        W = np.zeros((2, 1, 9))                             # noise columns of the landmark update
        W[0, 0, 3] = math.sqrt(c * self.R[0, 0] + EPS)
        W[1, 0, 4] = math.sqrt(c * self.R[1, 1] + EPS)
        W[:, :, 7:9] = -W[:, :, 3:5]
        self._W_feat = W
        self._adj_sign = np.array([[1.0, -1.0], [-1.0, 1.0]])  # adj(S) = sign * S[::-1, ::-1] (S symmetric)

    # ------------------------------------------------------------------ helpers
    @property
    def n_particles(self) -> int:
        return int(self.xv.shape[0])

    @property
    def weights(self) -> np.ndarray:
        """Normalised particle weights (fresh array)."""
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def _repair(self, P):
        """Symmetrise and clip eigenvalues of matrices that are not positive definite."""
        P = _sym(P)
        w, V = np.linalg.eigh(P)
        scale = np.maximum(np.abs(w).max(axis=-1, keepdims=True), 1.0)
        floor = 1e-12 * scale
        bad = (w < floor).any(axis=-1)
        if bad.any():
            self.stats.covariance_repairs += int(bad.sum())
            w = np.maximum(w, floor)
            fixed = (V * w[..., None, :]) @ np.swapaxes(V, -1, -2)
            P = np.where(bad[..., None, None], _sym(fixed), P)
        return P

    def _keep_psd(self, P):
        """Batch of small covariances made PSD within ``PSD_FLOOR`` of each one's own scale
        (eigenvalues clipped at PSD_FLOOR times the largest); the repaired ones are counted.

        The standard-form updates P - K S K^T (proposal, landmark update) lose positivity to
        round-off when S is ill-conditioned (e.g. sigma_r = 10 m with sigma_phi = 1e-6 rad)."""
        P = _sym(P)
        if P.shape[-1] == 2:                      # closed form, cheaper than LAPACK for 2x2
            half = 0.5 * (P[..., 0, 0] + P[..., 1, 1])
            rad = np.hypot(0.5 * (P[..., 0, 0] - P[..., 1, 1]), P[..., 0, 1])
            low, top = half - rad, np.abs(half) + rad
        else:
            w = np.linalg.eigvalsh(P)
            low, top = w[..., 0], np.abs(w).max(axis=-1)
        bad = low < PSD_FLOOR * top
        if not bad.any():
            return P
        self.stats.covariance_repairs += int(bad.sum())
        wb, V = np.linalg.eigh(P[bad])
        wb = np.maximum(wb, PSD_FLOOR * top[bad][..., None])
        P[bad] = _sym((V * wb[..., None, :]) @ np.swapaxes(V, -1, -2))
        return P

    def _chol(self, c, P):
        """Lower Cholesky factor of c P + eps I (the code's sigma spread); repairs P if needed.

        Returns (L, P) with P possibly repaired.
        """
        eye = _EPS_EYE[P.shape[-1]]
        try:
            return np.linalg.cholesky(c * P + eye), P
        except np.linalg.LinAlgError:
            P = self._repair(P)
            return np.linalg.cholesky(c * P + eye), P

    def _grow(self, needed: int) -> None:
        cap = self.lm.shape[1]
        if needed <= cap:
            return
        new = max(needed, 2 * cap)
        N = self.n_particles
        lm = np.zeros((N, new, 2))
        lP = np.tile(np.eye(2), (N, new, 1, 1))
        sid = np.full((N, new), -1, dtype=np.int64)
        lm[:, :cap] = self.lm
        lP[:, :cap] = self.lP
        sid[:, :cap] = self.slot_id
        self.lm, self.lP, self.slot_id = lm, lP, sid

    def _sample_pose(self, mask) -> None:
        """x_v ~ N(x_v, P_v) for the particles in ``mask``; then P_v <- eps I (the code's)."""
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return
        if idx.size == mask.size:
            idx = slice(None)                               # every particle: no fancy indexing
        L, _ = self._chol(1.0, self.Pv[idx])
        xs = self.xv[idx] + (L @ self.rng.standard_normal((L.shape[0], 3, 1)))[:, :, 0]
        th = xs[:, 2]
        th += np.pi                                         # wrap_angle, inline
        np.mod(th, 2.0 * np.pi, out=th)
        th -= np.pi
        self.xv[idx] = xs
        self.Pv[idx] = _EPS_EYE[3]

    # ------------------------------------------------------------------ prediction
    def predict(self, control: Control, dt: float) -> None:
        """SUT of [x_v; v; G] through eq. (1) for every particle (``predictACFRu.m``).

        Sigma points (order 0, +1..+5, -1..-5): x_v + s_k, the pose columns s_k = +- the columns
        of chol(c P_v + eps I); since P_aug = blkdiag(P_v, Q) and Q is diagonal, the noise columns
        only shift v or G by +-sqrt(c q + eps) (s_k = 0). Eq. (1) as increments on x_v:

            D_k = s_k + [v_k dt cos(theta + s_k,theta + G_k), v_k dt sin(.), h_k - h_0],
            h_k = v_k dt sin(G_k) / D,   m = sum_k Wm_k D_k,
            x_v <- x_v + m + [0, 0, h_0],   P_v <- sum_k Wc_k (D_k - m)(D_k - m)^T,

        the mean and covariance of the transformed points with headings relative to the centre
        point's (wrapped when a spread reaches pi), computed for all particles at once.
        """
        check_control(control, dt)
        check_step_length(control.speed_mps, dt)
        wm, wc, c = self._w_pred
        L, self.Pv = self._chol(c, self.Pv)                 # (N, 3, 3)
        # Sigma points relative to x_v, component-major: S[i, n, k] is component i of point k of
        # particle n minus x_v; zero but for the +-columns of L. The motion is evaluated as
        # increments D on S (x_v added to the mean only), headings relative to the centre point's.
        S, D = self._Sp, self._Dp
        Lt = L.transpose(1, 0, 2)                           # Lt[i, n, k] = L[n, i, k]
        S[:, :, 1:4] = Lt
        np.negative(Lt, out=S[:, :, 6:9])
        v, G = float(control.speed_mps), float(control.steering_rad)
        sv, sg = self._sv_sg
        vdt = self._vdt                                     # (v + dv_k) dt, k = 0..10
        vdt.fill(v * dt)
        vdt[4], vdt[9] = (sv + v) * dt, (-sv + v) * dt
        Gk = self._Gk                                       # G + dG_k
        Gk.fill(G)
        Gk[5], Gk[10] = sg + G, -sg + G
        # heading increments of eq. (1), v_k dt sin(G_k) / D, relative to the centre point's:
        # nonzero only for the four noise points
        wb, sG = self.config.wheelbase_m, math.sin(G)
        inc0 = v * dt * sG / wb
        inc = self._inc
        inc[4] = (sv + v) * dt * sG / wb - inc0
        inc[9] = (-sv + v) * dt * sG / wb - inc0
        inc[5] = v * dt * math.sin(sg + G) / wb - inc0
        inc[10] = v * dt * math.sin(-sg + G) / wb - inc0
        a = S[2] + self.xv[:, 2:3]                          # sigma headings
        a += Gk
        np.multiply(np.cos(a), vdt, out=D[0])
        np.multiply(np.sin(a), vdt, out=D[1])
        D[:2] += S[:2]
        np.add(S[2], inc, out=D[2])
        if _MAX(np.abs(D[2]), axis=None) >= np.pi:          # spreads beyond pi: wrapped
            D[2] = wrap_angle(D[2])
        m = D @ wm                                          # (3, N)
        d = D - m[:, :, None]
        if self._swc_pred is not None:                      # B^T B is exactly symmetric
            B = (d * self._swc_pred).transpose(1, 2, 0)     # (N, 11, 3)
            self.Pv = np.swapaxes(B, 1, 2) @ B
        else:                                               # a negative W_c^0 (small alpha)
            d = d.transpose(1, 2, 0)
            P = (np.swapaxes(d, 1, 2) * wc) @ d
            self.Pv = 0.5 * (P + np.swapaxes(P, 1, 2))
        m[2] += inc0
        x = self.xv + m.T
        x[:, 2] = _wrapped(x[:, 2])
        self.xv = x
        self._post = None
        self._moments = None
        self.stats.predictions += 1

    # ------------------------------------------------------------------ update
    def update(self, detections: Detections) -> None:
        """Associate, refine each particle's proposal, sample, update landmarks, resample, add.

        :attr:`innovation` / :attr:`innovation_cov` are those of the landmark updates of the
        particle with the highest weight before the epoch."""
        r, b, ids = begin_update(self, detections)
        self.last_resampled = False
        m = r.shape[0]
        if m == 0:
            return
        self._moments = None
        z = np.stack([r, b], axis=1)
        dec = self._associate(z, ids)                       # (N, m): slot, NEW or DROP
        best = int(np.argmax(self.logw))
        self._innovation_particle = best
        self.stats.detections_used += int((dec[best] >= 0).sum())
        self.stats.associations_rejected += int((dec[best] == DROP).sum())

        matched = dec >= 0
        any_match = matched.any(axis=1)
        pi, dj = np.nonzero(matched)
        if pi.size:
            self._proposals(matched, pi, dj, dec[pi, dj], z)
        post = (self.xv.copy(), self.Pv.copy())             # the refined proposals
        self._sample_pose(any_match)
        if pi.size:
            self._feature_update(pi, dec[pi, dj], z[dj])
        self._normalise()
        idx = self._maybe_resample()
        if idx is not None:
            dec = dec[idx]
            any_match = any_match[idx]
            post = (post[0][idx], post[1][idx])
        self._post = post
        new = dec == NEW
        if new.any():
            self._sample_pose(new.any(axis=1) & ~any_match)
            self._add_landmarks(new, z, ids)

    def _associate(self, z, ids):
        """Decisions (N, m) through the shared association code (known ids, else per-particle NN)."""
        cfg = self.config
        N, m = self.n_particles, z.shape[0]
        dec = np.full((N, m), NEW, dtype=np.int64)
        known = (ids >= 0) if cfg.known_association else np.zeros(m, dtype=bool)
        if known.any():
            k = associate_known(ids[known], self.known_index)
            cols = np.flatnonzero(known)
            hit = k >= 0
            if hit.any():
                dec[:, cols[hit]] = self.known_slots[k[hit]].T
            # one new landmark per id and epoch; repeats of a new id in one epoch are dropped
            new_cols = cols[~hit]
            if new_cols.size:
                _, first = np.unique(ids[new_cols], return_index=True)
                rep = np.setdiff1d(np.arange(new_cols.size), first)
                dec[:, new_cols[rep]] = DROP
        unk = np.flatnonzero(~known)
        if unk.size:
            zu = z[unk]
            for i in range(N):                              # per-particle decision, NIS vectorised
                n = int(self.nlm[i])
                if n == 0:
                    continue
                zp, Hv, Hf = observe_jacobians(self.xv[i], self.lm[i, :n], self.offset)
                S = Hf @ self.lP[i, :n] @ np.swapaxes(Hf, -1, -2) + self.R
                if cfg.association_pose_cov:
                    S = S + Hv @ self.Pv[i] @ np.swapaxes(Hv, -1, -2)
                nu = zu[:, None, :] - zp[None, :, :]
                nu[..., 1] = wrap_angle(nu[..., 1])
                nis, logdet = nis_and_logdet(nu, np.broadcast_to(S, (unk.size,) + S.shape))
                dec[i, unk] = associate_nearest(nis, logdet, cfg.gate_reject, cfg.gate_augment)
        return dec

    def _proposals(self, matched, pi, dj, slots, z):
        """Sequential unscented refinement of each particle's pose proposal (``sample_proposaluf.m``).

        For each detection j in turn, for the particles that associated it with a landmark:
        SUT of [x_v; x_f] ~ N(., blkdiag(P_v, P_f)) (n = 5) through the observation model;
        x_v += K nu, P_v -= K U^T, log w += log N(nu; 0, S).
        """
        wm, wc, c = self._w_prop
        N, m = matched.shape
        # landmark sigma columns (the landmarks do not change during the proposal loop)
        Lf, lP = self._chol(c, self.lP[pi, slots])
        self.lP[pi, slots] = lP
        if self.config.proposal == "batch":
            F = np.empty((pi.size, 11, 2))
            F[:] = self.lm[pi, slots][:, None, :]
            cf = np.swapaxes(Lf, -1, -2)
            F[:, 4:6] += cf
            F[:, 9:11] -= cf
            Fall = np.empty((N, m, 11, 2))
            Fall[pi, dj] = F
            self._proposals_batch(matched, Fall, z)
            return
        # Component-major sigma points: F[i, n, j, k] is component i of landmark point k for
        # particle n and detection j; the pose points are x_v + S[:, n, k], S zero but for the
        # +-columns of chol(c P_v + eps I) (order 0, +pose 1..3, +landmark 4..5, -pose, -landmark).
        F = np.empty((2, pi.size, 11))
        F[:] = self.lm[pi, slots].T[:, :, None]
        cf = Lf.transpose(1, 0, 2)                          # cf[i, p, k] = Lf[p, i, k]
        F[:, :, 4:6] += cf
        F[:, :, 9:11] -= cf
        Fall = np.empty((2, N, m, 11))
        Fall[:, pi, dj] = F
        R = self.R
        ox, oy = self.offset
        swc = self._swc_prop
        every = matched.all(axis=0)
        for j in range(m):
            if every[j]:
                p = slice(None)
                xv, Pv, Fj, Sj = self.xv, self.Pv, Fall[:, :, j], self._Sq
            else:
                p = np.flatnonzero(matched[:, j])
                if p.size == 0:
                    continue
                xv, Pv, Fj, Sj = self.xv[p], self.Pv[p], Fall[:, p, j], self._Sq[:, :p.size]
            Lv, Pv = self._chol(c, Pv)
            Lt = Lv.transpose(1, 0, 2)
            Sj[:, :, 1:4] = Lt
            np.negative(Lt, out=Sj[:, :, 6:9])
            # observe(x_v + S, F), every bearing relative to the centre point's, wrapped
            th = Sj[2] + xv[:, 2:3]
            dx = Fj[0] - xv[:, 0:1]
            dx -= Sj[0]
            dy = Fj[1] - xv[:, 1:2]
            dy -= Sj[1]
            if ox or oy:                                    # the sensor's lever arm
                ct, st = np.cos(th), np.sin(th)
                dx -= ct * ox - st * oy
                dy -= st * ox + ct * oy
            Z = np.empty((2,) + dx.shape)
            np.hypot(dx, dy, out=Z[0])
            bk = Z[1]
            np.arctan2(dy, dx, out=bk)
            bk -= th
            b0 = bk[:, 0].copy()
            bk -= b0[:, None]
            if _MAX(np.abs(bk), axis=None) >= np.pi:
                Z[1] = wrap_angle(bk)
            zhat = Z @ wm                                   # (2, P)
            A = Z - zhat[:, :, None]
            if swc is not None:                             # S = B^T B + R, exactly symmetric
                B = A * swc
                S = B.transpose(1, 0, 2) @ B.transpose(1, 2, 0)
            else:
                S = (A * wc).transpose(1, 0, 2) @ A.transpose(1, 2, 0)
                S = 0.5 * (S + np.swapaxes(S, 1, 2))
            S += R
            # U = sum_k Wc_k (X_k - x_v) A_k^T: only the +-pose columns are nonzero
            U = wc[1] * (Lv @ (A[:, :, 1:4] - A[:, :, 6:9]).transpose(1, 2, 0))   # (P, 3, 2)
            f = S.reshape(-1, 4)
            det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 2]
            nu = z[j] - zhat.T
            nb = nu[:, 1]
            nb -= b0
            nb += np.pi                                     # wrap_angle, inline
            np.mod(nb, 2.0 * np.pi, out=nb)
            nb -= np.pi
            pd = _MIN(det) > 0                              # S = Gram + R is PD; NaN is not
            Si = S[:, ::-1, ::-1] * (self._adj_sign / det[:, None, None]) if pd else np.linalg.inv(S)
            K = U @ Si
            xn = xv + (K @ nu[:, :, None])[:, :, 0]
            xn[:, 2] = _wrapped(xn[:, 2])
            Pn = Pv - K @ np.swapaxes(U, 1, 2)               # symmetrised and kept PSD after
            nis = (nu[:, None, :] @ (Si @ nu[:, :, None]))[:, 0, 0]
            if pd:
                ll = -0.5 * (nis + np.log(det)) - _LOG_2PI
                if not math.isfinite(ll.sum()):
                    ll = np.where(np.isfinite(ll), ll, -np.inf)
            else:
                ok = det > 0
                ll = -0.5 * (nis + np.log(np.where(ok, det, 1.0))) - _LOG_2PI
                ll = np.where(ok & np.isfinite(ll), ll, -np.inf)
            if every[j]:
                self.xv = xn
                self.Pv = Pn
                self.logw += ll
            else:
                self.xv[p] = xn
                self.Pv[p] = Pn
                self.logw[p] += ll
        rows = np.flatnonzero(matched.any(axis=1))
        self.Pv[rows] = self._keep_psd(self.Pv[rows])

    def _proposals_batch(self, matched, Fall, z):
        """Kim's batch proposal (``sample_proposaluf.m``): per particle, the deviations of all
        its associated landmarks' sigma points stacked into one 2k-vector, S = sum W_c a a^T +
        blkdiag(R, ..., R), U = sum W_c (X - x_v) a^T, one update x_v += U S^-1 nu,
        P_v -= U S^-1 U^T, and log w += log N(nu; 0, S). The landmark sigma columns of distinct
        landmarks share indices, so S gets cross-terms between independent landmarks (the
        code's "ISSUE"); kept as the code has it."""
        wm, wc, c = self._w_prop
        R = self.R
        for i in np.flatnonzero(matched.any(axis=1)).tolist():
            js = np.flatnonzero(matched[i])
            k = js.size
            Lv, Pv = self._chol(c, self.Pv[i:i + 1])
            Lv, Pv = Lv[0], Pv[0]
            X = np.empty((11, 3))
            X[:] = self.xv[i]
            X[1:4] += Lv.T
            X[6:9] -= Lv.T
            Z = observe(np.broadcast_to(X, (k, 11, 3)), Fall[i, js], self.offset)   # (k, 11, 2)
            b0 = Z[:, 0, 1].copy()
            Z[:, :, 1] = _wrapped(Z[:, :, 1] - b0[:, None])
            zhat = wm @ Z                                                            # (k, 2)
            A = np.swapaxes(Z - zhat[:, None, :], 1, 2).reshape(2 * k, 11)          # stacked a_k
            S = (A * wc) @ A.T
            S = 0.5 * (S + S.T) + np.kron(np.eye(k), R)
            U = wc[1] * (Lv @ (A[:, 1:4] - A[:, 6:9]).T)                            # (3, 2k)
            nu = z[js] - zhat
            nu[:, 1] = wrap_angle(nu[:, 1] - b0)
            nu = nu.reshape(-1)
            try:
                Lc = np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                self.logw[i] = -np.inf
                continue
            Vt = np.linalg.solve(Lc, U.T)                                            # L^-1 U^T
            g = np.linalg.solve(Lc, nu)
            xn = self.xv[i] + Vt.T @ g
            xn[2] = wrap_angle(xn[2])
            self.xv[i] = xn
            self.Pv[i] = self._keep_psd((Pv - Vt.T @ Vt)[None])[0]
            logdet = 2.0 * float(np.log(np.diag(Lc)).sum())
            self.logw[i] += -0.5 * (float(g @ g) + logdet) - k * _LOG_2PI

    def _feature_update(self, pi, slots, z):
        """SUT of [x_f; w] with the sampled pose exact (``feature_updateu.m``), all pairs at once."""
        wm, wc, c = self._w_feat
        lm, lP = self.lm[pi, slots], self.lP[pi, slots]
        Lf, lP = self._chol(c, lP)
        # component-major sigma points F[i, p, k] (order 0, +f1 +f2 +w1 +w2, -f1 -f2 -w1 -w2)
        F = np.empty((2, pi.size, 9))
        F[:] = lm.T[:, :, None]
        cf = Lf.transpose(1, 0, 2)                          # cf[i, p, k] = Lf[p, i, k]
        F[:, :, 1:3] += cf
        F[:, :, 5:7] -= cf
        xv = self.xv[pi]
        sx, sy = xv[:, 0:1], xv[:, 1:2]                     # the sensor (one pose per pair)
        ox, oy = self.offset
        if ox or oy:
            ct, st = np.cos(xv[:, 2:3]), np.sin(xv[:, 2:3])
            sx = sx + (ct * ox - st * oy)
            sy = sy + (st * ox + ct * oy)
        F[0] -= sx
        F[1] -= sy
        Z = np.empty_like(F)
        np.hypot(F[0], F[1], out=Z[0])
        bk = Z[1]
        np.arctan2(F[1], F[0], out=bk)
        b0 = bk[:, 0] - xv[:, 2]                            # the centre point's bearing, unwrapped
        bk -= bk[:, :1].copy()                              # bearings relative to it (theta cancels)
        Z += self._W_feat                                   # the noise points: +-sqrt(c R) columns
        if _MAX(np.abs(bk), axis=None) >= np.pi:
            Z[1] = wrap_angle(bk)
        zhat = Z @ wm                                       # (2, P)
        D = Z - zhat[:, :, None]
        if self._swc_feat is not None:
            B = D * self._swc_feat
            St = B.transpose(1, 0, 2) @ B.transpose(1, 2, 0)
        else:
            St = (D * wc).transpose(1, 0, 2) @ D.transpose(1, 2, 0)
            St = 0.5 * (St + np.swapaxes(St, 1, 2))
        # only the +-landmark columns move x_f
        Sig = wc[1] * (Lf @ (D[:, :, 1:3] - D[:, :, 5:7]).transpose(1, 2, 0))
        f = St.reshape(-1, 4)
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 2]
        if _MIN(det) > 0:                                   # closed-form inverse of S_t
            K = Sig @ (St[:, ::-1, ::-1] * (self._adj_sign / det[:, None, None]))
        else:
            K = Sig @ np.linalg.inv(St)
        nu = z - zhat.T
        nb = nu[:, 1]
        nb -= b0
        nb += np.pi                                         # wrap_angle, inline
        np.mod(nb, 2.0 * np.pi, out=nb)
        nb -= np.pi
        for k in np.flatnonzero(pi == getattr(self, "_innovation_particle", -1)).tolist():
            self._record_innovation(nu[k], St[k])
        self.lm[pi, slots] = lm + (K @ nu[:, :, None])[:, :, 0]
        Pn = lP - K @ St @ np.swapaxes(K, 1, 2)
        self.lP[pi, slots] = self._keep_psd(Pn)

    def _normalise(self) -> None:
        """Normalise the log-weights (log-sum-exp); all -inf/NaN -> uniform, counted."""
        N = self.n_particles
        lw = np.where(np.isnan(self.logw), -np.inf, self.logw)
        top = lw.max()
        if not np.isfinite(top):
            self.stats.weight_resets += 1
            self.logw = np.full(N, -math.log(N))
            return
        self.logw = lw - (top + math.log(np.exp(lw - top).sum()))

    def effective_particles(self) -> float:
        """N_eff = 1 / sum w^2 of the normalised weights."""
        w = self.weights
        return float(1.0 / np.sum(w * w))

    def _maybe_resample(self):
        """Resample (copies, never views) when N_eff < threshold * N; returns the indices or None."""
        N = self.n_particles
        if not self.effective_particles() < self.config.resample_threshold * N:
            return None
        if self.config.resampling == "stratified":
            positions = (self.rng.random(N) + np.arange(N)) / N
        else:
            positions = (self.rng.random() + np.arange(N)) / N
        idx = resample_indices(self.weights, positions)
        # fancy indexing makes new arrays: resampled particles share no memory
        self.xv = self.xv[idx]
        self.Pv = self.Pv[idx]
        self.lm = self.lm[idx]
        self.lP = self.lP[idx]
        self.nlm = self.nlm[idx]
        self.slot_id = self.slot_id[idx]
        self.known_slots = self.known_slots[:, idx]
        self.logw = np.full(N, -math.log(N))
        self.stats.resamples += 1
        self.last_resampled = True
        return idx

    def _add_landmarks(self, new, z, ids) -> None:
        """SUT of the inverse observation of each new detection, per particle."""
        wm, wc, c = self._w_init
        pi, dj = np.nonzero(new)
        rank = np.cumsum(new, axis=1)[pi, dj] - 1           # order of the new detection in its particle
        slots = self.nlm[pi] + rank
        self._grow(int(slots.max()) + 1)
        sr = math.sqrt(c * self.R[0, 0])
        sb = math.sqrt(c * self.R[1, 1])
        dr = np.array([0.0, sr, 0.0, -sr, 0.0])
        dbb = np.array([0.0, 0.0, sb, 0.0, -sb])
        rs = z[dj, 0][:, None] + dr
        bs = z[dj, 1][:, None] + dbb
        Lk = landmark_position(self.xv[pi][:, None, :], rs, bs, self.offset)   # (P, 5, 2)
        mean = np.einsum("k,nki->ni", wm, Lk)
        d = Lk - mean[:, None, :]
        self.lm[pi, slots] = mean
        self.lP[pi, slots] = self._keep_psd(np.einsum("k,nki,nkj->nij", wc, d, d))
        sid = ids[dj] if self.config.known_association else np.full(dj.size, -1, dtype=np.int64)
        self.slot_id[pi, slots] = sid
        self.nlm += new.sum(axis=1)
        best = int(np.argmax(self.logw))
        self.stats.landmarks_added += int(new[best].sum())
        if self.config.known_association:
            N = self.n_particles
            cols = np.flatnonzero(new.all(axis=0) & (ids >= 0))
            if cols.size:
                table = np.empty((cols.size, N), dtype=np.int64)
                sel = np.isin(dj, cols)
                table[np.searchsorted(cols, dj[sel]), pi[sel]] = slots[sel]
                for k, j in enumerate(cols):
                    self.known_index[int(ids[j])] = self.known_slots.shape[0] + k
                self.known_slots = np.concatenate([self.known_slots, table], axis=0)

    # ------------------------------------------------------------------ views
    def _pose_moments(self):
        """(mean, covariance) of the weighted mixture of per-particle pose Gaussians (cached).

        After an update the components are the refined proposals N(x_v,i, P_v,i) the particles
        were drawn from (Rao-Blackwellised); after a prediction, the propagated particles.
        """
        if self._moments is None:
            xv, Pv = self._post if self._post is not None else (self.xv, self.Pv)
            if self._wcache is None or self._wcache[0] is not self.logw:
                self._wcache = (self.logw, self.weights)
                self._wcache += (np.sqrt(self._wcache[1])[:, None],)
            _, w, sw = self._wcache
            th = xv[:, 2]
            mean = np.empty(3)
            mean[:2] = w @ xv[:, :2]
            mean[2] = math.atan2(w @ np.sin(th), w @ np.cos(th))
            d = xv - mean
            d[:, 2] = _wrapped(d[:, 2])
            B = d * sw
            P = (w @ Pv.reshape(-1, 9)).reshape(3, 3) + B.T @ B
            self._moments = (mean, 0.5 * (P + P.T))
        return self._moments

    @property
    def pose(self) -> np.ndarray:
        return self._pose_moments()[0].copy()

    @property
    def pose_cov(self) -> np.ndarray:
        return self._pose_moments()[1].copy()

    @property
    def position_cov(self) -> np.ndarray:
        return self._pose_moments()[1][:2, :2].copy()

    def estimate_row(self) -> tuple:
        """(x, y, theta, P_xx, P_xy, P_yy) as Python floats: :attr:`pose` and the (x, y) block of
        :attr:`pose_cov` (the same mixture moments, to round-off), the allocation-free fast path
        of :func:`lmkf.replay`. Scalar arithmetic: a few particles cost less than numpy calls."""
        xv, Pv = self._post if self._post is not None else (self.xv, self.Pv)
        if self._wlist is None or self._wlist[0] is not self.logw:
            self._wlist = (self.logw, self.weights.tolist())
        w = self._wlist[1]
        X = xv.tolist()
        mx = my = s = co = 0.0
        for wi, (x, y, t) in zip(w, X):
            mx += wi * x
            my += wi * y
            s += wi * math.sin(t)
            co += wi * math.cos(t)
        pxx = pxy = pyy = 0.0
        for wi, (x, y, _), p in zip(w, X, Pv[:, :2, :2].reshape(-1, 4).tolist()):
            dx, dy = x - mx, y - my
            pxx += wi * (p[0] + dx * dx)
            pxy += wi * (0.5 * (p[1] + p[2]) + dx * dy)
            pyy += wi * (p[3] + dy * dy)
        return (mx, my, math.atan2(s, co), pxx, pxy, pyy)

    @property
    def best_particle(self) -> int:
        return int(np.argmax(self.logw))

    @property
    def landmark_ids(self) -> np.ndarray:
        i = self.best_particle
        n = int(self.nlm[i])
        if self.config.known_association:
            return self.slot_id[i, :n].copy()
        return np.arange(n, dtype=np.int64)

    @property
    def landmark_means(self) -> np.ndarray:
        i = self.best_particle
        return self.lm[i, :int(self.nlm[i])].copy()

    @property
    def landmark_covs(self) -> np.ndarray:
        i = self.best_particle
        return self.lP[i, :int(self.nlm[i])].copy()

    @property
    def state_size(self) -> int:
        return 3 + 2 * int(self.nlm[self.best_particle])
