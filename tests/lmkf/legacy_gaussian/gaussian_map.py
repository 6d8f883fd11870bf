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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dgemm

from lmkf_gym.lmkf.association import DROP, NEW, associate_known, associate_nearest, nis_and_logdet
from lmkf_gym.lmkf.blas_threads import single_threaded
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Detections, Estimator
from lmkf_gym.lmkf.validation import clean_detections

POSE_DIM = 3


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

    # -- raw views (invalidated by add_landmarks) --------------------------------------
    @property
    def x(self) -> np.ndarray:
        return self._x

    @property
    def P(self) -> np.ndarray:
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

    # -- growth --------------------------------------------------------------------------
    def add_landmarks(self, ids) -> int:
        """Append ``len(ids)`` landmarks with zero mean and zero covariance rows/columns.

        Returns the map index of the first new landmark. ``ids`` >= 0 are entered in
        :attr:`index_of`; the caller fills the means and covariances.
        """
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
            Pbuf[:m * m].reshape(m, m)[:n, :n] = self.P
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
        the same as on P.
        """
        a = np.asfortranarray(W1)
        b = a if W2 is None else np.asfortranarray(W2)
        out = dgemm(-1.0, a, b, 1.0, self.P.T, trans_b=True, overwrite_c=True)
        if not np.shares_memory(out, self._Pbuf):  # pragma: no cover - BLAS copied
            self.P[...] = out.T

    def symmetrise(self) -> None:
        """P <- (P + P^T) / 2 in place (rounding drift of the rank-k updates)."""
        P = self.P
        P += P.T
        P *= 0.5

    def check_and_repair(self, floor: float = 0.0) -> bool:
        """Repair a covariance that lost positive semi-definiteness; return True if repaired.

        Cheap test (once per epoch, O(n)): a finite mean and diagonal, a non-negative diagonal,
        non-negative determinants of the landmark 2x2 blocks and of the leading minors of the
        pose block. (Off-diagonal entries can only become non-finite through a non-finite gain,
        which would reach the diagonal too.) Not a full PSD test, which is O(n^3); the tests
        check full PSD. On failure the matrix is symmetrised and its negative eigenvalues
        clipped to ``floor`` (O(n^3), rare; counted by the caller).
        """
        P, x = self.P, self.x
        d = np.diagonal(P)
        ok = math.isfinite(float(d.sum()) + float(x.sum())) and float(d.min()) >= 0.0
        if ok and self.n > 3:
            a, c = d[3::2], d[4::2]
            b = np.diagonal(P, 1)[3::2]                              # P[3+2j, 4+2j]
            ok = bool(np.all(a * c - b * b >= -1e-12 * a * c))
        if ok:
            p = P[:3, :3].tolist()
            m2 = p[0][0] * p[1][1] - p[0][1] * p[1][0]
            m3 = (p[0][0] * (p[1][1] * p[2][2] - p[1][2] * p[2][1])
                  - p[0][1] * (p[1][0] * p[2][2] - p[1][2] * p[2][0])
                  + p[0][2] * (p[1][0] * p[2][1] - p[1][1] * p[2][0]))
            scale = p[0][0] * p[1][1]
            ok = m2 >= -1e-12 * scale and m3 >= -1e-12 * scale * p[2][2]
        if ok:
            return False
        Pc = np.where(np.isfinite(P), P, 0.0)
        Pc = 0.5 * (Pc + Pc.T)
        w, V = np.linalg.eigh(Pc)
        w = np.maximum(w, floor)
        P[...] = (V * w) @ V.T
        self.symmetrise()
        x[~np.isfinite(x)] = 0.0
        return True

    # -- structured blocks ----------------------------------------------------------------
    def landmark_means_view(self) -> np.ndarray:
        """Landmark means (L, 2), a view."""
        return self.x[POSE_DIM:].reshape(-1, 2)

    def landmark_blocks(self) -> np.ndarray:
        """Diagonal 2x2 covariance blocks of the landmarks, (L, 2, 2), a copy."""
        L = self.n_landmarks
        if L == 0:
            return np.zeros((0, 2, 2))
        Pmm = self.P[POSE_DIM:, POSE_DIM:].reshape(L, 2, L, 2)
        ar = np.arange(L)
        return Pmm[ar, :, ar, :]

    def pose_landmark_blocks(self) -> np.ndarray:
        """Cross-covariances pose-landmark, (L, 3, 2), a copy: block j = P[0:3, 3+2j:5+2j]."""
        L = self.n_landmarks
        return self.P[:POSE_DIM, POSE_DIM:].reshape(POSE_DIM, L, 2).transpose(1, 0, 2).copy()

    # -- estimator views (fresh copies) ------------------------------------------------
    def pose(self) -> np.ndarray:
        return self.x[:POSE_DIM].copy()

    def pose_cov(self) -> np.ndarray:
        return self.P[:POSE_DIM, :POSE_DIM].copy()

    def landmark_ids(self) -> np.ndarray:
        return np.array(self.ids, dtype=np.int64)

    def landmark_means(self) -> np.ndarray:
        return self.landmark_means_view().copy()

    def landmark_covs(self) -> np.ndarray:
        return self.landmark_blocks()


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

    def __init__(self, config):
        super().__init__()
        self.config = config
        self.map = GaussianMap(config.initial_pose, getattr(config, "capacity_landmarks", 64))
        self.R = np.diag([config.sigma_r_m ** 2, config.sigma_phi_rad ** 2])
        self.Q = np.diag([config.sigma_v_mps ** 2, config.sigma_G_rad ** 2])
        self.offset = tuple(config.sensor_offset_m)

    # -- to implement ------------------------------------------------------------------
    def _candidate_innovations(self, r, b):  # pragma: no cover - abstract
        """Innovations (m, L, 2) (bearing wrapped) and covariances (m or 1, L, 2, 2)."""
        raise NotImplementedError

    def _fuse(self, r, b, index):  # pragma: no cover - abstract
        raise NotImplementedError

    def _augment(self, r, b, ids):  # pragma: no cover - abstract
        raise NotImplementedError

    # -- the update flow ----------------------------------------------------------------
    def update(self, detections: Detections) -> None:
        r, b, ids, n_bad = clean_detections(detections)
        self.stats.detections_dropped += n_bad
        self.stats.updates += 1
        if r.shape[0] == 0:
            return
        dec, new_ids = self._associate(r, b, ids)
        matched = dec >= 0
        new = dec == NEW
        with single_threaded():   # low-rank BLAS downdates: a thread pool only slows them down
            if matched.any():
                self._fuse(r[matched], b[matched], dec[matched])
            if new.any():
                self._augment(r[new], b[new], new_ids[new])
        if new.any():
            self.stats.landmarks_added += int(new.sum())
        self.stats.detections_used += int(matched.sum() + new.sum())
        self.stats.associations_rejected += int((dec == DROP).sum())
        # The downdates are W W^T products (exactly symmetric in floating point, since dgemm
        # gets the same array twice) and the prediction copies Pvm into Pmv, so P stays
        # bitwise symmetric; a spot check of the pose rows guards against drift.
        P = self.map.P
        if not np.array_equal(P[:3], P[:, :3].T):
            self.map.symmetrise()
        if self.map.check_and_repair():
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
            new_ids[known] = ids[known]
            # the same new id twice in one epoch: keep the first, drop the others
            seen = set()
            for i in np.flatnonzero(known & (dec == NEW)):
                if int(ids[i]) in seen:
                    dec[i] = DROP
                seen.add(int(ids[i]))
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
