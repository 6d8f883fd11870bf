"""EKF-SLAM and EKF+compass against an independent dense implementation of Bailey's equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaussian_slam_helpers import f_motion, g_init, h_obs, is_symmetric_psd, loop_log, run, wrap
from lmkf_gym.lmkf.ekf import EKF, EKFCompass, EKFConfig
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import make_estimator


# -- an independent dense EKF-SLAM: full F, G, H matrices, textbook formulas -----------------
def motion_jacobians_dense(pose, v, G, dt, D):
    th = pose[2]
    s, c = math.sin(th + G), math.cos(th + G)
    Fv = np.array([[1, 0, -v * dt * s], [0, 1, v * dt * c], [0, 0, 1.0]])
    Fu = np.array([[dt * c, -v * dt * s], [dt * s, v * dt * c],
                   [dt * math.sin(G) / D, v * dt * math.cos(G) / D]])
    return Fv, Fu


def obs_jacobians_dense(pose, lm, offset):
    x, y, th = pose
    ox, oy = offset
    sx = x + math.cos(th) * ox - math.sin(th) * oy
    sy = y + math.sin(th) * ox + math.cos(th) * oy
    dsx, dsy = -math.sin(th) * ox - math.cos(th) * oy, math.cos(th) * ox - math.sin(th) * oy
    dx, dy = lm[0] - sx, lm[1] - sy
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    Hv = np.array([[-dx / r, -dy / r, -(dx * dsx + dy * dsy) / r],
                   [dy / q, -dx / q, -(-dy * dsx + dx * dsy) / q - 1.0]])
    Hf = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    return Hv, Hf


def init_jacobians_dense(pose, z, offset):
    th = pose[2]
    ox, oy = offset
    a = th + z[1]
    Gv = np.array([[1, 0, -math.sin(th) * ox - math.cos(th) * oy - z[0] * math.sin(a)],
                   [0, 1, math.cos(th) * ox - math.sin(th) * oy + z[0] * math.cos(a)]])
    Gz = np.array([[math.cos(a), -z[0] * math.sin(a)], [math.sin(a), z[0] * math.cos(a)]])
    return Gv, Gz


class DenseBaileyEKF:
    """Plain dense EKF-SLAM: P = F P F^T + G Q G^T; K = P H^T S^-1; P = (I - K H) P;
    augmentation P = J P J^T + M R M^T. Sequential updates, then augmentation (ekfslam_v1).
    With ``compass``, each step runs in Bailey's order: heading k, landmarks k, predict."""

    def __init__(self, cfg, compass=False):
        self.cfg = cfg
        self.compass = compass
        self.x = np.array(cfg.initial_pose, dtype=float)
        self.P = np.zeros((3, 3))
        self.index = {}
        self.Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
        self.R = np.diag([cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2])

    def observe_heading(self, heading):
        """Bailey's observe_heading: h(x) = theta, a scalar KF update."""
        n = self.x.size
        H = np.zeros((1, n))
        H[0, 2] = 1.0
        S = H @ self.P @ H.T + self.cfg.sigma_theta_rad ** 2
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + (K * wrap(heading - self.x[2])).ravel()
        self.x[2] = wrap(self.x[2])
        self.P = (np.eye(n) - K @ H) @ self.P

    def predict(self, v, G, dt):
        n = self.x.size
        Fv, Fu = motion_jacobians_dense(self.x, v, G, dt, self.cfg.wheelbase_m)
        F = np.eye(n)
        F[:3, :3] = Fv
        Gm = np.zeros((n, 2))
        Gm[:3] = Fu
        self.P = F @ self.P @ F.T + Gm @ self.Q @ Gm.T
        self.x[:3] = f_motion(self.x[:3], v, G, dt, self.cfg.wheelbase_m)

    def update(self, r, b, ids):
        off = self.cfg.sensor_offset_m
        new = []
        for rr, bb, i in zip(r, b, ids):
            if int(i) not in self.index:
                new.append((rr, bb, int(i)))
                continue
            n = self.x.size
            j = self.index[int(i)]
            Hv, Hf = obs_jacobians_dense(self.x[:3], self.x[j:j + 2], off)
            H = np.zeros((2, n))
            H[:, :3] = Hv
            H[:, j:j + 2] = Hf
            zhat = h_obs(self.x[:3], self.x[j:j + 2], off)
            nu = np.array([rr - zhat[0], wrap(bb - zhat[1])])
            S = H @ self.P @ H.T + self.R
            K = self.P @ H.T @ np.linalg.inv(S)
            self.x = self.x + K @ nu
            self.x[2] = wrap(self.x[2])
            self.P = (np.eye(n) - K @ H) @ self.P
            self.P = 0.5 * (self.P + self.P.T)
        for rr, bb, i in new:
            n = self.x.size
            Gv, Gz = init_jacobians_dense(self.x[:3], (rr, bb), off)
            J = np.zeros((n + 2, n))
            J[:n] = np.eye(n)
            J[n:, :3] = Gv
            M = np.zeros((n + 2, 2))
            M[n:] = Gz
            self.P = J @ self.P @ J.T + M @ self.R @ M.T
            self.x = np.concatenate([self.x, g_init(self.x[:3], (rr, bb), off)])
            self.index[i] = n


def check_recorded(est, ref, tol=1e-9):
    """The estimate replay records after an epoch's update: all data of the step fused."""
    d = est.pose - ref.x[:3]
    d[2] = wrap(d[2])
    assert np.abs(d).max() < tol
    assert np.abs(est.pose_cov - ref.P[:3, :3]).max() < tol


def _replay_against_dense(est, ref, log, n_steps, tol=1e-9):
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    worst = 0.0
    for k in range(n_steps):
        if ref.compass:
            ref.observe_heading(log.heading[k])
        if k in epochs:
            _, r, b, i = log.epoch(epochs[k])
            est.update(Detections(r, b, i, heading_rad=log.heading[k]))
            ref.update(r, b, i)
            check_recorded(est, ref)
        est.predict(Control(log.speed[k], log.steering[k], log.heading[k]), log.dt[k])
        ref.predict(log.speed[k], log.steering[k], log.dt[k])
        assert est.state_size == ref.x.size
        dx = est.mean - ref.x
        dx[2] = wrap(dx[2])
        worst = max(worst, float(np.max(np.abs(dx))), float(np.max(np.abs(est.covariance - ref.P))))
    assert worst < tol, worst
    return worst


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.6, -0.3)])
def test_ekf_equals_dense_bailey_equations(offset):
    log = loop_log(n_landmarks=10, n_steps=600, seed=3)
    cfg = EKFConfig(sensor_offset_m=offset, capacity_landmarks=2)   # also exercises buffer growth
    est = EKF(cfg)
    ref = DenseBaileyEKF(cfg)
    _replay_against_dense(est, ref, log, 600)
    assert est.n_landmarks >= 6          # augmentation happened, several times


def test_ekf_compass_equals_dense_ekf_with_heading_observation():
    log = loop_log(n_landmarks=10, n_steps=600, seed=4)
    cfg = EKFConfig()
    est = EKFCompass(cfg)
    ref = DenseBaileyEKF(cfg, compass=True)
    _replay_against_dense(est, ref, log, 600)
    assert est.n_landmarks >= 6


def test_ekf_predict_is_G_P_Gt_not_Gt_P_G():
    # Heading uncertainty only, driving along +x: the lateral (y) variance must grow by
    # (v dt)^2 sigma_theta^2 (G P G^T); G^T P G would leave y untouched and inflate theta.
    est = EKF(EKFConfig(sigma_v_mps=1e-6, sigma_G_rad=1e-6))
    est.map.P[2, 2] = 0.01
    v, dt = 2.0, 0.1
    est.predict(Control(v, 0.0), dt)
    P = est.pose_cov
    assert P[1, 1] == pytest.approx((v * dt) ** 2 * 0.01, rel=1e-6)
    assert P[1, 2] == pytest.approx(v * dt * 0.01, rel=1e-6)
    assert P[2, 2] == pytest.approx(0.01, rel=1e-6)


def test_ekf_predict_touches_landmark_cross_covariances_by_Gv():
    est = EKF(EKFConfig())
    log = loop_log(n_landmarks=10, n_steps=200, seed=5)
    run(est, log)
    P0 = est.covariance
    x0 = est.mean
    est.predict(Control(1.5, 0.2), 0.1)
    s, c = math.sin(x0[2] + 0.2), math.cos(x0[2] + 0.2)
    Gv = np.array([[1, 0, -0.15 * s], [0, 1, 0.15 * c], [0, 0, 1.0]])
    P1 = est.covariance
    np.testing.assert_allclose(P1[:3, 3:], Gv @ P0[:3, 3:], atol=1e-12)
    np.testing.assert_allclose(P1[3:, :3], (Gv @ P0[:3, 3:]).T, atol=1e-12)
    np.testing.assert_array_equal(P1[3:, 3:], P0[3:, 3:])


def test_invalid_detections_are_dropped_and_counted():
    est = EKF()
    est.update(Detections(np.array([5.0, np.nan, -1.0, 4.0]), np.array([0.1, 0.0, 0.0, 4.0]),
                          np.array([0, 1, 2, 3])))
    assert est.stats.detections_dropped == 3
    assert est.n_landmarks == 1
    assert np.all(np.isfinite(est.covariance))


def test_views_are_copies_with_documented_shapes():
    est = run(EKF(), loop_log(n_landmarks=8, n_steps=300, seed=8))
    L = est.n_landmarks
    assert est.pose.shape == (3,) and est.pose_cov.shape == (3, 3)
    assert est.landmark_means.shape == (L, 2) and est.landmark_covs.shape == (L, 2, 2)
    assert est.state_size == 3 + 2 * L
    i = 3 + 2 * 2
    np.testing.assert_array_equal(est.landmark_covs[2], est.covariance[i:i + 2, i:i + 2])
    p = est.pose
    p[0] += 100.0
    assert est.pose[0] != p[0]


def test_bad_config_is_rejected_with_the_field_name():
    with pytest.raises(ValueError, match="sigma_r_m"):
        make_estimator("ekf", sigma_r_m=-0.1)
    with pytest.raises(ValueError, match="capacity_landmarks"):
        make_estimator("ekf_compass", capacity_landmarks=0)
    with pytest.raises(ValueError, match="valid fields"):
        make_estimator("ekf", particles=5)


def test_same_input_same_numbers():
    log = loop_log(n_landmarks=10, n_steps=400, seed=9, noise=NoiseConfig(sigma_theta_rad=0.05))
    a = run(make_estimator("ekf_compass"), log)
    b = run(make_estimator("ekf_compass"), log)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.covariance, b.covariance)


@pytest.mark.parametrize("name", ["ekf", "ekf_compass", "ckf", "ickf"])
def test_covariance_that_lost_psd_is_repaired_and_counted(name):
    log = loop_log(n_landmarks=10, n_steps=300, seed=10)
    est = run(make_estimator(name), log, n_steps=150)
    P = est.map.P
    i = 3 + 2 * 1
    P[i, i] = -0.5                       # corrupt one landmark variance
    before = est.stats.covariance_repairs
    run(est, log, start=150)
    assert est.stats.covariance_repairs > before
    assert is_symmetric_psd(est.covariance)
    assert np.all(np.isfinite(est.mean))
