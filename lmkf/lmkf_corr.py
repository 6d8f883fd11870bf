r"""A consistent LMKF that keeps the model linear: ``lmkf_corr`` (beyond the paper).

Algorithm 1 (:mod:`lmkf.lmkf_filter`) is overconfident as sigma_theta grows, for two reasons
this filter removes while every model stays linear in the state.

(a) The compass error is shared
-------------------------------
The compass reading of step k, theta_bar = theta + e with e ~ N(0, sigma_theta^2), converts
*every* detection of the epoch (eq. 14) and drives the motion step that follows (eq. 4), but
Algorithm 1 adds sigma_theta^2 to each of them as if the errors were independent. Here e is
carried as a nuisance state for the epoch: the state becomes [x; e] with prior
Cov(x, e) = c = 0, Var(e) = s_ee = sigma_theta^2, e_hat = 0. Each converted measurement is

    zeta_i = (l_i - p) + J_i e + v_i,                                               (A1)

with J_i = d zeta_i / d theta = dR(theta)/dtheta o + r_i [-sin, cos](theta + phi_i) (the
lever-arm term included) and v_i the part of the error not explained by e (range and bearing
noise), Cov(v_i) = R_i^v. Sequential KF updates on [x; e] with H_aug = [H^i, J_i]::

    W   = P H^T + c J^T        (n x 2: P[:, l] - P[:, p] + c J^T)
    w_e = c^T H^T + s_ee J^T   (1 x 2: c_l - c_p + s_ee J^T)
    S   = H W + J w_e + R^v,   nu = zeta_i - (l_hat_i - p_hat) - J_i e_hat
    x  += W S^-1 nu,  e_hat += w_e S^-1 nu
    P  -= W S^-1 W^T,  c -= W S^-1 w_e^T,  s_ee -= w_e S^-1 w_e^T                   (A2)

(P -= ... is the same O(n^2) in-place rank-2 update as LMKF; c and s_ee cost O(n)). A new
landmark l = p + zeta - J e - v is appended with its exact cross-covariances, including with e.

The motion step of the same step k uses the same e (eq. 4): to first order,
p' = p + u_k - g_2 e - G_k [n_v, n_G]^T with g_2 = v_bar dt [-sin a, cos a] the second column
of G_k (eq. 9), so::

    p_hat' = p_hat + u_k - g_2 e_hat
    P_{p,*} -= g_2 c^T,  P_{*,p} -= c g_2^T,  P_pp += s_ee g_2 g_2^T + G_k diag(sigma_v^2, sigma_G^2) G_k^T

(O(n)); then e is marginalised out (its row and column dropped: the next compass reading has
an independent error). Steps without an observation epoch use LMKF's prediction unchanged,
Q = diag(sigma_v^2, sigma_G^2 + sigma_theta^2) (sigma_G^2 only with G in the model, as in
LMKF). This equals the batch update of the epoch with
the correlated R (R_ij = sigma_theta^2 J_i J_j^T off the diagonal) and its cross-covariance with
the motion noise, computed sequentially.

(b) Debiased converted measurements, covariance at the predicted geometry
--------------------------------------------------------------------------
For Gaussian angle noise w ~ N(0, sigma^2), E[cos(alpha + w)] = exp(-sigma^2/2) cos(alpha), so
r_bar [cos, sin](theta_bar + phi_bar) is biased toward the sensor by about r sigma^2 / 2,
sigma^2 = sigma_phi^2 + sigma_theta^2. The unbiased converted measurement (Mo et al. 1998;
Duan et al. 2004 with the lever arm term) is::

    zeta_i = R(theta_bar) o / lambda_theta + r_bar [cos, sin](theta_bar + phi_bar) / lambda,
    lambda_theta = exp(-sigma_theta^2 / 2),  lambda = exp(-(sigma_theta^2 + sigma_phi^2) / 2)

whose mean is exactly R(theta) o + r [cos, sin](theta + phi) = l_i - p. Its covariance follows
in closed form from E[cos(a + w1) cos(b + w2)] = (cos(a - b) e^{-Var(w1 - w2)/2} +
cos(a + b) e^{-Var(w1 + w2)/2}) / 2 and the like (:func:`polar_moment`), with
E[r_bar^2] = r^2 + sigma_r^2. By Stein's lemma E[(zeta_i - l_i + p) e] = sigma_theta^2 J_i
*exactly* (the debiasing factors cancel), so J_i of (A1) is the linear regression of the error
on e and R^v_i = Cov(zeta_i) - sigma_theta^2 J_i J_i^T is the covariance of a residual that is
zero-mean and uncorrelated with e. Both are evaluated at the *predicted* geometry
(r_hat, alpha_hat from l_hat_i - p_hat - R(theta_bar) o), not at the noisy measured angle, so
the covariance does not correlate with the measurement error (Lerro and Bar-Shalom 1993).
Cross-terms between v_i and v_j of one epoch (second order in sigma_theta^2) are neglected.

A new landmark has no predicted geometry and no prior: it is initialised with the moments of
its posterior under a flat prior, i.e. with the measured values fixed and the true angle
alpha = alpha_bar - w, w = e + n_phi, and range r = r_bar - n_r random::

    l - p = m - J_b e + v_b,   m = lambda_theta R(theta_bar) o + lambda r_bar u(alpha_bar),
    J_b = lambda_theta dR/dtheta(theta_bar) o + lambda r_bar [-sin, cos](alpha_bar),
    Cov(v_b) = E[(l - p)(l - p)^T] - m m^T - sigma_theta^2 J_b J_b^T

(second moments again by :func:`polar_moment`, now about the measured angles). Its mean is
pulled *toward* the sensor by lambda (the banana-shaped posterior's centroid), the opposite of
the debiased likelihood used in updates. Measured here (30 seeds, one lap, sigma_theta =
sigma_G = 5 deg), initialising from the debiased measurement with its covariance at the
measured angle instead left a forward bias and a mean NEES of 3.5; this initialisation gives 2.2.

The motion input is debiased the same way: u_k / exp(-(sigma_theta^2 + sigma_G^2) / 2)
(``debias_motion``), since its direction carries the same kind of Gaussian angle error.

Association uses the marginal covariance Cov(zeta_i) at the measured geometry and the shared
gated nearest neighbour (:mod:`lmkf.association`), as LMKF does.

References
----------
D. Lerro and Y. Bar-Shalom, "Tracking with debiased consistent converted measurements versus
EKF", IEEE Trans. AES 29(3), 1993. L. Mo, X. Song, Y. Zhou, Z. Sun, Y. Bar-Shalom, "Unbiased
converted measurements for tracking", IEEE Trans. AES 34(3), 1998. Z. Duan, C. Han, X. R. Li,
"Comments on 'Unbiased converted measurements for tracking'", IEEE Trans. AES 40(4), 2004.
Y. Bar-Shalom, X. R. Li, T. Kirubarajan, "Estimation with Applications to Tracking and
Navigation", 2001 (Sec. 5.4, consistency; Sec. 8.2, correlated noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import blas

from lmkf_gym.lmkf.association import NEW
from lmkf_gym.lmkf.blas_threads import single_threaded
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.lmkf_filter import STIFF_CONDITION, LMKF, LMKFConfig, _need_heading, _wrap
from lmkf_gym.lmkf.validation import MAX_STEP_M, begin_update, check_control, check_step_length
from lmkf_gym.lmkf.whitened_update import whiten

_dsyrk = blas.dsyrk


@dataclass(frozen=True)
class LMKFCorrConfig(LMKFConfig):
    """Configuration of :class:`LMKFCorrelated` (LMKF's fields plus the two fixes, each of
    which can be switched off for ablation).

    Attributes
    ----------
    compass_nuisance : carry the epoch's compass error as a nuisance state (fix a).
    debias_measurements : unbiased converted measurements, covariance at the predicted
        geometry (fix b).
    debias_motion : divide u_k by exp(-(sigma_theta^2 + sigma_G^2) / 2) (sigma_G^2 only
        with G in the model).
    """

    compass_nuisance: bool = True
    debias_measurements: bool = True
    debias_motion: bool = True

    def __post_init__(self):
        super().__post_init__()
        for name in ("compass_nuisance", "debias_measurements", "debias_motion"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{type(self).__name__}.{name} must be True or False, "
                                 f"got {getattr(self, name)!r}")


def polar_moment(g1, g2, var_minus, var_plus):
    """E[u(g1 + w1) u(g2 + w2)^T] with u(a) = [cos a, sin a] and jointly Gaussian zero-mean
    angle errors, Var(w1 - w2) = ``var_minus``, Var(w1 + w2) = ``var_plus``. Shape (..., 2, 2).
    """
    em, ep = math.exp(-0.5 * var_minus), math.exp(-0.5 * var_plus)
    d, s = g1 - g2, g1 + g2
    cd, sd, cs, ss = np.cos(d) * em, np.sin(d) * em, np.cos(s) * ep, np.sin(s) * ep
    out = np.empty(np.shape(d) + (2, 2))
    out[..., 0, 0] = 0.5 * (cd + cs)
    out[..., 1, 1] = 0.5 * (cd - cs)
    out[..., 0, 1] = 0.5 * (ss - sd)
    out[..., 1, 0] = 0.5 * (ss + sd)
    return out


def _psd2(M):
    """Symmetric (k, 2, 2) noise covariances with eigenvalues clipped at 0 (closed form).

    R^v = Cov(zeta) - sigma_theta^2 J J^T and the second-moment differences of fix (b) are
    differences of nearly equal numbers when sigma_r and sigma_phi are tiny against r: their
    round-off (about eps r^2) can make them indefinite, and a new landmark's block carries R^v
    as its Schur complement in the whole covariance."""
    a, b, c = M[:, 0, 0], 0.5 * (M[:, 0, 1] + M[:, 1, 0]), M[:, 1, 1]
    half = 0.5 * (a + c)
    rad = np.hypot(0.5 * (a - c), b)
    if not np.any(half - rad < 0):
        return M
    lo, hi = np.maximum(half - rad, 0.0), np.maximum(half + rad, 0.0)
    # eigenvector of the larger eigenvalue: angle t with tan 2t = 2b / (a - c)
    t = 0.5 * np.arctan2(2.0 * b, a - c)
    ct, st = np.cos(t), np.sin(t)
    out = np.empty_like(M)
    out[:, 0, 0] = hi * ct * ct + lo * st * st
    out[:, 1, 1] = hi * st * st + lo * ct * ct
    out[:, 0, 1] = out[:, 1, 0] = (hi - lo) * ct * st
    return out


class LMKFCorrelated(LMKF):
    """Consistent LMKF: compass error as an epoch nuisance state, debiased conversions.

    See the module docstring for the derivation. Same interface, state and cost as
    :class:`lmkf.lmkf_filter.LMKF` (plus O(n) per epoch).
    """

    name = "lmkf_corr"
    label = "LMKF-corr"
    config_class = LMKFCorrConfig

    def __init__(self, config: LMKFCorrConfig | None = None):
        super().__init__(config)
        c = self.config
        self._nuis = c.compass_nuisance
        self._debias = c.debias_measurements
        self._lam_t = math.exp(-0.5 * self._var_theta) if self._debias else 1.0
        self._lam = math.exp(-0.5 * (self._var_theta + self._var_phi)) if self._debias else 1.0
        self._lam_m = (math.exp(-0.5 * (self._var_theta + self._var_G))
                       if c.debias_motion else 1.0)
        self._e_on = False
        self._c = np.zeros(2)
        self._see = 0.0
        self._ehat = 0.0

    # -- measurement model --------------------------------------------------------------
    def _zeta(self, r, b, theta):
        """Converted (and, with ``debias_measurements``, unbiased) measurements (m, 2)."""
        a = theta + b
        z = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1) / self._lam
        if self._has_offset:
            ox, oy = self._offset
            ct, st = math.cos(theta), math.sin(theta)
            z += np.array([ct * ox - st * oy, st * ox + ct * oy]) / self._lam_t
        return z

    def _noise_model(self, r, alpha, theta):
        """J (m, 2), R^v (m, 2, 2) and Cov(zeta) (m, 2, 2) at geometry (range r, angle alpha)."""
        vr, vp, vt = self._var_r, self._var_phi, self._var_theta
        ca, sa = np.cos(alpha), np.sin(alpha)
        jp = np.stack([-r * sa, r * ca], axis=-1)
        ox, oy = self._offset
        ct, st = math.cos(theta), math.sin(theta)
        lx, ly = ct * ox - st * oy, st * ox + ct * oy
        J = jp + np.array([-ly, lx])                            # d zeta / d theta
        if self._debias:
            # exact covariance of the unbiased conversion (module docstring, fix b)
            gB = alpha
            m = np.stack([r * ca, r * sa], axis=-1)
            second = ((r * r + vr)[:, None, None] / self._lam ** 2
                      * polar_moment(gB, gB, 0.0, 4.0 * (vt + vp)))
            if self._has_offset:
                rho = math.hypot(ox, oy)
                gA = np.full_like(alpha, theta + math.atan2(oy, ox))
                AA = rho * rho / self._lam_t ** 2 * polar_moment(gA, gA, 0.0, 4.0 * vt)
                AB = ((rho * r / (self._lam_t * self._lam))[:, None, None]
                      * polar_moment(gA, gB, vp, 4.0 * vt + vp))
                second = second + AA + AB + np.swapaxes(AB, 1, 2)
                m = m + np.array([lx, ly])
            cov = second - m[:, :, None] * m[:, None, :]
        else:
            jr = np.stack([ca, sa], axis=-1)
            cov = (vr * jr[:, :, None] * jr[:, None, :] + vp * jp[:, :, None] * jp[:, None, :]
                   + vt * J[:, :, None] * J[:, None, :])
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        if self._nuis:
            Rv = cov - vt * J[:, :, None] * J[:, None, :]
        else:
            Rv = cov
            J = np.zeros_like(J)
        return J, _psd2(Rv), cov

    def _init_model(self, r, alpha, theta):
        """Moments of a new landmark, l - p = m - J_b e + v_b, from one detection.

        With ``debias_measurements``: the posterior moments under a flat prior on the landmark
        (module docstring): m = lambda_theta R(theta_bar) o + lambda r_bar u(alpha_bar), the
        exact second moments about it, J_b = Cov(l - p, -e) / sigma_theta^2. Otherwise the
        first-order conversion of LMKF. Returns (m (k, 2), J (k, 2), R^v (k, 2, 2)).
        """
        if not self._debias:
            a = alpha
            m = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
            if self._has_offset:
                ox, oy = self._offset
                ct, st = math.cos(theta), math.sin(theta)
                m = m + np.array([ct * ox - st * oy, st * ox + ct * oy])
            J, Rv, _ = self._noise_model(r, alpha, theta)
            return m, J, Rv
        vr, vp, vt = self._var_r, self._var_phi, self._var_theta
        lam, lam_t = math.exp(-0.5 * (vt + vp)), math.exp(-0.5 * vt)
        ca, sa = np.cos(alpha), np.sin(alpha)
        m = lam * np.stack([r * ca, r * sa], axis=-1)
        J = lam * np.stack([-r * sa, r * ca], axis=-1)
        second = (r * r + vr)[:, None, None] * polar_moment(alpha, alpha, 0.0, 4.0 * (vt + vp))
        if self._has_offset:
            ox, oy = self._offset
            ct, st = math.cos(theta), math.sin(theta)
            rho = math.hypot(ox, oy)
            gA = np.full_like(alpha, theta + math.atan2(oy, ox))
            m = m + lam_t * np.array([ct * ox - st * oy, st * ox + ct * oy])
            J = J + lam_t * np.array([-(st * ox + ct * oy), ct * ox - st * oy])
            AA = rho * rho * polar_moment(gA, gA, 0.0, 4.0 * vt)
            AB = (rho * r)[:, None, None] * polar_moment(gA, alpha, vp, 4.0 * vt + vp)
            second = second + AA + AB + np.swapaxes(AB, 1, 2)
        cov = second - m[:, :, None] * m[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        if self._nuis:
            return m, J, _psd2(cov - vt * J[:, :, None] * J[:, None, :])
        return m, np.zeros_like(J), _psd2(cov)

    # -- the two verbs --------------------------------------------------------------------
    def update(self, detections: Detections) -> None:
        """One epoch: nuisance compass error, sequential updates (A2), new landmarks."""
        with single_threaded():   # rank-2 BLAS updates: a thread pool only slows them down
            self._update_epoch(detections)

    def _update_epoch(self, detections: Detections) -> None:
        self._flush()
        r, b, ids = begin_update(self, detections)
        self._e_on = False
        if r.shape[0] == 0:
            return
        theta = _wrap(_need_heading(detections.heading_rad, "Detections.heading_rad"))
        self._theta = theta
        self._peak = float(self._P.diagonal().max())      # the epoch's largest prior variance
        zeta = self._zeta(r, b, theta)
        if self.config.known_association and bool(np.all(ids >= 0)):
            cov_m = None                                      # no nearest neighbour needed
        else:
            _, _, cov_m = self._noise_model(r, theta + b, theta)   # measured geometry
        decisions = self._associate(zeta, cov_m, ids)
        self._c = np.zeros(self._n)
        self._see = self._var_theta if self._nuis else 0.0
        self._ehat = 0.0
        matched = np.flatnonzero(decisions >= 0)
        if matched.size:
            # predicted geometry of the matched landmarks (prior of the epoch)
            idx = 2 + 2 * decisions[matched]
            x = self._x
            ox, oy = self._offset
            ct, st = math.cos(theta), math.sin(theta)
            sx = x[0] + ct * ox - st * oy
            sy = x[1] + st * ox + ct * oy
            dx, dy = x[idx] - sx, x[idx + 1] - sy
            J_p, Rv_p, _ = self._noise_model(np.hypot(dx, dy), np.arctan2(dy, dx), theta)
            for q, i in enumerate(matched):
                self._update_corr(int(decisions[i]), zeta[i], J_p[q], Rv_p[q])
        self.stats.associations_rejected += int(np.sum(decisions < NEW))
        new = np.flatnonzero(decisions == NEW).tolist()
        if new:
            add, later = self._split_new(new, ids)
            add = np.array(add)
            m, J_n, Rv_n = self._init_model(r[add], theta + b[add], theta)
            self._add_new_corr(m, J_n, Rv_n, ids[add])
            for i in later:   # the same new id twice in one epoch: an update after adding it
                self._update_predicted(self._id_to_index[int(ids[i])], zeta[i])
        self._e_on = self._nuis
        self._check_health()
        self._P[0, 1] = self._P[1, 0]            # keep the robot block in full

    def predict(self, control: Control, dt: float) -> None:
        """LMKF's prediction with a debiased u_k; after an epoch, the e-coupled step then
        marginalisation of e (module docstring)."""
        v, G = control.speed_mps, control.steering_rad
        if not (math.isfinite(v) and math.isfinite(G) and math.isfinite(dt) and dt > 0
                and abs(v) * dt <= MAX_STEP_M):
            check_control(control, dt)          # raises, naming the field
            check_step_length(v, dt)
        self._theta = _wrap(_need_heading(control.heading_rad, "Control.heading_rad"))
        a = self._theta + G if self._use_G else self._theta
        ca, sa = math.cos(a), math.sin(a)
        vdt = v * dt
        qv = self._var_v * dt * dt
        var_psi = self._var_psi
        if self._e_on:
            self._flush()
            x, P, c = self._x, self._P, self._c
            var_psi = self._var_psi - self._var_theta       # the compass part is carried by e
            g2 = np.array([-vdt * sa, vdt * ca])
            x[0] -= g2[0] * self._ehat
            x[1] -= g2[1] * self._ehat
            # p' = p - g2 e: column p of every row (lower triangle) and the robot block's rows
            P[:, 0:2] -= np.outer(c, g2)
            P[1, 0] -= g2[1] * c[0]
            P[0, 0] -= g2[0] * c[0]
            P[1, 1] -= g2[1] * c[1]
            P[0, 0] += self._see * g2[0] * g2[0]
            P[1, 0] += self._see * g2[1] * g2[0]
            P[1, 1] += self._see * g2[1] * g2[1]
            P[0, 1] = P[1, 0]
            self._e_on = False                              # e is marginalised out
        qp = var_psi * vdt * vdt
        step = vdt / self._lam_m                            # debiased u_k
        self._dx += step * ca
        self._dy += step * sa
        self._d00 += qv * ca * ca + qp * sa * sa
        self._d01 += (qv - qp) * ca * sa
        self._d11 += qv * sa * sa + qp * ca * ca
        self._pending = True
        self.stats.predictions += 1

    # -- internals ----------------------------------------------------------------------------
    def _innovation_cov_corr(self, li, j0, j1, d0, d1, we0, we1, R):
        """S = H P H^T + d J^T + J w_e^T + R^v (d = c_l - c_p), as (s00, s01, s11)."""
        s00, s01, s11 = self._innovation_cov(li, R)
        return (s00 + d0 * j0 + j0 * we0,
                s01 + 0.5 * (d0 * j1 + j0 * we1 + d1 * j0 + j1 * we0),
                s11 + d1 * j1 + j1 * we1)

    def _update_corr(self, j, zeta, J, Rv) -> None:
        """Sequential update (A2) on [x; e], in place: O(n^2) for P, O(n) for c.

        ``zeta`` (2,), ``J`` (2,) and ``Rv`` (2, 2): arrays or sequences.
        """
        li = 2 + 2 * j
        j0, j1 = float(J[0]), float(J[1])
        R = np.asarray(Rv, dtype=float).reshape(-1).tolist()
        c, see = self._c, self._see
        d0, d1 = c.item(li) - c.item(0), c.item(li + 1) - c.item(1)     # c^T H^T
        we0, we1 = d0 + see * j0, d1 + see * j1                         # + s_ee J^T
        s00, s01, s11 = self._innovation_cov_corr(li, j0, j1, d0, d1, we0, we1, R)
        det = s00 * s11 - s01 * s01
        if not (s00 > 0 and det > 0 and math.isfinite(det)):
            self._repair()
            s00, s01, s11 = self._innovation_cov_corr(li, j0, j1, d0, d1, we0, we1, R)
            det = s00 * s11 - s01 * s01
            if not (s00 > 0 and det > 0 and math.isfinite(det)):
                self.stats.detections_dropped += 1
                return
        tr = s00 + s11
        if tr * tr > STIFF_CONDITION * det:      # ill-conditioned S: check the whole P after the epoch
            self._stiff = True
        P, x = self._P, self._x
        Wt = self._gain_rows(li)
        Wt[0] += j0 * c                                 # (P H^T + c J^T)^T
        Wt[1] += j1 * c
        xi = x.item
        nu0 = zeta[0] - (xi(li) - xi(0)) - j0 * self._ehat
        nu1 = zeta[1] - (xi(li + 1) - xi(1)) - j1 * self._ehat
        self._record_innovation((nu0, nu1), ((s00, s01), (s01, s11)))
        g0, g1, (l00, l10, l11) = whiten(s00, s01, s11, det, nu0, nu1, Wt)
        ve0 = we0 / l00
        ve1 = (we1 - l10 * ve0) / l11
        x += g0 * Wt[0] + g1 * Wt[1]
        self._ehat += ve0 * g0 + ve1 * g1
        c -= ve0 * Wt[0] + ve1 * Wt[1]
        self._see = see - (ve0 * ve0 + ve1 * ve1)
        _dsyrk(-1.0, Wt.T, beta=1.0, c=P.T, lower=0, overwrite_c=1)
        self.stats.detections_used += 1

    def _split_new(self, new, ids):
        """New detections to append, and repeats of a new known id within the epoch."""
        if not self.config.known_association:
            return list(new), []
        first, add, later = set(), [], []
        for i in new:
            tid = int(ids[i])
            if tid >= 0 and tid in first:
                later.append(i)
                continue
            first.add(tid)
            add.append(i)
        return add, later

    def _update_predicted(self, j, zeta) -> None:
        """Update with landmark j, the noise model at its predicted geometry."""
        x = self._x
        li = 2 + 2 * j
        ox, oy = self._offset
        ct, st = math.cos(self._theta), math.sin(self._theta)
        dx = x[li] - (x[0] + ct * ox - st * oy)
        dy = x[li + 1] - (x[1] + st * ox + ct * oy)
        J, Rv, _ = self._noise_model(np.array([math.hypot(dx, dy)]), np.array([math.atan2(dy, dx)]),
                                     self._theta)
        self._update_corr(j, zeta, J[0], Rv[0])

    def _add_new_corr(self, m, J, Rv, ids) -> None:
        """Append l = p + m - J e - v (k new landmarks) with exact cross-covariances, with x
        and with e: Cov(l, x) = P_p* - J c^T, Cov(l, e) = c_p - J s_ee,
        Cov(l_j, l_k) = P_pp - J_j c_p^T - c_p J_k^T + s_ee J_j J_k^T (+ R^v_j if j = k)."""
        known = self.config.known_association
        k = m.shape[0]
        n = self._n
        self._grow(2 * k)
        P, x = self._P, self._x
        c_old = self._c
        cp = c_old[0:2].copy()
        Js = J.reshape(-1)                                            # (2k,)
        x[n:] = (m - J * self._ehat + x[0:2]).reshape(-1)
        rows = np.tile(self._rows(0)[:, :n], (k, 1)) - Js[:, None] * c_old[None, :n]
        P[n:, :n] = rows                       # lower triangle only
        cpt = np.tile(cp, k)
        P[n:, n:] = (np.tile(self._robot_block(), (k, k)) - Js[:, None] * cpt[None, :]
                     - cpt[:, None] * Js[None, :] + self._see * Js[:, None] * Js[None, :])
        for q in range(k):
            a = n + 2 * q
            P[a:a + 2, a:a + 2] += Rv[q]
            lid = int(ids[q]) if known else len(self._ids)
            self._ids.append(lid)
            if lid >= 0:
                self._id_to_index.setdefault(lid, len(self._ids) - 1)
        self._c = np.concatenate([c_old[:n], cpt - Js * self._see])
        self.stats.landmarks_added += k
        self._peak = max(self._peak, float(P.diagonal()[n:].max()))   # before repeats' updates
