"""EKF-SLAM with Bailey's equations (``ekfslam_v1``), and the same EKF fusing the compass.

State x = [x_r, y_r, theta, l1x, l1y, ...], covariance P (:mod:`lmkf.gaussian_map`).
The initial pose is known exactly (P = 0, the map frame), as in Bailey's simulator.

Prediction (Bailey's ``predict.m``; motion model eq. (1) of the paper, :mod:`lmkf.vehicle`)::

    Gv = d f / d pose,  Gu = d f / d [v, G]   at the prior pose and the measured (v, G)
    Q  = diag(sigma_v^2, sigma_G^2)
    Pvv <- Gv Pvv Gv^T + Gu Q Gu^T
    Pvm <- Gv Pvm,  Pmv = Pvm^T                 (only the 3 robot rows/columns: O(n))
    pose <- f(pose, v, G)

Update (Bailey's ``update.m`` with ``SWITCH_BATCH_UPDATE = 0``: *sequential*, one landmark at
a time, each re-linearised at the current mean; ``KF_cholesky_update``)::

    z_hat, Hv, Hf = h(pose, l_j) and its Jacobians       (eq. 3, with the sensor lever arm)
    nu  = [r - r_hat, wrap(b - b_hat)]
    PHt = P[:, 0:3] Hv^T + P[:, j:j+2] Hf^T              (n x 2, O(n): no dense H)
    S   = H PHt + R,  R = diag(sigma_r^2, sigma_phi^2),  S = L L^T (Cholesky)
    W1  = PHt L^-T,  K = W1 L^-1
    x  <- x + K nu,  P <- P - W1 W1^T                   (rank 2, in place by BLAS dgemm: O(n^2))

Data association is done for the whole epoch against the prior map before the updates
(Bailey's ``data_associate``; :class:`lmkf.gaussian_map.GaussianSLAMBase`), with the EKF
innovation covariances S_j = H_j P H_j^T + R of every candidate landmark. New landmarks are
added after the updates (Bailey's ``augment.m``), from the updated pose::

    l = s + r [cos(theta + b), sin(theta + b)]     (:func:`lmkf.landmarks.initialise_landmark`)
    Pll = Gv Pvv Gv^T + Gz R Gz^T,  Plx = Gv P[0:3, :]   (exact linearised cross-covariances)

:class:`EKFCompass` adds a scalar heading observation h(x) = theta with variance
sigma_theta^2 each control step (Bailey's ``observe_heading``)::

    nu = wrap(theta_c - theta),  S = P[2, 2] + sigma_theta^2,  K = P[:, 2] / S
    x <- x + K nu,  P <- P - P[:, 2] P[2, :] / S            (rank 1, O(n^2))

Timing of the heading fusion: the compass reading of step k is the heading at step k
(:class:`lmkf.estimator.Control`), the state at the start of ``predict`` is the state at step k
(after that step's landmark update, if any), so the heading is fused *at the start of*
:meth:`EKFCompass.predict`, before propagating to k + 1. Each step's reading is fused exactly
once (``Detections.heading_rad`` is ignored); a NaN reading is skipped. Bailey fuses the heading
after his predict with the heading of the new time, which is the same thing one step later.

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
from lmkf_gym.lmkf.blas_threads import single_threaded
from lmkf_gym.lmkf.estimator import Control
from legacy_gaussian.gaussian_map import GaussianMapConfig, GaussianSLAMBase, chol2_inv
from lmkf_gym.lmkf.landmarks import initialise_landmark
from lmkf_gym.lmkf.validation import check_control
from lmkf_gym.lmkf.vehicle import motion_jacobians, observe_jacobians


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
    config_class = EKFConfig

    def __init__(self, config: EKFConfig | None = None):
        super().__init__(config or self.config_class())
        self._q = np.diag(self.Q).copy()

    # -- prediction ----------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        check_control(control, dt)
        self._propagate(float(control.speed_mps), float(control.steering_rad), float(dt))
        self.stats.predictions += 1

    def _propagate(self, v: float, G: float, dt: float) -> None:
        m = self.map
        x, P = m.x, m.P
        D = self.config.wheelbase_m
        Gv, Gu = motion_jacobians(x[2], v, G, dt, D)
        Pvv = Gv @ P[:3, :3] @ Gv.T + (Gu * self._q) @ Gu.T              # Gu Q Gu^T, Q diagonal
        P[:3, :3] = 0.5 * (Pvv + Pvv.T)
        if m.n > 3:
            # Gv = I except its last column: rows 0, 1 of Pvm gain a multiple of row 2.
            P[0, 3:] += Gv[0, 2] * P[2, 3:]
            P[1, 3:] += Gv[1, 2] * P[2, 3:]
            P[3:, :2] = P[:2, 3:].T
        # eq. (1): f is linear in v, f(pose) - pose = v * Gu[:, 0] = v dt [cos(th+G), sin(th+G),
        # sin(G)/D] (Bailey's vehicle_model), so the Jacobian column gives the mean step.
        x[:3] += v * Gu[:, 0]
        x[2] = wrap_angle(x[2])

    # -- update ----------------------------------------------------------------------------
    def _candidate_innovations(self, r, b):
        m = self.map
        x, P = m.x, m.P
        lm = m.landmark_means_view()
        zhat, Hv, Hf = observe_jacobians(x[:3], lm, self.offset)         # (L,2), (L,2,3), (L,2,2)
        Pvv = P[:3, :3]
        Pvl = m.pose_landmark_blocks()                                    # (L,3,2)
        Pll = m.landmark_blocks()                                         # (L,2,2)
        HvPvlHf = Hv @ Pvl @ np.swapaxes(Hf, 1, 2)
        S = Hv @ Pvv @ np.swapaxes(Hv, 1, 2) + HvPvlHf + np.swapaxes(HvPvlHf, 1, 2) \
            + Hf @ Pll @ np.swapaxes(Hf, 1, 2) + self.R
        nu = np.empty((r.shape[0], lm.shape[0], 2))
        nu[..., 0] = r[:, None] - zhat[None, :, 0]
        nu[..., 1] = wrap_angle(b[:, None] - zhat[None, :, 1])
        return nu, S[None]

    def _fuse(self, r, b, index):
        for rr, bb, j in zip(r, b, index):
            self._update_one(float(rr), float(bb), int(j))

    def _update_one(self, r: float, b: float, j: int) -> None:
        m = self.map
        x, P = m.x, m.P
        i = m.index(j)
        zhat, Hv, Hf = observe_jacobians(x[:3], x[i:i + 2], self.offset)
        nu = np.array([r - zhat[0], wrap_angle(b - zhat[1])])
        PHt = P[:, :3] @ Hv.T + P[:, i:i + 2] @ Hf.T                      # n x 2
        S = Hv @ PHt[:3] + Hf @ PHt[i:i + 2] + self.R
        S = 0.5 * (S + S.T)
        Linv = chol2_inv(S)
        if Linv is None:                      # P lost PSD: repair and retry once
            m.check_and_repair(floor=0.0)
            self.stats.covariance_repairs += 1
            x, P = m.x, m.P
            PHt = P[:, :3] @ Hv.T + P[:, i:i + 2] @ Hf.T
            S = Hv @ PHt[:3] + Hf @ PHt[i:i + 2] + self.R
            Linv = chol2_inv(0.5 * (S + S.T))
            if Linv is None:
                return
        W1 = PHt @ Linv.T
        x += W1 @ (Linv @ nu)
        x[2] = wrap_angle(x[2])
        m.downdate(W1)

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
    config_class = EKFCompassConfig

    def predict(self, control: Control, dt: float) -> None:
        check_control(control, dt)
        heading = float(control.heading_rad)
        if math.isfinite(heading):
            self._fuse_heading(heading)
        self._propagate(float(control.speed_mps), float(control.steering_rad), float(dt))
        self.stats.predictions += 1

    def _fuse_heading(self, heading: float) -> None:
        m = self.map
        x, P = m.x, m.P
        S = P[2, 2] + self.config.sigma_theta_rad ** 2
        if not S > 0.0:
            m.check_and_repair()
            self.stats.covariance_repairs += 1
            return
        nu = wrap_angle(heading - x[2])
        col = P[:, 2].copy()
        x += col * (nu / S)
        x[2] = wrap_angle(x[2])
        with single_threaded():   # rank-1 BLAS downdate (see lmkf.blas_threads)
            m.downdate((col / math.sqrt(S))[:, None])
