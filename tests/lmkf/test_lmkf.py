"""LMKF (lmkf/lmkf_filter.py): Algorithm 1 against a dense filterpy KalmanFilter, structure,
lever arm, consistency, bad input and covariance repair."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf import metrics
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.lmkf_filter import LMKF, LMKFConfig
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise


# -- independent dense reference (the paper's equations written out, no lmkf code) ---------
def paper_conversion(r, phi, theta, var_r, var_phi, var_theta):
    """zeta (eq. 14) and S R S^T (eqs. 17, 18) for one detection, sensor at the reference point."""
    a = theta + phi
    zeta = np.array([r * math.cos(a), r * math.sin(a)])
    S = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])   # eq. (17)
    R = np.diag([var_r, var_phi + var_theta])                                          # eq. (18)
    return zeta, S @ R @ S.T


def paper_motion(v, G, theta, dt, var_v, var_G, var_theta, use_G=True):
    """Eqs. (5), (9), (10); with G ignored (the paper's experiments) G leaves u, G_k and Q."""
    a = theta + (G if use_G else 0.0)
    u = np.array([math.cos(a), math.sin(a)]) * v * dt                                   # eq. (5)
    Gk = np.array([[math.cos(a), -v * math.sin(a)], [math.sin(a), v * math.cos(a)]]) * dt  # eq. (9)
    Q = np.diag([var_v, (var_G if use_G else 0.0) + var_theta])                         # eq. (10)
    return u, Gk @ Q @ Gk.T


class DenseLMKF:
    """Algorithm 1 with dense matrices and filterpy's KalmanFilter for every step."""

    def __init__(self, x0, P0, cfg):
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.cfg = cfg
        self.index = {}

    def _kf(self):
        n = self.x.shape[0]
        kf = KalmanFilter(dim_x=n, dim_z=2, dim_u=2)
        kf.x = self.x.copy()
        kf.P = self.P.copy()
        return kf

    def predict(self, v, G, theta, dt):
        c = self.cfg
        u, GQG = paper_motion(v, G, theta, dt, c.sigma_v_mps ** 2, c.sigma_G_rad ** 2,
                              c.sigma_theta_rad ** 2, c.use_steering)
        n = self.x.shape[0]
        kf = self._kf()
        kf.F = np.eye(n)
        kf.B = np.zeros((n, 2))
        kf.B[0:2, 0:2] = np.eye(2)
        kf.Q = np.zeros((n, n))
        kf.Q[0:2, 0:2] = GQG
        kf.predict(u=u)
        self.x, self.P = kf.x.copy(), kf.P.copy()

    def update(self, ranges, bearings, ids, theta):
        c = self.cfg
        for r, b, i in zip(ranges, bearings, ids):
            zeta, Rz = paper_conversion(r, b, theta, c.sigma_r_m ** 2, c.sigma_phi_rad ** 2,
                                        c.sigma_theta_rad ** 2)
            n = self.x.shape[0]
            if i in self.index:   # eq. (20), (22): H = [-I, 0, .., I, .., 0], filterpy update
                H = np.zeros((2, n))
                H[:, 0:2] = -np.eye(2)
                j = self.index[i]
                H[:, j:j + 2] = np.eye(2)
                kf = self._kf()
                kf.H = H
                kf.R = Rz
                kf.update(zeta)
                self.x, self.P = kf.x.copy(), kf.P.copy()
            else:                 # augmentation l = p + zeta as a dense linear map, inline
                T = np.zeros((n + 2, n))
                T[:n, :n] = np.eye(n)
                T[n:, 0:2] = np.eye(2)
                self.x = T @ self.x + np.concatenate([np.zeros(n), zeta])
                Radd = np.zeros((n + 2, n + 2))
                Radd[n:, n:] = Rz
                self.P = T @ self.P @ T.T + Radd
                self.index[i] = n


def test_lmkf_equals_dense_filterpy_kalman_filter_with_augmentation():
    rng = np.random.default_rng(7)
    cfg = LMKFConfig(sigma_v_mps=0.3, sigma_G_rad=0.05, sigma_theta_rad=0.04, sigma_r_m=0.2,
                     sigma_phi_rad=0.03, initial_pose=(1.0, -2.0, 0.3), initial_position_std_m=0.5,
                     initial_capacity=2)   # capacity 2 forces the buffers to grow twice
    est = LMKF(cfg)
    ref = DenseLMKF([1.0, -2.0], 0.25 * np.eye(2), cfg)
    # epochs: new landmarks, re-observations, mixed, with a repeated new id in one epoch
    epochs = [[0, 1], [0, 2, 1], [3, 2, 4, 0], [1, 4, 3, 5, 5], [0, 1, 2, 3, 4, 5]]
    for ids in epochs:
        ids = np.array(ids)
        r = rng.uniform(2.0, 20.0, ids.size)
        b = rng.uniform(-1.5, 1.5, ids.size)
        theta = rng.uniform(-math.pi, math.pi)
        est.update(Detections(r, b, ids, heading_rad=theta))
        # the one rule for repeated ids (lmkf.association): the first detection of an id counts
        first = np.array([ids.tolist().index(i) == j for j, i in enumerate(ids)])
        ids, r, b = ids[first], r[first], b[first]
        # the reference processes matched detections first, then new ones inline; LMKF appends
        # new landmarks after the epoch's updates: equal for the linear model
        order = np.argsort([0 if i in ref.index else 1 for i in ids], kind="stable")
        ref.update(r[order], b[order], ids[order], theta)
        for _ in range(3):
            v, G, th = rng.uniform(0.5, 3.0), rng.uniform(-0.4, 0.4), rng.uniform(-math.pi, math.pi)
            est.predict(Control(v, G, th), 0.1)
            ref.predict(v, G, th, 0.1)
    # order of landmarks in the state: by first appearance in both
    assert est.state_size == ref.x.shape[0] == 2 + 2 * 6
    perm = [0, 1]
    for i in est.landmark_ids:
        perm += [ref.index[int(i)], ref.index[int(i)] + 1]
    np.testing.assert_allclose(est.mean, ref.x[perm], atol=1e-9, rtol=0)
    np.testing.assert_allclose(est.covariance, ref.P[np.ix_(perm, perm)], atol=1e-9, rtol=0)
    assert est.stats.landmarks_added == 6
    # 20 detections: 6 create landmarks, 1 repeats id 5 in its epoch (dropped), 13 update
    assert est.stats.detections_used == sum(len(e) for e in epochs) - 6 - 1
    assert est.stats.detections_dropped == 1


def test_prediction_changes_only_the_robot_block_and_position():
    est = LMKF(LMKFConfig())
    est.update(Detections(np.array([5.0, 8.0]), np.array([0.2, -0.3]), np.array([0, 1]), 0.1))
    x0, P0 = est.mean, est.covariance
    est.predict(Control(2.0, 0.1, 0.2), 0.1)
    x1, P1 = est.mean, est.covariance
    assert np.array_equal(x1[2:], x0[2:])
    assert np.array_equal(P1[2:, :], P0[2:, :]) and np.array_equal(P1[:, 2:], P0[:, 2:])
    c = est.config
    u, GQG = paper_motion(2.0, 0.1, 0.2, 0.1, c.sigma_v_mps ** 2, c.sigma_G_rad ** 2, c.sigma_theta_rad ** 2)
    np.testing.assert_allclose(x1[:2] - x0[:2], u, atol=1e-15)
    np.testing.assert_allclose(P1[:2, :2] - P0[:2, :2], GQG, atol=1e-15)


def test_without_steering_the_robot_moves_along_the_compass_heading():
    est = LMKF(LMKFConfig(use_steering=False))
    est.predict(Control(3.0, 0.5, 1.0), 0.1)
    np.testing.assert_allclose(est.pose[:2], 0.3 * np.array([math.cos(1.0), math.sin(1.0)]), atol=1e-15)


@pytest.mark.parametrize("name", ["lmkf_nosteer", "lmkf"])
def test_the_papers_setting_has_no_sigma_G_in_its_noise(name):
    """Section 3: "sigma_G affects only on the EKF and UnFS": with G ignored Q = diag(var_v, var_theta)."""
    over = {} if name == "lmkf_nosteer" else {"use_steering": False}
    cfg = dict(sigma_v_mps=0.2, sigma_G_rad=0.3, sigma_theta_rad=0.01)
    est = lmkf.make_estimator(name, **cfg, **over)
    assert est.config.use_steering is False
    est.predict(Control(3.0, 0.5, 1.0), 0.1)
    v, t = 0.2 ** 2, 0.01 ** 2
    c, s = math.cos(1.0), math.sin(1.0)
    Gk = 0.1 * np.array([[c, -3.0 * s], [s, 3.0 * c]])
    np.testing.assert_allclose(est.pose_cov, Gk @ np.diag([v, t]) @ Gk.T, rtol=1e-13, atol=0)
    # a sigma_G a thousand times larger changes nothing
    big = lmkf.make_estimator(name, **{**cfg, "sigma_G_rad": 300.0}, **over)
    big.predict(Control(3.0, 0.5, 1.0), 0.1)
    np.testing.assert_array_equal(big.pose_cov, est.pose_cov)


def test_the_earlier_variant_keeps_sigma_G_under_its_own_name():
    est = LMKF(LMKFConfig(use_steering=False, steering_noise_without_G=True, sigma_G_rad=0.3))
    est.predict(Control(3.0, 0.5, 1.0), 0.1)
    c = est.config
    _, GQG = paper_motion(3.0, 0.0, 1.0, 0.1, c.sigma_v_mps ** 2, 0.0, c.sigma_G_rad ** 2 + c.sigma_theta_rad ** 2)
    np.testing.assert_allclose(est.pose_cov, GQG, rtol=1e-13)
    with pytest.raises(ValueError, match="steering_noise_without_G.*use_steering=False"):
        LMKFConfig(steering_noise_without_G=True)
    with pytest.raises(ValueError, match="use_steering must be False"):
        lmkf.make_estimator("lmkf_nosteer", use_steering=True)
    assert "lmkf_nosteer" in lmkf.ESTIMATORS


def test_lmkf_corr_without_steering_debiases_the_motion_by_the_compass_only():
    cfg = dict(sigma_theta_rad=0.1, sigma_G_rad=0.4, use_steering=False)
    est = lmkf.make_estimator("lmkf_corr", **cfg)
    est.predict(Control(2.0, 0.3, 0.5), 1.0)
    step = 2.0 / math.exp(-0.5 * 0.1 ** 2)
    np.testing.assert_allclose(est.pose[:2], step * np.array([math.cos(0.5), math.sin(0.5)]), rtol=1e-14)


def test_lever_arm_noise_covariance_matches_numerical_jacobian():
    o = (3.78, 0.5)
    cfg = LMKFConfig(sensor_offset_m=o, sigma_r_m=0.2, sigma_phi_rad=0.02, sigma_theta_rad=0.05)
    est = LMKF(cfg)
    r, b, th = 12.0, 0.4, -2.0

    def zeta(rr, bb, tt):   # sensor position relative to the robot + polar part
        return np.array([math.cos(tt) * o[0] - math.sin(tt) * o[1] + rr * math.cos(tt + bb),
                         math.sin(tt) * o[0] + math.cos(tt) * o[1] + rr * math.sin(tt + bb)])

    h = 1e-6
    J = np.stack([(zeta(r + h, b, th) - zeta(r - h, b, th)) / (2 * h),
                  (zeta(r, b + h, th) - zeta(r, b - h, th)) / (2 * h),
                  (zeta(r, b, th + h) - zeta(r, b, th - h)) / (2 * h)], axis=1)
    R = J @ np.diag([cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2, cfg.sigma_theta_rad ** 2]) @ J.T
    z, Rz = est._convert(np.array([r]), np.array([b]), th)
    np.testing.assert_allclose(z[0], zeta(r, b, th), atol=1e-12)
    np.testing.assert_allclose(Rz[0], R, rtol=1e-7, atol=1e-12)
    # the landmark is placed at p + zeta, i.e. at the sensor position + r [cos, sin]
    est.update(Detections(np.array([r]), np.array([b]), np.array([0]), th))
    np.testing.assert_allclose(est.landmark_means[0], zeta(r, b, th), atol=1e-12)


def test_paper_covariance_without_lever_arm():
    cfg = LMKFConfig()
    est = LMKF(cfg)
    z, Rz = est._convert(np.array([7.0]), np.array([0.3]), 2.5)
    z_ref, R_ref = paper_conversion(7.0, 0.3, 2.5, cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2,
                                    cfg.sigma_theta_rad ** 2)
    np.testing.assert_allclose(z[0], z_ref, atol=1e-14)
    np.testing.assert_allclose(Rz[0], R_ref, atol=1e-14)


def test_accurate_on_a_noisy_loop_with_known_and_unknown_association():
    log = square_log(1200)
    known = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 3), "lmkf", seed=3)
    unknown = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 3), "lmkf", seed=3, estimator_config=dict(known_association=False))
    seen = np.unique(log.det_id).size
    assert known.metrics["rmse_position_m"] < 0.3
    assert known.metrics["landmarks"] == seen
    assert unknown.metrics["rmse_position_m"] < 0.3
    # nearest-neighbour association on one lap may merge a close pair of trees; no more
    assert unknown.metrics["landmarks_matched"] >= seen - 2
    assert unknown.metrics["landmarks_spurious"] <= 2
    assert unknown.metrics["rmse_landmarks_m"] < 0.5


def test_lmkf_is_consistent_at_paper_noise_over_30_seeds():
    log = square_log(1200)
    noise = lmkf.NoiseConfig()   # Table 1: sigma_theta = sigma_G = 1 deg
    E = np.array([lmkf.replay(with_noise(log, noise, s), "lmkf", seed=s).nees for s in range(30)])
    c = metrics.nees_consistency(E)
    assert c.inside, c
    assert c.fraction_inside > 0.8, c


def test_lmkf_is_overconfident_at_five_degree_compass_noise():
    """The paper's filter is not consistent when sigma_theta grows (issue 3, section 2)."""
    log = square_log(1200)
    noise = lmkf.NoiseConfig.from_degrees(sigma_theta_deg=5.0, sigma_G_deg=5.0)
    E = np.array([lmkf.replay(with_noise(log, noise, s), "lmkf", seed=s).nees for s in range(30)])
    c = metrics.nees_consistency(E)
    assert c.mean > c.upper, c


def test_nonpositive_sigma_is_rejected_naming_the_field():
    with pytest.raises(ValueError, match="sigma_r_m"):
        lmkf.make_estimator("lmkf", sigma_r_m=0.0)
    with pytest.raises(ValueError, match="sigma_theta_rad"):
        lmkf.make_estimator("lmkf", sigma_theta_rad=-0.01)
    with pytest.raises(ValueError, match="use_steering"):
        lmkf.make_estimator("lmkf", use_steering="yes")
    with pytest.raises(ValueError, match="valid fields"):
        lmkf.make_estimator("lmkf", particles=5)


def test_missing_compass_heading_is_an_error():
    est = LMKF()
    with pytest.raises(ValueError, match="heading"):
        est.predict(Control(1.0, 0.0, float("nan")), 0.1)
    with pytest.raises(ValueError, match="heading"):
        est.update(Detections(np.array([3.0]), np.array([0.0]), np.array([0])))


def test_bad_detections_are_dropped_and_counted():
    est = LMKF()
    r = np.array([5.0, np.nan, -1.0, 6.0, 7.0, np.inf])
    b = np.array([0.1, 0.2, 0.3, 4.0, np.nan, 0.0])
    est.update(Detections(r, b, np.arange(6), heading_rad=0.0))
    assert est.stats.detections_dropped == 5
    assert est.landmark_ids.tolist() == [0]


def test_broken_covariance_is_repaired_and_counted_not_propagated():
    est = LMKF()
    est.update(Detections(np.array([5.0, 9.0]), np.array([0.1, -0.4]), np.array([0, 1]), 0.0))
    est._P[0, 0] = -4.0       # corrupt the robot block (as round-off could, in a worse case)
    est._P[3, 2] = np.nan     # (the lower triangle is the stored one)
    est.update(Detections(np.array([5.0]), np.array([0.1]), np.array([0]), 0.0))
    assert est.stats.covariance_repairs >= 1
    P = est.covariance
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(est.mean))
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > -1e-9


def test_capacity_growth_gives_the_same_numbers():
    log = square_log(600)
    a = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 5), "lmkf", seed=5, estimator_config=dict(initial_capacity=1))
    b = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 5), "lmkf", seed=5, estimator_config=dict(initial_capacity=500))
    np.testing.assert_allclose(a.pose, b.pose, atol=1e-12, rtol=0)
    np.testing.assert_allclose(a.map_covs, b.map_covs, atol=1e-12, rtol=0)


def test_unknown_ids_go_through_the_shared_nearest_neighbour_in_known_mode():
    est = LMKF()
    est.update(Detections(np.array([10.0, 15.0]), np.array([0.3, -0.6]), np.array([4, 9]), 0.0))
    # a re-observation of landmark 4 without its id, a far-away clutter point, and one in between
    r = np.array([10.02, 22.0, 10.0])
    b = np.array([0.301, 1.2, 0.3 + math.radians(4.0)])
    est.update(Detections(r, b, np.array([-1, -1, -1]), 0.0))
    assert est.stats.detections_used == 1                 # matched to landmark 4
    assert est.stats.landmarks_added == 3                 # 4, 9 and the far point (id -1)
    assert est.stats.associations_rejected == 1           # between the gates: dropped
    assert est.landmark_ids.tolist() == [4, 9, -1]


@pytest.mark.parametrize("zero", [0.0, 1e-12])
def test_issue_12_minimal_case_keeps_the_covariance_psd(zero):
    """Issue 12's minimal lmkf case (eigenvalue -2.7e-5 before), and the same with a range of
    1e-12 instead of 0 (zero ranges are now dropped by lmkf.validation)."""
    from test_fuzz_estimators import check_invariants
    pi = math.pi
    est = lmkf.make_estimator("lmkf", sigma_v_mps=1e-6, sigma_G_rad=1e-6, sigma_theta_rad=1e-6,
                              sigma_r_m=10.0, sigma_phi_rad=1.0, initial_position_std_m=100.0,
                              known_association=False)
    est.update(Detections(np.array([zero, zero]), np.array([pi, pi]), None, pi))
    check_invariants(est)
    est.update(Detections(np.array([zero, zero, zero, 1e-12]), np.array([-pi, 2.0, 1.0, pi]), None, pi))
    check_invariants(est)
    assert est.n_landmarks >= 1
