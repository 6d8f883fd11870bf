"""Dead reckoning: odometry only, eq. (1) with the measured speed and steering; no map.

A reference for what SLAM adds (Victoria Park, Table 2). The pose covariance is propagated as
in EKF-SLAM's prediction (Bailey): P <- Gv P Gv^T + Gu Q Gu^T, Q = diag(sigma_v^2, sigma_G^2)
(:func:`lmkf.vehicle.motion_jacobians`). Detections and the compass are ignored.
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator
from lmkf_gym.lmkf.validation import begin_update, check_control
from lmkf_gym.lmkf.vehicle import motion, motion_jacobians


class DeadReckoning(Estimator):
    """Odometry only (see the module docstring). Registered as ``dead_reckoning``."""

    name = "dead_reckoning"
    label = "dead reckoning"
    config_class = FilterConfig
    map_fixed_in_predict = True
    builds_map = False
    opt_in = True  # a reference, run when named

    def __init__(self, config: FilterConfig | None = None):
        super().__init__()
        self.config = config if config is not None else FilterConfig()
        self._pose = np.array(self.config.initial_pose, dtype=float)
        self._P = np.zeros((3, 3))

    def predict(self, control: Control, dt: float) -> None:
        check_control(control, dt)
        cfg = self.config
        v, G = control.speed_mps, control.steering_rad
        Gv, Gu = motion_jacobians(self._pose[2], v, G, dt, cfg.wheelbase_m)
        Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
        P = Gv @ self._P @ Gv.T + Gu @ Q @ Gu.T
        self._P = 0.5 * (P + P.T)
        self._pose = motion(self._pose, v, G, dt, cfg.wheelbase_m)
        self.stats.predictions += 1

    def update(self, detections: Detections) -> None:
        """Checks the detections as every estimator does (bad ones counted as dropped), uses none."""
        begin_update(self, detections)

    @property
    def pose(self) -> np.ndarray:
        return self._pose.copy()

    @property
    def pose_cov(self) -> np.ndarray:
        return self._P.copy()

    @property
    def landmark_ids(self) -> np.ndarray:
        return np.zeros(0, dtype=np.int64)

    @property
    def landmark_means(self) -> np.ndarray:
        return np.zeros((0, 2))

    @property
    def landmark_covs(self) -> np.ndarray:
        return np.zeros((0, 2, 2))

    @property
    def state_size(self) -> int:
        return 3
