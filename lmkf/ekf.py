"""EKF-SLAM with Bailey's equations (``ekfslam_v1``), and the same EKF fusing the compass.

State x = [x_r, y_r, theta, l1x, l1y, ...], covariance P (:mod:`lmkf.gaussian_map`).
The initial pose is known exactly (P = 0, the map frame), as in Bailey's simulator.

Prediction (Bailey's ``predict.m``; motion model eq. (1) of the paper, :mod:`lmkf.vehicle`)::

    Gv = d f / d pose,  Gu = d f / d [v, G]   at the prior pose and the measured (v, G)
    Q  = diag(sigma_v^2, sigma_G^2)
    Pvv <- Gv Pvv Gv^T + Gu Q Gu^T
    Pvm <- Gv Pvm,  Pmv = Pvm^T                 (only the 3 robot rows/columns)
    pose <- f(pose, v, G)

The prediction is done on Python floats (Pvv written out entry by entry) and the Pvm product is
deferred: Pvm = M Pvm0 with M the product of the Gv's since the last epoch, applied in O(n) once
before the next update (:mod:`lmkf.gaussian_map`, "Lazy prediction"). A predict therefore
costs O(1) whatever the map size; the O(n) Pvm product is paid once per epoch.

Update (Bailey's ``update.m`` with ``SWITCH_BATCH_UPDATE = 0``: *sequential*, one landmark at
a time, each re-linearised at the current mean; ``KF_cholesky_update``)::

    z_hat, Hv, Hf = h(pose, l_j) and its Jacobians       (eq. 3, with the sensor lever arm)
    nu  = [r - r_hat, wrap(b - b_hat)]
    PHt = P[:, 0:3] Hv^T + P[:, j:j+2] Hf^T              (n x 2, O(n): no dense H)
    S   = H PHt + R,  R = diag(sigma_r^2, sigma_phi^2),  S = L L^T (Cholesky)
    W1  = PHt L^-T,  K = W1 L^-1
    x  <- x + K nu,  P <- P - W1 W1^T                   (rank 2, in place by BLAS dgemm: O(n^2))

The Jacobians and the 2x2 algebra are scalar Python (no per-call numpy overhead); PHt^T is one
(2 x 5) @ (5 x n) product of the touched rows. A detection whose predicted range is zero (the
landmark estimate at the sensor: the bearing Jacobian is infinite) is dropped and counted.

Data association is done for the whole epoch against the prior map before the updates
(Bailey's ``data_associate``; :class:`lmkf.gaussian_map.GaussianSLAMBase`), with the EKF
innovation covariances S_j = H_j P H_j^T + R of every candidate landmark. New landmarks are
added after the updates (Bailey's ``augment.m``), from the updated pose::

    l = s + r [cos(theta + b), sin(theta + b)]     (:func:`lmkf.landmarks.initialise_landmark`)
    Pll = Gv Pvv Gv^T + Gz R Gz^T,  Plx = Gv P[0:3, :]   (exact linearised cross-covariances)

:class:`EKFCompass` adds a scalar heading observation h(x) = theta with variance
sigma_theta^2 (Bailey's ``observe_heading``)::

    nu = wrap(theta_c - theta),  S = P[2, 2] + sigma_theta^2,  K = P[:, 2] / S
    x <- x + K nu,  P <- P - P[:, 2] P[2, :] / S

On the pose block this is computed through the Schur complement A_c = Pxy - b b^T / P22 of
the heading (b = P[0:2, 2]), which the fusion leaves unchanged::

    Pxy' = A_c + b b^T sigma^2 / (P22 S),  P[0:2, 2]' = b sigma^2 / S,  P22' = P22 sigma^2 / S

positive semi-definite whenever A_c is (a negative eigenvalue of A_c, round-off of an
ill-conditioned pose block, is clipped to zero and counted in ``stats.covariance_repairs``).
The pose rows and the map block follow lazily: Pvm <- (I - k e3^T) Pvm is a left
multiplication and Pmm <- Pmm - m m^T / S (m = Pvm[2]) a deferred rank-1 downdate
(:mod:`lmkf.gaussian_map`), so a heading fusion is O(1) too.

Timing of the heading fusion (Bailey's order: predict, heading, landmarks): the compass
reading of step k is fused *before* the landmark update of step k, so that the estimate
recorded at step k holds every datum of step k. The feeding loop (:class:`lmkf.feeding.Feeder`,
used by :func:`lmkf.replay` and the env's SLAM observer) hands it over first, through
:meth:`EKFCompass.compass`, on every step, with or without detections. A caller that does not
call ``compass`` still gets it fused once: at the start of :meth:`EKFCompass.update` on an epoch
(``Detections.heading_rad``), else at the start of :meth:`EKFCompass.predict`, before
propagating to k + 1. ``compass`` and ``update`` mark the step's heading as fused, ``predict``
skips it then and ends the step. A non-finite reading is skipped.

References
----------
T. Bailey, ``ekfslam_v1`` (OpenSLAM), ``predict.m``, ``observe_model.m``, ``update.m``,
``augment.m``, ``data_associate.m``, ``observe_heading.m``.
H. Durrant-Whyte and T. Bailey, "Simultaneous localisation and mapping (SLAM): Part I",
IEEE Robotics & Automation Magazine 13(2), 2006.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.estimator import Control, Detections, StateOverflowError
from lmkf_gym.lmkf.gaussian_map import (GaussianMapConfig, GaussianSLAMBase, all_finite, checked_control,
                               heading_reading, raise_overflow)
from lmkf_gym.lmkf.landmarks import initialise_landmark
from lmkf_gym.lmkf.vehicle import observe_jacobians
from lmkf_gym.lmkf.whitened_update import whiten


@dataclass(frozen=True)
class EKFConfig(GaussianMapConfig):
    """EKF-SLAM configuration: the noise it assumes (the :class:`FilterConfig` fields) and
    ``capacity_landmarks`` (:class:`GaussianMapConfig`)."""


@dataclass(frozen=True)
class EKFCompassConfig(EKFConfig):
    """EKF-SLAM fusing the compass; ``sigma_theta_rad`` is the heading variance it assumes."""


class EKF(GaussianSLAMBase):
    """EKF-SLAM (Bailey's equations; module docstring). Registered as ``"ekf"``."""

    name = "ekf"
    label = "EKF"
    config_class = EKFConfig
    map_fixed_in_predict = True  # predict touches Pvv and Pvm only

    def __init__(self, config: EKFConfig | None = None):
        super().__init__(config or self.config_class())
        c = self.config
        self._qv, self._qG = c.sigma_v_mps ** 2, c.sigma_G_rad ** 2
        self._rr, self._rp = c.sigma_r_m ** 2, c.sigma_phi_rad ** 2
        self._D = float(c.wheelbase_m)

    # -- prediction ----------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        v, G = checked_control(control, dt)
        self._propagate(v, G, float(dt))
        self.stats.predictions += 1

    def _propagate(self, v: float, G: float, dt: float) -> None:
        """Bailey's predict on the pending pose (floats), Gv folded into the pose-row
        transform M (module docstring)."""
        m = self.map
        m.begin_pending()
        px, py, th = m.pv
        p00, p01, p02, p11, p12, p22 = m.pvv
        a = th + G
        s, c = math.sin(a), math.cos(a)
        vdt = v * dt
        g0, g1 = -vdt * s, vdt * c                      # Gv[0, 2], Gv[1, 2]
        D = self._D
        uv0, uv1, uv2 = dt * c, dt * s, dt * math.sin(G) / D      # Gu[:, 0]
        ug2 = vdt * math.cos(G) / D                               # Gu[:, 1] = (g0, g1, ug2)
        qv, qG = self._qv, self._qG
        # Gv Pvv Gv^T (Gv = I + [g0, g1, 0] e3^T) + Gu Q Gu^T
        q02 = p02 + g0 * p22
        q12 = p12 + g1 * p22
        n00 = p00 + g0 * p02 + g0 * q02 + qv * uv0 * uv0 + qG * g0 * g0
        n01 = p01 + g0 * p12 + g1 * q02 + qv * uv0 * uv1 + qG * g0 * g1
        n02 = q02 + qv * uv0 * uv2 + qG * g0 * ug2
        n11 = p11 + g1 * p12 + g1 * q12 + qv * uv1 * uv1 + qG * g1 * g1
        n12 = q12 + qv * uv1 * uv2 + qG * g1 * ug2
        n22 = p22 + qv * uv2 * uv2 + qG * ug2 * ug2
        # eq. (1): f(pose) - pose = v Gu[:, 0] (Bailey's vehicle_model)
        nx, ny, nth = px + v * uv0, py + v * uv1, th + v * uv2
        M = m.M
        M02, M12 = M[2] + g0 * M[8], M[5] + g1 * M[8]           # M <- Gv M
        if not all_finite(n00, n01, n02, n11, n12, n22, nx, ny, nth, M02, M12):
            raise_overflow(self.name, v, dt)
        m.pv = [nx, ny, (nth + math.pi) % _TWO_PI - math.pi]
        m.pvv = [n00, n01, n02, n11, n12, n22]
        M[2], M[5] = M02, M12

    # -- update ----------------------------------------------------------------------------
    def _candidate_innovations(self, r, b):
        m = self.map
        x, P = m.x, m.P
        lm = m.landmark_means_view()
        Pvv = P[:3, :3]
        Pvl = m.pose_landmark_blocks()                                    # (L,3,2)
        Pll = m.landmark_blocks()                                         # (L,2,2)
        # a landmark estimate at the sensor gives an infinite Jacobian and a NaN S: its NIS is
        # then infinite (lmkf.association.nis_and_logdet), never a match
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            zhat, Hv, Hf = observe_jacobians(x[:3], lm, self.offset)  # (L,2), (L,2,3), (L,2,2)
            HvPvlHf = Hv @ Pvl @ np.swapaxes(Hf, 1, 2)
            S = Hv @ Pvv @ np.swapaxes(Hv, 1, 2) + HvPvlHf + np.swapaxes(HvPvlHf, 1, 2) \
                + Hf @ Pll @ np.swapaxes(Hf, 1, 2) + self.R
        nu = np.empty((r.shape[0], lm.shape[0], 2))
        nu[..., 0] = r[:, None] - zhat[None, :, 0]
        nu[..., 1] = wrap_angle(b[:, None] - zhat[None, :, 1])
        return nu, S[None]

    def _fuse(self, r, b, index):
        used = 0
        for rr, bb, j in zip(r.tolist(), b.tolist(), index.tolist()):
            used += self._update_one(rr, bb, j)
        return len(index) - used

    def _update_one(self, r: float, b: float, j: int) -> bool:
        """Sequential EKF update with landmark j (module docstring); False if dropped."""
        m = self.map
        x, P = m.x, m.P
        i = 3 + 2 * j
        px, py, th = x.item(0), x.item(1), x.item(2)
        ox, oy = self.offset
        ct, st = math.cos(th), math.sin(th)
        dsx, dsy = -st * ox - ct * oy, ct * ox - st * oy         # d s / d theta
        dx = x.item(i) - (px + dsy)                                # s = p + R(theta) o
        dy = x.item(i + 1) - (py - dsx)
        q = dx * dx + dy * dy
        if not q > 0.0:                       # the landmark estimate at the sensor
            return False
        d = math.sqrt(q)
        f00, f01, f10, f11 = dx / d, dy / d, -dy / q, dx / q     # Hf
        # H restricted to [pose, landmark j]: [[-Hf, -Hf ds], [-Hf, -Hf ds - 1 | Hf]]
        H5 = np.array(((-f00, -f01, -(f00 * dsx + f01 * dsy), f00, f01),
                       (-f10, -f11, -(f10 * dsx + f11 * dsy) - 1.0, f10, f11)))
        rows = (0, 1, 2, i, i + 1)
        Wt = H5 @ P[rows, :]                                       # PHt^T, 2 x n
        h = H5.tolist()
        w0 = [Wt.item(0, k) for k in rows]
        w1 = [Wt.item(1, k) for k in rows]
        s00 = sum(a * b for a, b in zip(h[0], w0)) + self._rr
        s11 = sum(a * b for a, b in zip(h[1], w1)) + self._rp
        s01 = 0.5 * (sum(a * b for a, b in zip(h[0], w1)) + sum(a * b for a, b in zip(h[1], w0)))
        det = s00 * s11 - s01 * s01
        gain = max(s00 / self._rr, s11 / self._rp)               # S_ii / R_ii (GAIN_RATIO)
        if gain > self._epoch_gain:
            self._epoch_gain = gain
        if not (s00 > 0.0 and det > 0.0 and math.isfinite(det)):   # P lost PSD: repair, retry
            m.check_and_repair(floor=0.0)
            self.stats.covariance_repairs += 1
            P = m.P
            Wt = H5 @ P[rows, :]
            S = (Wt[:, rows] @ H5.T) + self.R
            s00, s01, s11 = S.item(0, 0), 0.5 * (S.item(0, 1) + S.item(1, 0)), S.item(1, 1)
            det = s00 * s11 - s01 * s01
            if not (s00 > 0.0 and det > 0.0 and math.isfinite(det)):
                return False
        # S = L L^T; W1^T = L^-1 PHt^T; x += W1 L^-1 nu; P -= W1 W1^T
        nu0 = r - d
        nu1 = (b - (math.atan2(dy, dx) - th) + math.pi) % _TWO_PI - math.pi
        self._record_innovation((nu0, nu1), ((s00, s01), (s01, s11)))
        g0, g1, _ = whiten(s00, s01, s11, det, nu0, nu1, Wt)
        x += g0 * Wt[0] + g1 * Wt[1]
        x[2] = (x.item(2) + math.pi) % _TWO_PI - math.pi
        m.downdate(Wt.T)
        return True

    # -- augmentation ------------------------------------------------------------------------
    def _augment(self, r, b, ids):
        m = self.map
        first = m.add_landmarks(ids)
        x, P = m.x, m.P
        for k, (rr, bb) in enumerate(zip(r, b)):
            i = m.index(first + k)
            l, Gv, Gz = initialise_landmark(x[:3], float(rr), float(bb), self.offset)
            x[i:i + 2] = l
            row = Gv @ P[:3, :i]                                          # 2 x i
            P[i:i + 2, :i] = row
            P[:i, i:i + 2] = row.T
            Pll = Gv @ P[:3, :3] @ Gv.T + Gz @ self.R @ Gz.T
            P[i:i + 2, i:i + 2] = 0.5 * (Pll + Pll.T)


class EKFCompass(EKF):
    """EKF-SLAM also fusing the compass heading each control step. Registered as
    ``"ekf_compass"``: the baseline with the same sensors as LMKF (module docstring)."""

    name = "ekf_compass"
    label = "EKF+compass"
    config_class = EKFCompassConfig
    uses_compass = True
    compass_is_measurement = True
    map_fixed_in_predict = False  # the heading update moves the map through its cross-covariances

    def __init__(self, config: EKFCompassConfig | None = None):
        super().__init__(config)
        self._var_theta = self.config.sigma_theta_rad ** 2
        self._heading_fused = False          # this step's reading already fused (by update)
        self._epoch_heading = math.nan       # the reading of the epoch being updated

    def compass(self, heading_rad: float) -> None:
        """Fuse this step's compass reading now (once per step; module docstring)."""
        h = heading_reading(heading_rad, "heading_rad")
        if not self._heading_fused and math.isfinite(h):
            self._fuse_heading(float(h))
            self._heading_fused = True

    def update(self, detections: Detections) -> None:
        self._epoch_heading = heading_reading(detections.heading_rad, "Detections.heading_rad")
        super().update(detections)

    def _begin_epoch(self, detections: Detections) -> None:
        """Fuse the epoch's compass reading (once per step) after the detections were checked
        (a refused epoch leaves the state as it was) and before they are used."""
        h = self._epoch_heading
        if not self._heading_fused and math.isfinite(h):
            self._fuse_heading(float(h))
            self._heading_fused = True

    def predict(self, control: Control, dt: float) -> None:
        v, G = checked_control(control, dt)
        h = heading_reading(control.heading_rad, "Control.heading_rad")
        if not self._heading_fused and math.isfinite(h):
            m = self.map
            m.begin_pending()
            saved = (m.pv, m.pvv, list(m.M), m.c_theta, m.t_theta)
            self._fuse_heading(float(h))
            try:
                self._propagate(v, G, float(dt))
            except StateOverflowError:            # refused: undo the heading fusion too
                if m.pending:
                    m.pv, m.pvv, m.M, m.c_theta, m.t_theta = saved
                raise
        else:
            self._propagate(v, G, float(dt))
        self._heading_fused = False
        self.stats.predictions += 1

    def _fuse_heading(self, heading: float) -> None:
        """Scalar heading update on the pending pose (module docstring): Schur-complement form
        on Pvv, M <- (I - k e3^T) M and c += M22^2 / S for the pose rows and the map."""
        m = self.map
        m.begin_pending()
        px, py, th = m.pv
        p00, p01, p02, p11, p12, p22 = m.pvv
        var = self._var_theta
        if not p22 >= 0.0:
            m.sync()
            m.check_and_repair()
            self.stats.covariance_repairs += 1
            m.begin_pending()
            px, py, th = m.pv
            p00, p01, p02, p11, p12, p22 = m.pvv
        S = p22 + var
        nu = (heading - th + math.pi) % _TWO_PI - math.pi
        k0, k1, k2 = p02 / S, p12 / S, p22 / S
        f = var / S                                                # 1 - k2
        if p22 > 0.0:
            # Schur complement of the heading, unchanged by the fusion
            a00 = p00 - p02 * p02 / p22
            a01 = p01 - p02 * p12 / p22
            a11 = p11 - p12 * p12 / p22
            if not (a00 >= 0.0 and a11 >= 0.0 and a00 * a11 >= a01 * a01):
                a00, a01, a11 = _clip_psd2(a00, a01, a11)
                self.stats.covariance_repairs += 1
            e = f / p22
            n00, n01, n11 = a00 + e * p02 * p02, a01 + e * p02 * p12, a11 + e * p12 * p12
        else:                                 # P22 = 0 (hence P02 = P12 = 0): nothing to learn
            n00, n01, n11 = p00, p01, p11
        m.pvv = [n00, n01, p02 * f, n11, p12 * f, p22 * f]
        m.pv = [px + k0 * nu, py + k1 * nu, (th + k2 * nu + math.pi) % _TWO_PI - math.pi]
        M = m.M
        M22 = M[8]
        m.c_theta += M22 * M22 / S
        m.t_theta += M22 * nu / S
        M[2] -= k0 * M22                      # M <- (I - k e3^T) M; M's row 2 is M22 e3
        M[5] -= k1 * M22
        M[8] = M22 * f


_TWO_PI = 2.0 * math.pi


def _clip_psd2(a00: float, a01: float, a11: float):
    """Nearest PSD 2x2 matrix (eigenvalues clipped at zero) of [[a00, a01], [a01, a11]]."""
    t = 0.5 * (a00 + a11)
    r = math.hypot(0.5 * (a00 - a11), a01)
    l1, l2 = t + r, t - r
    if l1 <= 0.0:
        return 0.0, 0.0, 0.0
    if l2 >= 0.0:
        return a00, a01, a11
    # keep the leading eigenpair only: l1 u u^T
    if r == 0.0:
        return max(a00, 0.0), 0.0, max(a11, 0.0)
    c2 = 0.5 * (a00 - a11) / r                # cos 2 phi of the leading eigenvector
    s2 = a01 / r
    u0sq, u1sq, u01 = 0.5 * (1.0 + c2), 0.5 * (1.0 - c2), 0.5 * s2
    return l1 * u0sq, l1 * u01, l1 * u1sq
