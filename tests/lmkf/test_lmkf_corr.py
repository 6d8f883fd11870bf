"""lmkf_corr (lmkf/lmkf_corr.py): its moments against Monte Carlo, its nuisance-state algebra
against a dense filterpy KalmanFilter on [x; e], and consistency where LMKF is not."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf import metrics
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.lmkf_corr import LMKFCorrConfig, LMKFCorrelated, polar_moment
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise

N_MC = 400_000
OFFSET = (3.78, 0.5)


def u(a):
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def rot(t, o):
    return np.stack([np.cos(t) * o[0] - np.sin(t) * o[1], np.sin(t) * o[0] + np.cos(t) * o[1]], axis=-1)


def test_polar_moment_matches_monte_carlo():
    rng = np.random.default_rng(0)
    e, n1, n2 = rng.normal(0, 0.2, N_MC), rng.normal(0, 0.1, N_MC), rng.normal(0, 0.15, N_MC)
    w1, w2 = e + n1, e + n2
    g1, g2 = 0.7, -2.1
    mc = np.einsum("ki,kj->ij", u(g1 + w1), u(g2 + w2)) / N_MC
    ref = polar_moment(np.array(g1), np.array(g2), 0.1 ** 2 + 0.15 ** 2, 4 * 0.2 ** 2 + 0.1 ** 2 + 0.15 ** 2)
    np.testing.assert_allclose(ref, mc, atol=4e-3)


@pytest.fixture
def big_noise_filter():
    cfg = LMKFCorrConfig(sigma_theta_rad=0.1, sigma_phi_rad=0.05, sigma_r_m=0.3, sensor_offset_m=OFFSET)
    return LMKFCorrelated(cfg)


def test_debiased_conversion_is_unbiased_with_the_stated_covariance_and_regression(big_noise_filter):
    est = big_noise_filter
    st, sp, sr = 0.1, 0.05, 0.3
    r, phi, theta = 20.0, 0.6, 2.9          # true geometry
    rng = np.random.default_rng(1)
    e, n, nr = rng.normal(0, st, N_MC), rng.normal(0, sp, N_MC), rng.normal(0, sr, N_MC)
    tb = theta + e
    lam_t, lam = math.exp(-st ** 2 / 2), math.exp(-(st ** 2 + sp ** 2) / 2)
    zeta = rot(tb, OFFSET) / lam_t + (r + nr)[:, None] * u(tb + phi + n) / lam
    truth = rot(theta, OFFSET) + r * u(theta + phi)
    eps = zeta - truth
    np.testing.assert_allclose(eps.mean(axis=0), 0.0, atol=0.02)       # unbiased (raw: ~0.1 m)
    J, Rv, cov = est._noise_model(np.array([r]), np.array([theta + phi]), theta)
    np.testing.assert_allclose(cov[0], np.cov(eps.T), rtol=0.02, atol=2e-3)
    np.testing.assert_allclose(J[0], (eps * e[:, None]).mean(axis=0) / st ** 2, rtol=0.02, atol=0.02)
    resid = eps - e[:, None] * J[0]
    np.testing.assert_allclose(Rv[0], np.cov(resid.T), rtol=0.03, atol=2e-3)
    raw_bias = (rot(tb, OFFSET) + (r + nr)[:, None] * u(tb + phi + n) - truth).mean(axis=0)
    assert np.linalg.norm(raw_bias) > 0.08   # the conversion of eq. (14) really is biased here


def test_new_landmark_moments_are_the_flat_prior_posterior(big_noise_filter):
    est = big_noise_filter
    st, sp, sr = 0.1, 0.05, 0.3
    rb, ab, tb = 18.0, -1.0, 0.4             # measured range, absolute angle, compass
    rng = np.random.default_rng(2)
    e, n, nr = rng.normal(0, st, N_MC), rng.normal(0, sp, N_MC), rng.normal(0, sr, N_MC)
    rel = rot(tb - e, OFFSET) + (rb - nr)[:, None] * u(ab - e - n)   # l - p given the measurement
    m, Jb, Rv = est._init_model(np.array([rb]), np.array([ab]), tb)
    np.testing.assert_allclose(m[0], rel.mean(axis=0), atol=0.02)
    d = rel - m[0]
    np.testing.assert_allclose(-Jb[0], (d * e[:, None]).mean(axis=0) / st ** 2, rtol=0.02, atol=0.02)
    np.testing.assert_allclose(Rv[0], np.cov((d + e[:, None] * Jb[0]).T), rtol=0.03, atol=2e-3)


def test_nuisance_state_algebra_equals_dense_filterpy_on_x_and_e():
    cfg = LMKFCorrConfig(sigma_theta_rad=0.06, sigma_G_rad=0.03, sigma_phi_rad=0.02, sigma_r_m=0.2,
                         sensor_offset_m=(1.0, 0.3), initial_position_std_m=0.4, initial_capacity=1)
    est = LMKFCorrelated(cfg)
    th0 = 0.3
    est.update(Detections(np.array([8.0, 12.0]), np.array([0.2, -0.5]), np.array([0, 1]), th0))
    for k in range(3):
        est.predict(Control(2.0, 0.1, th0 + 0.01 * k), 0.1)
    x0, P0 = est.mean, est.covariance
    theta = 0.35
    r = np.array([7.5, 11.0, 15.0])
    b = np.array([0.25, -0.45, 1.0])
    ids = np.array([0, 1, 2])
    v, G, dt = 2.0, 0.12, 0.1
    est.update(Detections(r, b, ids, theta))
    est.predict(Control(v, G, theta), dt)

    # dense reference on z = [x; e]
    n = x0.size
    z = np.concatenate([x0, [0.0]])
    Pz = np.zeros((n + 1, n + 1))
    Pz[:n, :n] = P0
    Pz[n, n] = cfg.sigma_theta_rad ** 2
    zeta = est._zeta(r, b, theta)
    s = x0[:2] + rot(theta, cfg.sensor_offset_m)
    for i in (0, 1):
        d = x0[2 + 2 * i: 4 + 2 * i] - s
        J, Rv, _ = est._noise_model(np.array([np.hypot(*d)]), np.array([math.atan2(d[1], d[0])]), theta)
        H = np.zeros((2, n + 1))
        H[:, 0:2] = -np.eye(2)
        H[:, 2 + 2 * i: 4 + 2 * i] = np.eye(2)
        H[:, n] = J[0]
        kf = KalmanFilter(dim_x=n + 1, dim_z=2)
        kf.x, kf.P, kf.H, kf.R = z.copy(), Pz.copy(), H, Rv[0]
        kf.update(zeta[i])
        z, Pz = kf.x.copy(), kf.P.copy()
    m, Jb, Rvb = est._init_model(r[2:], theta + b[2:], theta)
    T = np.zeros((n + 3, n + 1))          # [x; l; e] = T [x; e] + [0; m; 0]
    T[:n, :n] = np.eye(n)
    T[n:n + 2, 0:2] = np.eye(2)
    T[n:n + 2, n] = -Jb[0]
    T[n + 2, n] = 1.0
    z = T @ z + np.concatenate([np.zeros(n), m[0], [0.0]])
    Pz = T @ Pz @ T.T
    Pz[n:n + 2, n:n + 2] += Rvb[0]
    a = theta + G
    lam_m = math.exp(-(cfg.sigma_theta_rad ** 2 + cfg.sigma_G_rad ** 2) / 2)
    uk = v * dt * u(a) / lam_m
    Gk = dt * np.array([[math.cos(a), -v * math.sin(a)], [math.sin(a), v * math.cos(a)]])
    F = np.eye(n + 3)
    F[0:2, n + 2] = -Gk[:, 1]                  # p' = p - g2 e
    z = F @ z
    z[0:2] += uk
    Pz = F @ Pz @ F.T
    Pz[0:2, 0:2] += Gk @ np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2]) @ Gk.T
    np.testing.assert_allclose(est.mean, z[:n + 2], atol=1e-9, rtol=0)
    np.testing.assert_allclose(est.covariance, Pz[:n + 2, :n + 2], atol=1e-9, rtol=0)


def _mean_nees(name, deg, seeds=30):
    log = square_log(1200)
    noise = lmkf.NoiseConfig.from_degrees(sigma_theta_deg=deg, sigma_G_deg=deg)
    return metrics.nees_consistency(np.array([lmkf.replay(with_noise(log, noise, s), name, seed=s).nees
                                              for s in range(seeds)]))


def test_lmkf_corr_is_consistent_at_one_degree():
    c = _mean_nees("lmkf_corr", 1.0)
    assert c.inside and c.fraction_inside > 0.9, c


def test_lmkf_corr_is_consistent_at_five_degrees_where_lmkf_is_not():
    corr, plain = _mean_nees("lmkf_corr", 5.0), _mean_nees("lmkf", 5.0)
    assert corr.inside, corr
    assert plain.mean > plain.upper, plain


def test_invalid_switch_is_rejected():
    with pytest.raises(ValueError, match="compass_nuisance"):
        lmkf.make_estimator("lmkf_corr", compass_nuisance="yes")
