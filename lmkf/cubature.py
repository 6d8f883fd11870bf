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
columns of the pose and landmark j, H_j E_j = B_j^T with B_j = P_aa^-1 Paz_j (5 x 2, the
statistical linear regression of h). The information sums are then the information form of
the stacked pseudo-linear model z = H x + v of the epoch (H = [H_1; ...; H_m],
R_blk = blockdiag(R, ..., R)), whose covariance form is the *batch* Kalman update (the matrix
inversion lemma, exact)::

    P H^T = [P[:, a_1] B_1, ..., P[:, a_m] B_m]                  (n x 2m, O(n m))
    S = H P H^T + R_blk,  block (j, k) = B_j^T P[a_j, a_k] B_k,  S = L L^T (Cholesky)
    V = P H^T L^-T,  x+ = x + V L^-1 nu,  P+ = P - V V^T         (rank 2m, BLAS: O(n^2 m))

with nu the stacked cubature innovations of the prior. This is the ICKF update without forming
Y: about the cost of the CKF's m sequential rank-2 updates, where a literal implementation
(Y = inv(P), add, inv back) costs O(n^3) per epoch; the tests check it against the literal one.
S is symmetric positive definite (R > 0), so its Cholesky factor exists and the downdate
V V^T is exactly symmetric; the earlier push-through form, (Y + E I_T E^T)^-1 =
P - P_:T (I + I_T P_TT)^-1 I_T P_T:, solved a non-symmetric system whose condition number
reaches 1e15 with a precise sensor (R^-1 = 1e12) and lost positive semi-definiteness there.
Here H P H^T = Paz^T P_aa^-1 Paz replaces the CKF's cubature Pzz - R (the CIF drops the
regression residual; the two agree for a linear h).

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
from operator import mul as _mul

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri, dtrtrs

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.estimator import Control
from lmkf_gym.lmkf.gaussian_map import (GaussianMapConfig, GaussianSLAMBase, all_finite as _all_finite,
                               checked_control, chol2_inv, raise_overflow)
from lmkf_gym.lmkf.landmarks import landmark_position
from lmkf_gym.lmkf.vehicle import observe
from lmkf_gym.lmkf.whitened_update import whiten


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


_SQRT5 = math.sqrt(5.0)


def _wrap(a: float) -> float:
    """Scalar :func:`lmkf.angles.wrap_angle` (same formula, Python floats)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _chol3(p00, p01, p02, p11, p12, p22):
    """Lower Cholesky factor (l00, l10, l11, l20, l21, l22) of a 3x3 SPD matrix, or None."""
    if not p00 > 0.0:
        return None
    l00 = math.sqrt(p00)
    l10, l20 = p01 / l00, p02 / l00
    d = p11 - l10 * l10
    if not d > 0.0:
        return None
    l11 = math.sqrt(d)
    l21 = (p12 - l20 * l10) / l11
    d = p22 - l20 * l20 - l21 * l21
    if not d > 0.0:
        return None
    return l00, l10, l11, l20, l21, math.sqrt(d)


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
    label = "CKF"
    config_class = CKFConfig
    map_fixed_in_predict = True

    def __init__(self, config: CKFConfig | None = None):
        super().__init__(config or self.config_class())
        self._sqrt_qv = float(self.config.sigma_v_mps)
        self._sqrt_qG = float(self.config.sigma_G_rad)
        self._D = float(self.config.wheelbase_m)

    # -- prediction ----------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        v, G = checked_control(control, dt)
        self._propagate(v, G, float(dt))
        self.stats.predictions += 1

    def _propagate(self, v: float, G: float, dt: float) -> None:
        """The cubature prediction on the pending pose (Python floats; module docstring), with
        Pvm <- A Pvm folded into the pose-row transform M (:mod:`lmkf.gaussian_map`)."""
        m = self.map
        m.begin_pending()
        px, py, th = m.pv
        p00, p01, p02, p11, p12, p22 = m.pvv
        D = self._D
        s = _SQRT5
        L = _chol3(p00, p01, p02, p11, p12, p22)
        if L is None:                 # singular Pvv (e.g. the exactly known initial pose)
            Lv, Lv_inv = sqrt_and_pinv(np.array(m.pvv)[[0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(3, 3))
            cols = (s * Lv.T).tolist()
        else:
            l00, l10, l11, l20, l21, l22 = L
            cols = ((s * l00, s * l10, s * l20), (0.0, s * l11, s * l21), (0.0, 0.0, s * l22))
        # points over [pose, w] with the factor blockdiag(Lv, sqrt(Q)): 0-2 pose +, 3-4 noise +,
        # 5-7 pose -, 8-9 noise -. Their headings are kept as deviations T from the centre
        # point's, f(pose, v, G)[2] = theta + v dt sin(G) / D, in closed form (wrapped if needed).
        dv, dG = s * self._sqrt_qv, s * self._sqrt_qG
        sg = math.sin(G) / D
        vdt = v * dt
        a = th + G
        ca, sa = math.cos(a), math.sin(a)
        cos, sin = math.cos, math.sin
        X, Y, T = [], [], []
        for sign in (1.0, -1.0):
            for cx, cy, ct in cols:
                e = sign * ct
                X.append(px + sign * cx + vdt * cos(a + e))
                Y.append(py + sign * cy + vdt * sin(a + e))
                T.append(e)
            vk = (v + sign * dv) * dt
            X.append(px + vk * ca)
            Y.append(py + vk * sa)
            T.append((vk - vdt) * sg)
            Gk = G + sign * dG
            X.append(px + vdt * cos(th + Gk))
            Y.append(py + vdt * sin(th + Gk))
            T.append(vdt * (sin(Gk) - sin(G)) / D)
        T = [t if -math.pi <= t < math.pi else _wrap(t) for t in T]
        centre = _wrap(th + vdt * sg)
        mdev = sum(T) / 10.0
        mx = sum(X) / 10.0
        my = sum(Y) / 10.0
        dX = [q - mx for q in X]
        dY = [q - my for q in Y]
        dT = [q - mdev for q in T]
        n00 = sum(map(_mul, dX, dX)) / 10.0
        n01 = sum(map(_mul, dX, dY)) / 10.0
        n02 = sum(map(_mul, dX, dT)) / 10.0
        n11 = sum(map(_mul, dY, dY)) / 10.0
        n12 = sum(map(_mul, dY, dT)) / 10.0
        n22 = sum(map(_mul, dT, dT)) / 10.0
        mth = _wrap(centre + mdev)
        if not _all_finite(n00, n01, n02, n11, n12, n22, mx, my, mth):
            raise_overflow(self.name, v, dt)
        if m.n > 3:
            # A = (Pvv^-1 C)^T, C = sum w (X_k - pose) dY_k^T = (s Lv) Delta / 10 with
            # Delta = dY[0:3] - dY[5:8] (only the pose points deviate in the pose)
            Delta = [(X[k] - X[5 + k], Y[k] - Y[5 + k], T[k] - T[5 + k]) for k in range(3)]
            if L is None:
                C = (s * Lv) @ np.array(Delta) / 10.0
                A = (Lv_inv.T @ (Lv_inv @ C)).T.tolist()
            else:
                # A = (s / 10) Delta^T L^-1: solve b L = delta for each row delta of Delta^T
                A = []
                for k in range(3):
                    d0, d1, d2 = Delta[0][k], Delta[1][k], Delta[2][k]
                    b2 = d2 / l22
                    b1 = (d1 - b2 * l21) / l11
                    b0 = (d0 - b1 * l10 - b2 * l20) / l00
                    A.append((s * b0 / 10.0, s * b1 / 10.0, s * b2 / 10.0))
            M = m.M
            Mn = [A[i][0] * M[j] + A[i][1] * M[3 + j] + A[i][2] * M[6 + j]
                  for i in range(3) for j in range(3)]
            if not _all_finite(*Mn):
                raise_overflow(self.name, v, dt)
            m.M = Mn
        m.pv = [mx, my, mth]
        m.pvv = [n00, n01, n02, n11, n12, n22]

    # -- observation by cubature over [pose, landmark] --------------------------------------
    def _observe_cubature(self, j: int, r: float, b: float):
        """Cubature observation of landmark j: innovation nu (2,) of the detection (r, b),
        Pzz (2x2, with R), B = P_aa^-1 Paz (5x2) and the state index i of the landmark; None
        when they are not finite (a landmark estimate at the sensor: an infinite bearing
        spread)."""
        m = self.map
        x, P = m.x, m.P
        i = m.index(j)
        Paa = np.empty((5, 5))
        Paa[:3, :3] = P[:3, :3]
        Paa[:3, 3:] = P[:3, i:i + 2]
        Paa[3:, :3] = P[i:i + 2, :3]
        Paa[3:, 3:] = P[i:i + 2, i:i + 2]
        if not np.isfinite(Paa).all():
            return None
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
        if not (np.isfinite(B).all() and np.isfinite(Pzz).all() and math.isfinite(nu.sum())):
            return None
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
        used = 0
        for rr, bb, j in zip(r.tolist(), b.tolist(), index.tolist()):
            used += self._update_one(rr, bb, j)
        return len(index) - used

    def _update_one(self, r: float, b: float, j: int) -> bool:
        """Sequential CKF update with landmark j (module docstring); False if dropped."""
        m = self.map
        obs = self._observe_cubature(j, r, b)
        if obs is None:
            return False
        nu, Pzz, B, i = obs
        x, P = m.x, m.P
        Wt = B.T @ P[(0, 1, 2, i, i + 1), :]                       # Pxz^T by (*), 2 x n
        s00, s01, s11 = Pzz.item(0, 0), Pzz.item(0, 1), Pzz.item(1, 1)
        det = s00 * s11 - s01 * s01
        if not (s00 > 0.0 and det > 0.0 and math.isfinite(det)):   # cannot happen with R > 0
            return False
        # Pzz = L L^T; V^T = L^-1 Pxz^T; x += V L^-1 nu; P -= V V^T
        self._record_innovation(nu, ((s00, s01), (s01, s11)))
        g0, g1, _ = whiten(s00, s01, s11, det, nu.item(0), nu.item(1), Wt)
        x += g0 * Wt[0] + g1 * Wt[1]
        x[2] = _wrap(x.item(2))
        m.downdate(Wt.T)
        return True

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
    label = "ICKF"
    config_class = ICKFConfig

    def _fuse(self, r, b, index):
        m = self.map
        # every pseudo-measurement from the same prior (the information sums of the epoch)
        obs = [self._observe_cubature(int(j), float(rr), float(bb)) for rr, bb, j in zip(r, b, index)]
        obs = [o for o in obs if o is not None]
        n_bad = len(index) - len(obs)
        if not obs:
            return n_bad
        x, P = m.x, m.P
        k = len(obs)
        rows = [(0, 1, 2, i, i + 1) for _, _, _, i in obs]
        Wt = np.empty((2 * k, m.n))                                 # (P H^T)^T, H_q = B_q^T E_q
        for q, (_, _, B, _) in enumerate(obs):
            Wt[2 * q:2 * q + 2] = B.T @ P[rows[q], :]
        S = np.empty((2 * k, 2 * k))                                # H P H^T + R_blk
        for p, (_, _, B, _) in enumerate(obs):
            S[:, 2 * p:2 * p + 2] = Wt[:, rows[p]] @ B
        S = 0.5 * (S + S.T)
        S[np.arange(0, 2 * k, 2), np.arange(0, 2 * k, 2)] += self.R[0, 0]
        S[np.arange(1, 2 * k, 2), np.arange(1, 2 * k, 2)] += self.R[1, 1]
        L, info = dpotrf(S, lower=1, clean=1)
        if info != 0 or not np.isfinite(L).all():    # P lost PSD: repair, and drop the epoch
            m.check_and_repair(floor=0.0)
            self.stats.covariance_repairs += 1
            return len(index)
        nu = np.concatenate([o[0] for o in obs])
        self._record_innovation(nu, S)                              # the epoch's joint S
        Vt, _ = dtrtrs(L, Wt, lower=1)                              # L^-1 (P H^T)^T
        g, _ = dtrtrs(L, nu, lower=1)
        x += Vt.T @ g
        x[2] = wrap_angle(x[2])
        m.downdate(np.asfortranarray(Vt.T))                         # P -= P H^T S^-1 H P
        return n_bad

    def information(self):
        """The information pair (Y, y) = (P^-1, P^-1 x), formed densely (O(n^3); inspection)."""
        P = self.map.P
        Y = np.linalg.inv(P)
        return Y, Y @ self.map.x
