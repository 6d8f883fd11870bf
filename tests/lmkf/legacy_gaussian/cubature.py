"""Cubature Kalman filter SLAM (CKF) and its information form (ICKF), exploiting the linear
substructure of SLAM so that an update costs O(n^2) and a prediction O(n).

Formulation
===========
State and covariance as in EKF-SLAM (:mod:`lmkf.gaussian_map`): x = [pose, l1, l2, ...].

Cubature rule (Arasaratnam & Haykin 2009, the third-degree spherical-radial rule): for a
d-dimensional Gaussian N(a, P_aa) with P_aa = L L^T (lower Cholesky factor), the 2d points
X_k = a + sqrt(d) L e_k, X_{d+k} = a - sqrt(d) L e_k with weights 1/(2d) (filterpy's
``spherical_radial_sigmas``). Angles: the mean of transformed headings / bearings is taken
around the transformed centre point, h_c = h(a):  h_bar = wrap(h_c + sum_k w wrap(h_k - h_c)),
and every deviation is wrapped, wrap(h_k - h_bar).

Linear substructure (Greiff, Robertsson & Berntorp, "Exploiting linear substructure in
LRKFs", arXiv:2009.07571). In SLAM the motion model is nonlinear in the pose and the control
noise only, the map is carried by the identity, and a range-bearing observation is
nonlinear in [pose, observed landmark] only. Write a for the nonlinear sub-vector and b for
the rest of the state. For a jointly Gaussian (a, b), E[b | a] = b_bar + P_ba P_aa^-1 (a - a_bar)
exactly, so for any function g(a)::

    Cov[b, g(a)] = P_ba P_aa^-1 Cov[a, g(a)]                                      (*)

Only the d-dimensional integrals E[g], Cov[g], Cov[a, g] need the cubature rule (over a,
d = 5); the cross-covariances with the rest of the state follow from (*) in O(n). (*) is exact
for the Gaussian; it equals what a full-state LRKF computes with the same rule applied to the
nonlinear sub-vector, which the tests check with a dense full-state implementation. (A
textbook CKF over the *whole* state instead spreads its points at radius sqrt(n) in every
direction, so its approximation of the nonlinear integrals depends on the map size; the two
agree to third order, i.e. on nearly linear problems, and exactly when the whole state is a.)
With a singular P_aa (the initial pose is known exactly) P_aa^-1 is the pseudo-inverse, which
(*) allows since the rows of P_ba lie in the range of P_aa.

CKF (Chandra & Gu 2011, the CKF-SLAM; Arasaratnam & Haykin 2009)
---------------------------------------------------------------
Prediction (control noise w = [w_v, w_G] ~ N(0, Q) augmented, d = 5)::

    points over [pose, w] ~ N([pose, 0], blockdiag(Pvv, Q));  Y_k = f(pose_k, v + w_v,k, G + w_G,k)
    pose' = mean of Y (heading around the centre),  Pvv' = sum w dY dY^T
    C = sum w (pose_k - pose) dY_k^T   (old pose / new pose),  A = (Pvv^-1 C)^T   (3 x 3)
    Pvm' = A Pvm  (by (*)),  Pmm unchanged                                         O(n)

Update, sequential, one landmark j at a time (a = [pose, l_j], d = 5; R additive)::

    Z_k = h(X_k) (eq. 3),  z_bar,  Pzz = sum w dZ dZ^T + R,  Paz = sum w (X_k - a) dZ_k^T
    Pxz = P[:, a] P_aa^-1 Paz                                   (by (*), n x 2, O(n))
    K = Pxz Pzz^-1,  x <- x + K wrap(z - z_bar),  P <- P - K Pzz K^T  (rank 2, O(n^2), BLAS)

New landmark (augmentation by the cubature rule of the inverse observation model; d = 5)::

    points over [pose, w_z] ~ N([pose, 0], blockdiag(Pvv, R));  Y_k = g(pose_k, z + w_z,k)
    l = mean Y,  Pll = sum w dY dY^T,  P_xl = P[:, 0:3] Pvv^-1 C_vl    (by (*))

ICKF (cubature information filter: Chandra, Gu & Postlethwaite, "Square root cubature
information filter", IEEE Sensors J. 13(2), 2013; the CIF of Chandra, Gu & Postlethwaite 2011;
"ICKF SLAM" in the LMKF paper)
---------------------------------------------------------------------------------------------
Information pair Y = P^-1, y = Y x. Each detection j of an epoch gives, from the cubature
cross-covariance of the *same prior*, the pseudo-measurement matrix H_j = (Y Pxz_j)^T, and::

    I_j = H_j^T R^-1 H_j,   i_j = H_j^T R^-1 (nu_j + H_j x)
    Y+ = Y + sum_j I_j,     y+ = y + sum_j i_j          (all landmarks of the epoch summed)

then x+ = (Y+)^-1 y+, P+ = (Y+)^-1 and the prediction runs in covariance form as the CKF's.

Cost, and how it stays O(n^2): by (*), Pxz_j = P[:, a_j] P_aa^-1 Paz_j = P E_j P_aa^-1 Paz_j
(E_j selects the columns a_j), so Y Pxz_j = E_j P_aa^-1 Paz_j *exactly*: H_j is zero outside the
columns of the pose and landmark j, H_j E_j = Paz_j^T P_aa^-1 (2 x 5, the statistical linear
regression of h). Every I_j and i_j therefore lives on the touched block T = [pose, observed
landmarks] (t = 3 + 2 m): Y+ = Y + E_T I_T E_T^T, y+ = y + E_T i_T. Going back to covariance form
uses the push-through (Woodbury) identity, valid for a singular I_T::

    (Y + E I_T E^T)^-1 = P - P_:T M P_T:,   M = (I_t + I_T P_TT)^-1 I_T   (t x t, symmetric)
    x+ = x + P_:T (I_t - M P_TT) i'_T,      i'_T = sum_j E^T H_j^T R^-1 nu_j

(x+ uses the algebraically equal form with the H_j x terms cancelled: (Y+)^-1 (Y x + E I_T E^T x)
= x.) This is the ICKF update exactly, without forming Y: cost O(n t) + O(n^2 t) for the rank-t
downdate (BLAS), about the cost of the CKF's m sequential rank-2 updates. A literal
implementation (Y = inv(P), add, inv back) costs O(n^3) per epoch; the tests check this one
against it. Equivalently, the ICKF update is the covariance-form *batch* update of the stacked
pseudo-linear model z = H x + v, P+ = P - P H^T (H P H^T + R_blk)^-1 H P, where H P H^T =
Paz^T P_aa^-1 Paz replaces the CKF's cubature Pzz - R (the CIF drops the regression residual;
the two agree for a linear h).

Data association (unknown ids) uses, for every candidate landmark, the cubature z_bar and Pzz
above (vectorised over the map), then the shared gated nearest neighbour
(:mod:`lmkf.association`). Known ids use :func:`lmkf.association.associate_known`.

References
----------
I. Arasaratnam and S. Haykin, "Cubature Kalman filters", IEEE TAC 54(6), 2009.
K. P. B. Chandra and D.-W. Gu, "Cubature Kalman filter based localization and mapping",
IFAC World Congress, 2011 (CKF-SLAM).
K. P. B. Chandra, D.-W. Gu and I. Postlethwaite, "Cubature information filter and its
applications", ACC 2011; "Square root cubature information filter", IEEE Sensors J. 13(2), 2013.
M. Greiff, A. Robertsson and K. Berntorp, "Exploiting linear substructure in LRKFs",
arXiv:2009.07571, 2020.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.estimator import Control
from legacy_gaussian.gaussian_map import GaussianMapConfig, GaussianSLAMBase, chol2_inv
from lmkf_gym.lmkf.landmarks import landmark_position
from lmkf_gym.lmkf.validation import check_control
from lmkf_gym.lmkf.vehicle import motion, observe


@dataclass(frozen=True)
class CKFConfig(GaussianMapConfig):
    """CKF-SLAM configuration: the noise it assumes (the :class:`FilterConfig` fields) and
    ``capacity_landmarks`` (:class:`GaussianMapConfig`)."""


@dataclass(frozen=True)
class ICKFConfig(CKFConfig):
    """ICKF-SLAM configuration (same fields as :class:`CKFConfig`)."""


# -- the cubature rule ---------------------------------------------------------------------
def sqrt_and_pinv(P):
    """Square root L (P = L L^T) and its (pseudo-)inverse, for a small symmetric PSD ``P``.

    The lower Cholesky factor (LAPACK dpotrf, inverse by dtrtri) when P is positive definite;
    otherwise (a singular P, e.g. the exactly known initial pose) the eigen-square root
    V sqrt(w) with its pseudo-inverse.
    """
    L, info = dpotrf(P, lower=1, clean=1)
    if info == 0:
        Linv, info = dtrtri(L, lower=1)
        if info == 0:
            return L, Linv
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    tol = max(float(w.max(initial=0.0)), 1e-300) * P.shape[0] * 1e-14
    keep = w > tol
    s = np.sqrt(np.where(keep, w, 0.0))
    L = V * s
    Linv = (V * np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)).T
    return L, Linv


def cubature_points(mean, L):
    """The 2d points mean +- sqrt(d) L e_k, shape (2d, d) (filterpy's spherical_radial_sigmas)."""
    d = mean.shape[0]
    U = math.sqrt(d) * L.T               # row k = sqrt(d) * column k of L
    return np.concatenate([mean + U, mean - U], axis=0)


def _angle_mean(values, centre):
    """Circular mean of angles near ``centre`` (equal weights): wrap(c + mean(wrap(v - c))).

    ``values`` (..., k), ``centre`` broadcastable to values.shape[:-1]."""
    c = np.asarray(centre, dtype=float)
    return wrap_angle(c + np.mean(wrap_angle(values - c[..., None]), axis=-1))


class CKF(GaussianSLAMBase):
    """Cubature Kalman filter SLAM (module docstring). Registered as ``"ckf"``."""

    name = "ckf"
    config_class = CKFConfig

    def __init__(self, config: CKFConfig | None = None):
        super().__init__(config or self.config_class())
        self._sqrt_q = np.sqrt(np.diag(self.Q))
        self._X = np.empty((11, 3))
        self._vv = np.empty(11)
        self._GG = np.empty(11)

    # -- prediction ----------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        check_control(control, dt)
        self._propagate(float(control.speed_mps), float(control.steering_rad), float(dt))
        self.stats.predictions += 1

    def _propagate(self, v: float, G: float, dt: float) -> None:
        m = self.map
        x, P = m.x, m.P
        D = self.config.wheelbase_m
        Lv, Lv_inv = sqrt_and_pinv(P[:3, :3])
        # points over [pose, w] with the block-diagonal factor blockdiag(Lv, sqrt(Q)): rows
        # 0-2 pose +, 3-4 noise +, 5-7 pose -, 8-9 noise -; row 10 is the centre (mean).
        d = 5
        s = math.sqrt(d)
        X, vv, GG = self._X, self._vv, self._GG                    # preallocated (11, 3), (11,)
        X[:] = x[:3]
        sLt = s * Lv.T
        X[:3] += sLt
        X[5:8] -= sLt
        vv.fill(v)
        GG.fill(G)
        dv, dG = s * self._sqrt_q
        vv[3] += dv
        vv[8] -= dv
        GG[4] += dG
        GG[9] -= dG
        Y = motion(X, vv, GG, dt, D)
        centre = Y[10, 2]
        dth = wrap_angle(Y[:10, 2] - centre)                        # heading around the centre
        mdev = dth.sum() / 10.0
        mean = Y[:10].sum(axis=0) / 10.0
        mean[2] = wrap_angle(centre + mdev)
        dY = Y[:10] - mean
        dY[:, 2] = dth - mdev
        Pvv = dY.T @ dY / (2 * d)
        if m.n > 3:
            # C = sum w (X_k - pose) dY_k^T; only the pose points deviate in the pose.
            C = (s * Lv) @ (dY[:3] - dY[5:8]) / (2 * d)            # 3 x 3
            A = (Lv_inv.T @ (Lv_inv @ C)).T                        # (Pvv^-1 C)^T
            Pvm = A @ P[:3, 3:]
            P[:3, 3:] = Pvm
            P[3:, :3] = Pvm.T
        P[:3, :3] = 0.5 * (Pvv + Pvv.T)
        x[:3] = mean

    # -- observation by cubature over [pose, landmark] --------------------------------------
    def _observe_cubature(self, j: int, r: float, b: float):
        """Cubature observation of landmark j: innovation nu (2,) of the detection (r, b),
        Pzz (2x2, with R), B = P_aa^-1 Paz (5x2) and the state index i of the landmark."""
        m = self.map
        x, P = m.x, m.P
        i = m.index(j)
        Paa = np.empty((5, 5))
        Paa[:3, :3] = P[:3, :3]
        Paa[:3, 3:] = P[:3, i:i + 2]
        Paa[3:, :3] = P[i:i + 2, :3]
        Paa[3:, 3:] = P[i:i + 2, i:i + 2]
        L, Linv = sqrt_and_pinv(Paa)
        a_bar = np.concatenate([x[:3], x[i:i + 2]])
        U = math.sqrt(5.0) * L.T
        Xa = np.empty((11, 5))
        Xa[:5] = a_bar + U
        Xa[5:10] = a_bar - U
        Xa[10] = a_bar                                              # the centre
        Z = observe(Xa[:, :3], Xa[:, 3:], self.offset)              # (11, 2)
        zc = Z[10, 1]
        db = wrap_angle(np.append(Z[:10, 1], b) - zc)               # bearings around the centre
        mdev = db[:10].sum() / 10.0
        zr = Z[:10, 0].sum() / 10.0
        dZ = Z[:10].copy()
        dZ[:, 0] -= zr
        dZ[:, 1] = db[:10] - mdev
        nu = np.array([r - zr, db[10] - mdev])                     # [r - r_bar, wrap(b - b_bar)]
        Pzz = dZ.T @ dZ / 10.0 + self.R
        Paz = (Xa[:10] - a_bar).T @ dZ / 10.0
        B = Linv.T @ (Linv @ Paz)
        return nu, 0.5 * (Pzz + Pzz.T), B, i

    def _candidate_innovations(self, r, b):
        m = self.map
        x, P = m.x, m.P
        Lm = m.n_landmarks
        lm = m.landmark_means_view()
        Paa = np.empty((Lm, 5, 5))
        Paa[:, :3, :3] = P[:3, :3]
        Pvl = m.pose_landmark_blocks()                              # (L, 3, 2)
        Paa[:, :3, 3:] = Pvl
        Paa[:, 3:, :3] = np.swapaxes(Pvl, 1, 2)
        Paa[:, 3:, 3:] = m.landmark_blocks()
        try:
            L = np.linalg.cholesky(Paa)
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(Paa)
            L = V * np.sqrt(np.maximum(w, 0.0))[:, None, :]
        mean = np.concatenate([np.broadcast_to(x[:3], (Lm, 3)), lm], axis=1)   # (L, 5)
        U = math.sqrt(5.0) * np.swapaxes(L, 1, 2)                  # (L, 5, 5) rows = columns
        Xa = np.concatenate([mean[:, None] + U, mean[:, None] - U], axis=1)     # (L, 10, 5)
        Z = observe(Xa[..., :3], Xa[..., 3:], self.offset)          # (L, 10, 2)
        centre = observe(x[:3], lm, self.offset)                    # (L, 2)
        zbar = np.stack([Z[..., 0].mean(axis=1), _angle_mean(Z[..., 1], centre[:, 1])], axis=-1)
        dZ = Z - zbar[:, None]
        dZ[..., 1] = wrap_angle(dZ[..., 1])
        S = np.swapaxes(dZ, 1, 2) @ dZ / 10.0 + self.R              # (L, 2, 2)
        nu = np.empty((r.shape[0], Lm, 2))
        nu[..., 0] = r[:, None] - zbar[None, :, 0]
        nu[..., 1] = wrap_angle(b[:, None] - zbar[None, :, 1])
        return nu, S[None]

    def _fuse(self, r, b, index):
        for rr, bb, j in zip(r, b, index):
            self._update_one(float(rr), float(bb), int(j))

    def _update_one(self, r: float, b: float, j: int) -> None:
        m = self.map
        nu, Pzz, B, i = self._observe_cubature(j, r, b)
        x, P = m.x, m.P
        Pxz = P[:, :3] @ B[:3] + P[:, i:i + 2] @ B[3:]             # (*) n x 2
        Lz_inv = chol2_inv(Pzz)
        if Lz_inv is None:                                          # cannot happen with R > 0
            m.check_and_repair()
            self.stats.covariance_repairs += 1
            return
        W1 = Pxz @ Lz_inv.T
        x += W1 @ (Lz_inv @ nu)
        x[2] = wrap_angle(x[2])
        m.downdate(W1)

    # -- augmentation ------------------------------------------------------------------------
    def _augment(self, r, b, ids):
        m = self.map
        first = m.add_landmarks(ids)
        x, P = m.x, m.P
        d = 5
        s = math.sqrt(d)
        Lr = np.sqrt(np.diag(self.R))
        Lv, Lv_inv = sqrt_and_pinv(P[:3, :3])
        X = np.zeros((2 * d, 3))
        X[:] = x[:3]
        X[:3] += s * Lv.T
        X[5:8] -= s * Lv.T
        Wz = np.zeros((2 * d, 2))
        Wz[3:5] = s * np.diag(Lr)
        Wz[8:10] = -s * np.diag(Lr)
        Pv_rows = P[:, :3]
        for k, (rr, bb) in enumerate(zip(r, b)):
            i = m.index(first + k)
            Y = landmark_position(X, rr + Wz[:, 0], bb + Wz[:, 1], self.offset)   # (10, 2)
            l = Y.mean(axis=0)
            dY = Y - l
            Pll = dY.T @ dY / (2 * d)
            C = (s * Lv) @ (dY[:3] - dY[5:8]) / (2 * d)            # Cov[pose, l], 3 x 2
            A = Lv_inv.T @ (Lv_inv @ C)                            # Pvv^-1 C
            x[i:i + 2] = l
            cross = Pv_rows[:i] @ A                                 # (*) i x 2
            P[:i, i:i + 2] = cross
            P[i:i + 2, :i] = cross.T
            P[i:i + 2, i:i + 2] = 0.5 * (Pll + Pll.T)


class ICKF(CKF):
    """Cubature information filter SLAM: batch information update of each epoch (module
    docstring). Registered as ``"ickf"``."""

    name = "ickf"
    config_class = ICKFConfig

    def _fuse(self, r, b, index):
        m = self.map
        Rinv = np.diag(1.0 / np.diag(self.R))
        # the touched block T: pose, then each distinct observed landmark
        distinct = list(dict.fromkeys(int(j) for j in index))
        pos = {j: 3 + 2 * k for k, j in enumerate(distinct)}
        t = 3 + 2 * len(distinct)
        T = np.empty(t, dtype=np.int64)
        T[:3] = (0, 1, 2)
        for j in distinct:
            T[pos[j]] = m.index(j)
            T[pos[j] + 1] = m.index(j) + 1
        I_T = np.zeros((t, t))
        i_T = np.zeros(t)                                           # sum H^T R^-1 nu
        for rr, bb, j in zip(r, b, index):
            nu, _, B, _ = self._observe_cubature(int(j), float(rr), float(bb))  # H_j E_j = B^T
            loc = np.r_[0:3, pos[int(j)]:pos[int(j)] + 2]
            HtRinv = B @ Rinv                                       # 5 x 2
            I_T[np.ix_(loc, loc)] += HtRinv @ B.T
            i_T[loc] += HtRinv @ nu
        x, P = m.x, m.P
        Wt = P[:, T]                                                # n x t
        P_TT = Wt[T]
        M = np.linalg.solve(np.eye(t) + I_T @ P_TT, I_T)
        M = 0.5 * (M + M.T)
        x += Wt @ (i_T - M @ (P_TT @ i_T))
        x[2] = wrap_angle(x[2])
        # M is symmetric PSD (rank <= 2 m): M = F F^T, so the downdate W M W^T = (W F)(W F)^T
        # is exactly symmetric in floating point.
        w, V = np.linalg.eigh(M)
        F = V * np.sqrt(np.maximum(w, 0.0))
        m.downdate(Wt @ F)

    def information(self):
        """The information pair (Y, y) = (P^-1, P^-1 x), formed densely (O(n^3); inspection)."""
        P = self.map.P
        Y = np.linalg.inv(P)
        return Y, Y @ self.map.x
