"""Dense Gaussian SLAM state shared by the EKF and the cubature filters.

State vector and covariance (Bailey's ``ekfslam_v1`` layout)::

    x = [x_r, y_r, theta, l1x, l1y, l2x, l2y, ...]          (n = 3 + 2 L)
    P = [[Pvv, Pvm],
         [Pmv, Pmm]]                                       (n x n, symmetric)

Landmark j (0-based map index) occupies state indices ``3 + 2 j`` and ``4 + 2 j``.

Storage: ``x`` and ``P`` live in preallocated flat buffers whose capacity grows geometrically
(doubling), so adding a landmark never reallocates in the common case. ``P`` is always the
*C-contiguous* ``(n, n)`` view of the first n^2 elements of its buffer, so that

* ``P.T`` is Fortran-contiguous and BLAS (``scipy.linalg.blas.dgemm`` with ``overwrite_c``)
  updates it in place without a copy (:meth:`GaussianMap.downdate`);
* growing the map by k landmarks re-lays out the rows in the same buffer, an O(n^2) copy done
  once per epoch (the same order as one covariance update).

Views returned by :attr:`x` and :attr:`P` are invalidated by :meth:`add_landmarks`; fetch them
again afterwards. Read-only copies for the :class:`~lmkf.estimator.Estimator` views are made by
:meth:`pose`, :meth:`pose_cov`, :meth:`landmark_means`, :meth:`landmark_covs`.

Lazy prediction (the O(1) predict)
----------------------------------
Between two observation epochs only the pose moves: a prediction (EKF, CKF) or a heading
fusion (EKF+compass) changes x_v, Pvv and the pose rows Pvm by a left multiplication, and the
heading fusion also downdates Pmm by the theta row::

    Pvm <- A Pvm                  (EKF: A = Gv; CKF: A = (Pvv^-1 C)^T; compass: A = I - k e3^T)
    Pmm <- Pmm - m m^T / S,       m = Pvm[2]                              (compass only)

so after any number of such steps Pvm = M Pvm0 with M the product of the A's (3x3), and, since
every A above leaves the theta row of M a multiple of e3 (Gv's last row is e3, I - k e3^T
scales it), m = M[2, 2] Pvm0[2] and Pmm = Pmm0 - c Pvm0[2] Pvm0[2]^T with c = sum M22^2 / S;
the heading fusion's mean step moves the map by K_m nu = m nu / S, so x_m = x_m0 + t Pvm0[2]
with t = sum M22 nu / S.
The map keeps x_v, Pvv (Python floats), M and c *pending* (:meth:`begin_pending`) and applies
them once (:meth:`sync`: Pvm = M Pvm0 and x_m in O(n), and a rank-1 BLAS downdate of Pmm when c > 0)
before anything reads the state: an update, an augmentation, or the :attr:`x` / :attr:`P`
properties. The result equals the step-by-step form to round-off (the tests compare both).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dgemm as _dgemm

from lmkf_gym.lmkf.association import DROP, NEW, associate_known, associate_nearest, nis_and_logdet
from lmkf_gym.lmkf.blas_threads import single_threaded
from lmkf_gym.lmkf.blocks import diagonal_blocks
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Detections, Estimator, StateOverflowError
from lmkf_gym.lmkf.validation import begin_update, check_control

POSE_DIM = 3
_IDENTITY3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]


GAIN_RATIO = 1e6
"""An epoch in which one detection's innovation variance exceeded its measurement variance by
more than this factor (S_ii / R_ii: the detection shrank the prior along its direction by that
much) gets its whole spectrum checked too (:meth:`GaussianMap.check_and_repair`, step 2): the
gain's round-off then scales with that ratio, not with the largest variance, and a collapse of
the pose block (1.6e4 m^2 to 2e-9 m^2 by a sigma_phi = 1e-6 rad bearing) under a landmark block
that stays the largest left the covariance at -1.1e-9 of its scale, unchecked by
:data:`CANCELLATION_RATIO` (tests/lmkf/test_fuzz_estimators.py). Estimators that compute S_ii
report the epoch's largest ratio in ``_epoch_gain``; never reached on the closed-loop replays."""

CANCELLATION_RATIO = 1e4
"""An epoch whose largest variance fell by more than this factor gets its whole spectrum checked
(:meth:`GaussianMap.check_and_repair`, step 2): the round-off it may have left is eps times the
prior's scale, up to ~1e-11 of the posterior's per unit of this ratio's excess. 1e6 let a
ratio of 4e4 through at -4.2e-9 (ekf_compass, sigma_v = 10 m/s over 100 s, then sigma_r = 1e-6
detections; tests/lmkf/test_fuzz_estimators.py); never reached on the closed-loop replays."""

STATE_LIMIT = 1e100
"""Largest magnitude a pose mean, variance or pose-row factor may take (a standard deviation of
1e50 m): the filters' products of two or three such numbers stay finite below it. A predict
that would exceed it is refused (:class:`~lmkf.estimator.StateOverflowError`)."""


def all_finite(*values) -> bool:
    """Whether every Python float given is finite and within +-:data:`STATE_LIMIT`."""
    lim = STATE_LIMIT
    for v in values:
        if not -lim <= v <= lim:          # NaN fails both comparisons
            return False
    return True


def checked_control(control, dt: float):
    """(v, G) of a :class:`~lmkf.estimator.Control` as floats, after
    :func:`lmkf.validation.check_control` (which raises, naming the field)."""
    check_control(control, dt)
    return float(control.speed_mps), float(control.steering_rad)


def heading_reading(value, where: str) -> float:
    """A compass reading as a float (NaN or inf: no reading, skipped by the caller); a value
    that is not a real number (complex, bool, string) -> ValueError naming ``where``."""
    if type(value) is float:                       # the common case, fast
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{where} must be a real number (NaN: no reading), got {value!r} of type "
                         f"{type(value).__name__}")
    return float(value)


def raise_overflow(name: str, v: float, dt: float):
    """Refuse a motion whose prediction overflows (the state is left unchanged)."""
    raise StateOverflowError(
        f"{name}.predict: the motion v dt = {v!r} m/s * {dt!r} s drives the pose mean or covariance "
        f"beyond {STATE_LIMIT:g} (overflow); the input is refused and the state left unchanged")


def _chol3_ok(p00, p01, p02, p11, p12, p22) -> bool:
    """Whether the symmetric 3x3 matrix has a Cholesky factor (is positive definite)."""
    if not p00 > 0.0:
        return False
    l10, l20 = p01 / math.sqrt(p00), p02 / math.sqrt(p00)
    d1 = p11 - l10 * l10
    if not d1 > 0.0:
        return False
    l21 = (p12 - l20 * l10) / math.sqrt(d1)
    return p22 - l20 * l20 - l21 * l21 > 0.0


def chol2_inv(S):
    """Inverse of the lower Cholesky factor L of a 2x2 SPD matrix S = L L^T (closed form),
    or None when S is not positive definite."""
    a = S[0, 0]
    if not a > 0.0:
        return None
    l11 = math.sqrt(a)
    l21 = S[1, 0] / l11
    d = S[1, 1] - l21 * l21
    if not d > 0.0:
        return None
    l22 = math.sqrt(d)
    return np.array([[1.0 / l11, 0.0], [-l21 / (l11 * l22), 1.0 / l22]])


@dataclass(frozen=True)
class GaussianMapConfig(FilterConfig):
    """Configuration of the filters on a dense Gaussian state (EKF, CKF, ICKF).

    Attributes
    ----------
    capacity_landmarks : landmarks preallocated in the state buffers (grown by doubling).
    """

    capacity_landmarks: int = 64

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.capacity_landmarks, bool) or not isinstance(self.capacity_landmarks, int) \
                or self.capacity_landmarks < 1:
            raise ValueError(f"{type(self).__name__}.capacity_landmarks must be an integer >= 1, "
                             f"got {self.capacity_landmarks!r}")


class GaussianMap:
    """Mean and covariance of [pose, landmarks] with an id -> map-index table.

    Parameters
    ----------
    pose : initial pose [x, y, theta]; its covariance starts at zero (the map frame is defined
        by the initial pose, as in Bailey's simulator).
    capacity_landmarks : landmarks preallocated before the first growth.

    Attributes (the pending prediction, valid between :meth:`begin_pending` and :meth:`sync`)
    ----------------------------------------------------------------------------------------
    pv : [x, y, theta] of the pose (Python floats).
    pvv : [P00, P01, P02, P11, P12, P22] of the pose covariance (Python floats).
    M : the 3x3 pose-row transform, row-major (9 Python floats); Pvm = M Pvm0.
    c_theta : Pmm = Pmm0 - c_theta Pvm0[2] Pvm0[2]^T (the heading fusions; module docstring).
    t_theta : x_m = x_m0 + t_theta Pvm0[2] (the map mean moved by the heading fusions).
    """

    def __init__(self, pose, capacity_landmarks: int = 64):
        self._cap = POSE_DIM + 2 * max(int(capacity_landmarks), 1)
        self._xbuf = np.zeros(self._cap)
        self._Pbuf = np.zeros(self._cap * self._cap)
        self.n = POSE_DIM
        self._xbuf[:3] = np.asarray(pose, dtype=float)
        self._refresh_views()
        self.ids: list[int] = []          # id of each landmark, by map index
        self.index_of: dict[int, int] = {}  # known id -> map index
        self.pending = False
        self.pv = [0.0, 0.0, 0.0]
        self.pvv = [0.0] * 6
        self.M = list(_IDENTITY3)
        self.c_theta = 0.0
        self.t_theta = 0.0
        self.stats = None                 # the owner's EstimatorStats (repairs made by sync)

    # -- raw views (synchronised; invalidated by add_landmarks) ---------------------------
    @property
    def x(self) -> np.ndarray:
        if self.pending:
            self.sync()
        return self._x

    @property
    def P(self) -> np.ndarray:
        if self.pending:
            self.sync()
        return self._P

    def _refresh_views(self) -> None:
        n = self.n
        self._x = self._xbuf[:n]
        self._P = self._Pbuf[:n * n].reshape(n, n)

    @property
    def n_landmarks(self) -> int:
        return (self.n - POSE_DIM) // 2

    @staticmethod
    def index(j: int) -> int:
        """State index of the x coordinate of landmark j."""
        return POSE_DIM + 2 * int(j)

    # -- the lazy prediction (module docstring) ----------------------------------------------
    def begin_pending(self) -> None:
        """Load the pose, Pvv into :attr:`pv`, :attr:`pvv` (M = I, c = 0) if not already
        pending; the caller then changes them in place."""
        if self.pending:
            return
        x, P = self._x, self._P
        self.pv = [x.item(0), x.item(1), x.item(2)]
        self.pvv = [P.item(0, 0), P.item(0, 1), P.item(0, 2), P.item(1, 1), P.item(1, 2), P.item(2, 2)]
        self.M = list(_IDENTITY3)
        self.c_theta = 0.0
        self.t_theta = 0.0
        self.pending = True

    def sync(self, check: bool = True) -> None:
        """Apply the pending prediction to x and P: x_v, Pvv; Pvm = M Pvm0 (O(n)); Pmm -= c m m^T
        (rank 1, BLAS, O(n^2), only after heading fusions, then :meth:`check_and_repair` unless
        ``check`` is False: the caller checks later)."""
        if not self.pending:
            return
        self.pending = False
        x, P = self._x, self._P
        x[0], x[1], x[2] = self.pv
        p00, p01, p02, p11, p12, p22 = self.pvv
        P[:3, :3] = ((p00, p01, p02), (p01, p11, p12), (p02, p12, p22))
        if self.n == POSE_DIM:
            return
        c = self.c_theta
        if self.t_theta != 0.0:
            x[3:] += self.t_theta * P[2, 3:]
        if c > 0.0:
            w = np.zeros((self.n, 1))
            w[3:, 0] = P[2, 3:]
            w *= math.sqrt(c)
        if self.M != _IDENTITY3:
            R = np.array(self.M).reshape(3, 3) @ P[:3, 3:]
            P[:3, 3:] = R
            P[3:, :3] = R.T
        if c > 0.0:
            prior = float(np.diagonal(P).max())
            self.downdate(w)
            # the compass fusions may have collapsed the map's variance: check as after an epoch
            if check and self.check_and_repair(prior_scale=prior) and self.stats is not None:
                self.stats.covariance_repairs += 1

    def variance_scale(self) -> float:
        """The largest variance of the state (pending pose and the map before any pending
        compass downdate, i.e. the prior's; O(n))."""
        d = float(np.diagonal(self._P).max())
        if self.pending:
            pvv = self.pvv
            d = max(d, pvv[0], pvv[3], pvv[5])
        return d

    # -- growth --------------------------------------------------------------------------
    def add_landmarks(self, ids) -> int:
        """Append ``len(ids)`` landmarks with zero mean and zero covariance rows/columns.

        Returns the map index of the first new landmark. ``ids`` >= 0 are entered in
        :attr:`index_of`; the caller fills the means and covariances.
        """
        self.sync()
        ids = [int(i) for i in ids]
        k = len(ids)
        first = self.n_landmarks
        if k == 0:
            return first
        n, m = self.n, self.n + 2 * k
        if m > self._cap:
            cap = max(m, 2 * self._cap)
            xbuf = np.zeros(cap)
            xbuf[:n] = self._xbuf[:n]
            Pbuf = np.zeros(cap * cap)
            Pbuf[:m * m].reshape(m, m)[:n, :n] = self._P
            self._cap, self._xbuf, self._Pbuf = cap, xbuf, Pbuf
        else:
            old = self._Pbuf[:n * n].reshape(n, n)
            new = self._Pbuf[:m * m].reshape(m, m)
            new[:n, :n] = old                # overlapping: numpy copies through a temporary
            new[:n, n:] = 0.0
            new[n:, :] = 0.0
            self._xbuf[n:m] = 0.0
        self.n = m
        self._refresh_views()
        for offset, i in enumerate(ids):
            self.ids.append(i)
            if i >= 0:
                self.index_of[i] = first + offset
        return first

    # -- in-place covariance arithmetic ------------------------------------------------
    def downdate(self, W1: np.ndarray, W2: np.ndarray | None = None) -> None:
        """P <- P - W1 W2^T in place (W2 = W1 when omitted), through BLAS dgemm, O(n^2 k).

        ``P.T`` is Fortran-contiguous, so ``dgemm(..., c=P.T, overwrite_c=True)`` writes into
        the buffer; callers pass symmetric updates (W1 W2^T symmetric), so computing on P^T is
        the same as on P. A C-contiguous (k, n) ``W1.T`` passed as ``W1`` (Fortran (n, k))
        is used without a copy.
        """
        P = self.P
        a = W1 if W1.flags.f_contiguous else np.asfortranarray(W1)
        b = a if W2 is None else (W2 if W2.flags.f_contiguous else np.asfortranarray(W2))
        out = _dgemm(-1.0, a, b, 1.0, P.T, trans_b=True, overwrite_c=True)
        if not np.shares_memory(out, self._Pbuf):  # pragma: no cover - BLAS copied
            P[...] = out.T

    def symmetrise(self) -> None:
        """P <- (P + P^T) / 2 in place (rounding drift of the rank-k updates)."""
        P = self.P
        P += P.T
        P *= 0.5

    def check_and_repair(self, floor: float = 0.0, prior_scale: float | None = None) -> bool:
        """Repair a covariance that lost positive semi-definiteness; return True if repaired
        (the caller counts it in ``stats.covariance_repairs``).

        1. A non-finite mean or diagonal, or a negative variance: non-finite entries are zeroed
           and the eigenvalues of the symmetrised P clipped to ``floor`` (O(n^3), rare).
        2. ``prior_scale`` (the largest variance before the epoch; inf when a detection's
           S_ii / R_ii exceeded :data:`GAIN_RATIO`) more than
           ``CANCELLATION_RATIO`` (1e4) times the largest variance now: the epoch removed all
           but 1e-4 of the variance, so the round-off of the covariance form (eps times the
           prior scale) may exceed 1e-10 of the posterior's; the full spectrum is checked (O(n^3), only after such extreme updates)
           and negative eigenvalues beyond 1e-12 of the largest are clipped.
        3. The pose block and every landmark 2x2 block, each against its *own* scale (the
           largest absolute eigenvalue; O(n), every epoch): a block whose smallest eigenvalue is
           below -1e-12 of it (round-off of a block far smaller than the rest of P) gets that
           much added to its diagonal. Adding a PSD matrix never lowers an eigenvalue of P, so
           this repairs the block without harming the whole.
        """
        P, x = self.P, self.x
        d = np.diagonal(P)
        dmax = float(d.max())
        repaired = False
        if not (math.isfinite(float(d.sum()) + float(x.sum())) and float(d.min()) >= 0.0):
            self._clip_spectrum(floor)
            repaired = True
        elif prior_scale is not None and prior_scale > CANCELLATION_RATIO * dmax:
            w = np.linalg.eigvalsh(P)
            if w[0] < -1e-12 * max(abs(w[0]), abs(w[-1])):
                self._clip_spectrum(floor)
                repaired = True
        return self._inflate_blocks() or repaired

    def _clip_spectrum(self, floor: float) -> None:
        P, x = self.P, self.x
        Pc = np.where(np.isfinite(P), P, 0.0)
        Pc = 0.5 * (Pc + Pc.T)
        w, V = np.linalg.eigh(Pc)
        w = np.maximum(w, floor)
        P[...] = (V * w) @ V.T
        self.symmetrise()
        x[~np.isfinite(x)] = 0.0

    def _inflate_blocks(self, tol: float = 1e-12) -> bool:
        """Step 3 of :meth:`check_and_repair`; True if a block was inflated."""
        P = self.P
        repaired = False
        p00, p01, p02, p11, p12, p22 = (P.item(0, 0), P.item(0, 1), P.item(0, 2), P.item(1, 1),
                                        P.item(1, 2), P.item(2, 2))
        # lambda_min >= -tol * trace  <=>  Cholesky of Pvv + tol * trace * I succeeds (cheap)
        shift = tol * (abs(p00) + abs(p11) + abs(p22))
        if not _chol3_ok(p00 + shift, p01, p02, p11 + shift, p12, p22 + shift):
            w = np.linalg.eigvalsh(P[:3, :3])
            lim = tol * max(abs(w[0]), abs(w[-1]))
            if w[0] < -lim:
                delta = lim - w[0]
                P[0, 0] += delta
                P[1, 1] += delta
                P[2, 2] += delta
                repaired = True
        if self.n > 3:
            d = np.diagonal(P)
            a, c = d[3::2], d[4::2]
            b = np.diagonal(P, 1)[3::2]                              # P[3+2j, 4+2j]
            s = a + c
            if np.all(a * c - b * b >= -tol * s * s):               # det >= -tol lambda_max^2
                return repaired
            t = 0.5 * s
            r = np.hypot(0.5 * (a - c), b)
            lmin = t - r
            lim = tol * np.maximum(np.abs(lmin), np.abs(t + r))
            bad = np.flatnonzero(lmin < -lim)
            if bad.size:
                delta = lim[bad] - lmin[bad]
                i = 3 + 2 * bad
                P[i, i] += delta
                P[i + 1, i + 1] += delta
                repaired = True
        return repaired

    # -- structured blocks ----------------------------------------------------------------
    def landmark_means_view(self) -> np.ndarray:
        """Landmark means (L, 2), a view."""
        return self.x[POSE_DIM:].reshape(-1, 2)

    def landmark_blocks(self) -> np.ndarray:
        """Diagonal 2x2 covariance blocks of the landmarks, (L, 2, 2), a copy."""
        L = self.n_landmarks
        if L == 0:
            return np.zeros((0, 2, 2))
        return diagonal_blocks(self.P[POSE_DIM:, POSE_DIM:], L)

    def pose_landmark_blocks(self) -> np.ndarray:
        """Cross-covariances pose-landmark, (L, 3, 2), a copy: block j = P[0:3, 3+2j:5+2j]."""
        L = self.n_landmarks
        return self.P[:POSE_DIM, POSE_DIM:].reshape(POSE_DIM, L, 2).transpose(1, 0, 2).copy()

    # -- estimator views (fresh copies) ------------------------------------------------
    def pose(self) -> np.ndarray:
        if self.pending:
            return np.array(self.pv)
        return self._x[:POSE_DIM].copy()

    def pose_cov(self) -> np.ndarray:
        if self.pending:
            p00, p01, p02, p11, p12, p22 = self.pvv
            return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
        return self._P[:POSE_DIM, :POSE_DIM].copy()

    def estimate_row(self) -> tuple:
        """(x, y, theta, P_xx, P_xy, P_yy) as Python floats (the replay's fast path)."""
        if self.pending:
            pv, pvv = self.pv, self.pvv
            return (pv[0], pv[1], pv[2], pvv[0], pvv[1], pvv[3])
        x, P = self._x, self._P
        return (x.item(0), x.item(1), x.item(2), P.item(0, 0), P.item(0, 1), P.item(1, 1))

    def landmark_ids(self) -> np.ndarray:
        return np.array(self.ids, dtype=np.int64)

    def landmark_means(self) -> np.ndarray:
        """Landmark means (L, 2), a copy; O(n) while a prediction is pending (no sync)."""
        if self.pending and self.t_theta != 0.0:
            return (self._x[3:] + self.t_theta * self._P[2, 3:]).reshape(-1, 2)
        return self._x[POSE_DIM:].reshape(-1, 2).copy()

    def landmark_covs(self) -> np.ndarray:
        """Landmark covariances (L, 2, 2), a copy; O(n) while a prediction is pending."""
        L = self.n_landmarks
        if L == 0:
            return np.zeros((0, 2, 2))
        out = diagonal_blocks(self._P[POSE_DIM:, POSE_DIM:], L)
        if self.pending and self.c_theta > 0.0:
            m0 = self._P[2, 3:].reshape(L, 2)
            out -= self.c_theta * (m0[:, :, None] * m0[:, None, :])
        return out


class GaussianSLAMBase(Estimator):
    """Common shell of the dense Gaussian SLAM filters (EKF, EKF+compass, CKF, ICKF).

    Holds the :class:`GaussianMap`, the :class:`~lmkf.estimator.Estimator` views and the one
    update flow Bailey's ``ekfslam_v1`` uses for each epoch:

    1. drop invalid detections (:func:`lmkf.validation.clean_detections`, counted);
    2. associate every detection against the *prior* map of the epoch: known ids through
       :func:`lmkf.association.associate_known`; unknown ones (``known_association=False``,
       or id -1) by gated nearest neighbour (:func:`lmkf.association.nis_and_logdet` and
       :func:`lmkf.association.associate_nearest`) on innovations and innovation covariances
       each filter computes its own way (:meth:`_candidate_innovations`);
    3. fuse the matched detections (:meth:`_fuse`, sequential or batch per filter);
    4. augment the map with the new ones (:meth:`_augment`), from the updated pose;
    5. symmetrise P and repair it if it lost positive semi-definiteness (counted).

    Landmark ids: the true id with known association; the map index (0, 1, ...) when
    ``known_association=False``; -1 for a landmark created from an id -1 detection while
    ``known_association=True``.
    """

    has_estimate_row = True

    def __init__(self, config):
        super().__init__()
        self.config = config
        self.map = GaussianMap(config.initial_pose, getattr(config, "capacity_landmarks", 64))
        self.map.stats = self.stats
        self.R = np.diag([config.sigma_r_m ** 2, config.sigma_phi_rad ** 2])
        self.Q = np.diag([config.sigma_v_mps ** 2, config.sigma_G_rad ** 2])
        self.offset = tuple(config.sensor_offset_m)
        self._epoch_gain = 0.0        # the epoch's largest S_ii / R_ii (GAIN_RATIO)

    # -- to implement ------------------------------------------------------------------
    def _candidate_innovations(self, r, b):  # pragma: no cover - abstract
        """Innovations (m, L, 2) (bearing wrapped) and covariances (m or 1, L, 2, 2)."""
        raise NotImplementedError

    def _fuse(self, r, b, index):  # pragma: no cover - abstract
        """Fuse detections (r, b) of the map indices ``index``; return how many were dropped
        (not fused: a degenerate geometry or a covariance beyond repair)."""
        raise NotImplementedError

    def _augment(self, r, b, ids):  # pragma: no cover - abstract
        raise NotImplementedError

    # -- the update flow ----------------------------------------------------------------
    def _begin_epoch(self, detections: Detections) -> None:
        """Called after the detections were checked, before they are used (EKF+compass fuses
        the epoch's heading here); the default does nothing."""

    def update(self, detections: Detections) -> None:
        r, b, ids = begin_update(self, detections)
        self._begin_epoch(detections)
        if r.shape[0] == 0:
            return
        dec, new_ids = self._associate(r, b, ids)
        matched = dec >= 0
        new = dec == NEW
        dropped = 0
        prior_scale = self.map.variance_scale()
        self._epoch_gain = 0.0
        self.map.sync(check=False)            # checked after the epoch
        with single_threaded():   # low-rank BLAS downdates: a thread pool only slows them down
            if matched.any():
                dropped = self._fuse(r[matched], b[matched], dec[matched])
            if new.any():
                self._augment(r[new], b[new], new_ids[new])
        if new.any():
            self.stats.landmarks_added += int(new.sum())
        self.stats.detections_used += int(matched.sum() + new.sum()) - dropped
        self.stats.detections_dropped += dropped
        self.stats.associations_rejected += int((dec == DROP).sum())
        # The downdates are W W^T products (exactly symmetric in floating point, since dgemm
        # gets the same array twice) and the prediction copies Pvm into Pmv, so P stays
        # bitwise symmetric; a spot check of the pose rows guards against drift.
        P = self.map.P
        if not np.array_equal(P[:3], P[:, :3].T):
            self.map.symmetrise()
        if self._epoch_gain > GAIN_RATIO:
            prior_scale = math.inf            # the whole spectrum is checked
        if self.map.check_and_repair(prior_scale=prior_scale):
            self.stats.covariance_repairs += 1

    def _associate(self, r, b, ids):
        """Decisions (map index, NEW or DROP) and the id each NEW landmark gets."""
        cfg = self.config
        m = r.shape[0]
        dec = np.full(m, NEW, dtype=np.int64)
        known = (ids >= 0) if cfg.known_association else np.zeros(m, dtype=bool)
        if known.any():
            dec[known] = associate_known(ids[known], self.map.index_of)
        unknown = ~known
        if unknown.any() and self.map.n_landmarks > 0:
            nu, S = self._candidate_innovations(r[unknown], b[unknown])
            nis, logdet = nis_and_logdet(nu, np.broadcast_to(S, nu.shape + (2,)))
            dec[unknown] = associate_nearest(nis, logdet, cfg.gate_reject, cfg.gate_augment)
        new_ids = np.full(m, -1, dtype=np.int64)
        if cfg.known_association:
            new_ids[known] = ids[known]   # a repeated id never gets here (clean_detections)
        else:
            k = np.flatnonzero(dec == NEW)
            new_ids[k] = self.map.n_landmarks + np.arange(k.shape[0])
        return dec, new_ids

    # -- views ----------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        return self.map.pose()

    @property
    def pose_cov(self) -> np.ndarray:
        return self.map.pose_cov()

    def estimate_row(self) -> tuple:
        """(x, y, theta, P_xx, P_xy, P_yy) as Python floats: the allocation-free fast path of
        :func:`lmkf.replay` (equal to :attr:`pose` and :attr:`position_cov`)."""
        return self.map.estimate_row()

    @property
    def landmark_ids(self) -> np.ndarray:
        return self.map.landmark_ids()

    @property
    def landmark_means(self) -> np.ndarray:
        return self.map.landmark_means()

    @property
    def landmark_covs(self) -> np.ndarray:
        return self.map.landmark_covs()

    @property
    def state_size(self) -> int:
        return int(self.map.n)

    @property
    def mean(self) -> np.ndarray:
        """Full state mean (copy)."""
        return self.map.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Full state covariance (copy)."""
        return self.map.P.copy()
