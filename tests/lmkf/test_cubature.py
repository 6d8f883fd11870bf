"""CKF and ICKF SLAM against textbook and dense full-state cubature computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import spherical_radial_sigmas
from scipy.linalg import block_diag

from gaussian_slam_helpers import f_motion, g_init, h_obs, loop_log, run, wrap
from lmkf_gym.lmkf.cubature import CKF, ICKF, CKFConfig
from lmkf_gym.lmkf.ekf import EKF
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import make_estimator


def circ_mean(values, centre):
    return wrap(centre + np.mean(wrap(np.asarray(values) - centre)))


def set_state(est, x, P, ids=None):
    """Overwrite an estimator's state with (x, P) (landmarks given ids 0..)."""
    m = est.map
    L = (x.size - 3) // 2
    if m.n_landmarks < L:
        m.add_landmarks(list(range(m.n_landmarks, L)) if ids is None else ids[m.n_landmarks:])
    m.x[...] = x
    m.P[...] = P


def random_state(rng, n_landmarks):
    x = np.concatenate([[1.0, -2.0, 3.0], rng.uniform(-15, 15, 2 * n_landmarks)])
    A = rng.normal(size=(x.size, x.size)) * 0.15
    P = A @ A.T + 0.01 * np.eye(x.size)
    P[:3, :3] += np.diag([0.2, 0.1, 0.02])
    return x, P


# -- textbook CKF (filterpy's spherical-radial points over the whole given vector) ----------
def textbook_predict(x, P, v, G, dt, D, Q):
    n = x.size
    pts = spherical_radial_sigmas(np.r_[x, 0.0, 0.0], block_diag(P, Q))
    Y = []
    for p in pts:
        y = p[:n].copy()
        y[:3] = f_motion(p[:3], v + p[n], G + p[n + 1], dt, D)
        Y.append(y)
    Y = np.array(Y)
    mean = Y.mean(axis=0)
    mean[2] = circ_mean(Y[:, 2], f_motion(x[:3], v, G, dt, D)[2])
    dY = Y - mean
    dY[:, 2] = wrap(dY[:, 2])
    return mean, dY.T @ dY / len(pts)


def textbook_update(x, P, z, j, R, offset=(0.0, 0.0)):
    pts = spherical_radial_sigmas(x, P)
    i = 3 + 2 * j
    Z = np.array([h_obs(p[:3], p[i:i + 2], offset) for p in pts])
    zc = h_obs(x[:3], x[i:i + 2], offset)
    zbar = np.array([Z[:, 0].mean(), circ_mean(Z[:, 1], zc[1])])
    dZ = Z - zbar
    dZ[:, 1] = wrap(dZ[:, 1])
    Pzz = dZ.T @ dZ / len(pts) + R
    dX = pts - x
    dX[:, 2] = wrap(dX[:, 2])
    Pxz = dX.T @ dZ / len(pts)
    K = Pxz @ np.linalg.inv(Pzz)
    nu = np.array([z[0] - zbar[0], wrap(z[1] - zbar[1])])
    x = x + K @ nu
    x[2] = wrap(x[2])
    return x, P - K @ Pzz @ K.T


# -- dense full-state LRKF with the cubature rule on the nonlinear sub-vector ---------------
class DenseSubspaceCKF:
    """Full-state points: x +- sqrt(d) S e_k with S = P[:, a] chol(P_aa)^-T (the conditional
    mean of the whole state moves with the nonlinear sub-vector a), textbook moment formulas
    over the full vectors, plus the conditional covariance P - S S^T that the identity part
    carries unchanged (Greiff et al., arXiv:2009.07571)."""

    def __init__(self, cfg, x, P):
        self.cfg, self.x, self.P = cfg, x.copy(), P.copy()
        self.Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
        self.R = np.diag([cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2])
        self.index = {}

    def _points(self, a, noise_cov):
        """Full-state points (2d, n) and noise values (2d, q) for sub-vector a and noise."""
        n, q = self.x.size, noise_cov.shape[0]
        d = len(a) + q
        L = np.linalg.cholesky(self.P[np.ix_(a, a)])
        S = np.linalg.solve(L, self.P[a, :]).T            # n x |a|, S S^T = P_:a P_aa^-1 P_a:
        cols = [(S[:, k], np.zeros(q)) for k in range(len(a))]
        cols += [(np.zeros(n), np.sqrt(noise_cov[k, k]) * np.eye(q)[k]) for k in range(q)]
        X = np.array([self.x + s * math.sqrt(d) * c for s in (1, -1) for c, _ in cols])
        W = np.array([s * math.sqrt(d) * w for s in (1, -1) for _, w in cols])
        return X, W, S

    def predict(self, v, G, dt):
        X, W, S = self._points([0, 1, 2], self.Q)
        D = self.cfg.wheelbase_m
        Y = X.copy()
        for k in range(len(X)):
            Y[k, :3] = f_motion(X[k, :3], v + W[k, 0], G + W[k, 1], dt, D)
        mean = Y.mean(axis=0)
        mean[2] = circ_mean(Y[:, 2], f_motion(self.x[:3], v, G, dt, D)[2])
        dY = Y - mean
        dY[:, 2] = wrap(dY[:, 2])
        self.P = dY.T @ dY / len(Y) + (self.P - S @ S.T)
        self.x = mean

    def update(self, r, b, ids):
        new = []
        for rr, bb, i in zip(r, b, ids):
            if int(i) not in self.index:
                new.append((rr, bb, int(i)))
                continue
            j = self.index[int(i)]
            X, _, _ = self._points([0, 1, 2, j, j + 1], np.zeros((0, 0)))
            Z = np.array([h_obs(p[:3], p[j:j + 2]) for p in X])
            zc = h_obs(self.x[:3], self.x[j:j + 2])
            zbar = np.array([Z[:, 0].mean(), circ_mean(Z[:, 1], zc[1])])
            dZ = Z - zbar
            dZ[:, 1] = wrap(dZ[:, 1])
            Pzz = dZ.T @ dZ / len(X) + self.R
            Pxz = (X - self.x).T @ dZ / len(X)
            K = Pxz @ np.linalg.inv(Pzz)
            self.x = self.x + K @ np.array([rr - zbar[0], wrap(bb - zbar[1])])
            self.x[2] = wrap(self.x[2])
            self.P = self.P - K @ Pzz @ K.T
            self.P = 0.5 * (self.P + self.P.T)
        for rr, bb, i in new:
            X, W, S = self._points([0, 1, 2], self.R)
            n = self.x.size
            Y = np.array([np.r_[p, g_init(p[:3], (rr + w[0], bb + w[1]))] for p, w in zip(X, W)])
            mean = Y.mean(axis=0)
            dY = Y - mean
            resid = np.zeros((n + 2, n + 2))
            resid[:n, :n] = self.P - S @ S.T
            self.P = dY.T @ dY / len(Y) + resid
            self.x = mean
            self.index[i] = n

    def pseudo_measurement(self, r, b, i):
        """(nu, H) with H = (P^-1 Pxz)^T from the full-state cubature cross-covariance."""
        j = self.index[int(i)]
        X, _, _ = self._points([0, 1, 2, j, j + 1], np.zeros((0, 0)))
        Z = np.array([h_obs(p[:3], p[j:j + 2]) for p in X])
        zc = h_obs(self.x[:3], self.x[j:j + 2])
        zbar = np.array([Z[:, 0].mean(), circ_mean(Z[:, 1], zc[1])])
        dZ = Z - zbar
        dZ[:, 1] = wrap(dZ[:, 1])
        Pxz = (X - self.x).T @ dZ / len(X)
        H = np.linalg.solve(self.P, Pxz).T
        return np.array([r - zbar[0], wrap(b - zbar[1])]), H


# -- tests -------------------------------------------------------------------------------
def test_ckf_predict_equals_textbook_ckf_with_an_empty_map():
    rng = np.random.default_rng(0)
    est = CKF()
    x, P = random_state(rng, 0)
    set_state(est, x, P)
    est.predict(Control(2.0, 0.3), 0.1)
    mean, cov = textbook_predict(x, P, 2.0, 0.3, 0.1, 1.0, est.Q)
    np.testing.assert_allclose(est.mean, mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.covariance, cov, rtol=0, atol=1e-12)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.5, 0.25)])
def test_ckf_update_equals_textbook_full_state_ckf_for_pose_and_one_landmark(offset):
    # The whole state is the cubature sub-vector: the shortcut must be the textbook CKF.
    rng = np.random.default_rng(1)
    est = CKF(CKFConfig(sensor_offset_m=offset))
    x, P = random_state(rng, 1)
    set_state(est, x, P, ids=[7])
    z = h_obs(x[:3], x[3:5], offset) + np.array([0.3, 0.05])
    est.update(Detections(np.array([z[0]]), np.array([z[1]]), np.array([7])))
    xr, Pr = textbook_update(x, P, z, 0, est.R, offset)
    np.testing.assert_allclose(est.mean, xr, rtol=0, atol=1e-11)
    np.testing.assert_allclose(est.covariance, Pr, rtol=0, atol=1e-11)


def _warm(est, log, k0):
    run(est, log, n_steps=k0)
    return est


def test_ckf_equals_dense_full_state_cubature_with_the_linear_substructure():
    log = loop_log(n_landmarks=10, n_steps=500, seed=11)
    k0 = 25                                   # past the first epoch, so that P_aa is PD
    est = _warm(CKF(), log, k0)
    ref = DenseSubspaceCKF(est.config, est.mean, est.covariance)
    ref.index = {int(i): 3 + 2 * k for k, i in enumerate(est.landmark_ids)}
    n0 = est.n_landmarks
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    worst = 0.0
    for k in range(k0, log.n_steps):
        if k in epochs:
            _, r, b, i = log.epoch(epochs[k])
            est.update(Detections(r, b, i))
            ref.update(r, b, i)
        est.predict(Control(log.speed[k], log.steering[k]), log.dt[k])
        ref.predict(log.speed[k], log.steering[k], log.dt[k])
        dx = est.mean - ref.x
        dx[2] = wrap(dx[2])
        worst = max(worst, np.abs(dx).max(), np.abs(est.covariance - ref.P).max())
    assert est.state_size == ref.x.size
    assert est.n_landmarks > n0               # augmentation is covered too
    assert worst < 1e-9, worst


def test_ckf_on_a_nearly_linear_problem_matches_ekf_and_the_textbook_full_state_ckf():
    noise = NoiseConfig(sigma_v_mps=1e-4, sigma_G_rad=1e-5, sigma_r_m=1e-4, sigma_phi_rad=1e-5)
    log = loop_log(n_landmarks=8, n_steps=200, seed=12, noise=noise)
    cfg = dict(sigma_v_mps=1e-4, sigma_G_rad=1e-5, sigma_r_m=1e-4, sigma_phi_rad=1e-5)
    ckf = make_estimator("ckf", **cfg)
    ekf = make_estimator("ekf", **cfg)
    k0 = 25
    run(ckf, log, n_steps=k0)
    run(ekf, log, n_steps=k0)
    x, P = ckf.mean, ckf.covariance
    index = {int(i): 3 + 2 * k for k, i in enumerate(ckf.landmark_ids)}
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    for k in range(k0, log.n_steps):
        if k in epochs:
            _, r, b, ids = log.epoch(epochs[k])
            for rr, bb, i in zip(r, b, ids):
                if int(i) in index:
                    x, P = textbook_update(x, P, (rr, bb), (index[int(i)] - 3) // 2, ckf.R)
            ckf.update(Detections(r, b, ids))
            ekf.update(Detections(r, b, ids))
            if ckf.state_size != x.size:       # new landmarks: take them over from the CKF
                x = np.r_[x, ckf.mean[x.size:]]
                Pn = ckf.covariance
                Pn[:P.shape[0], :P.shape[0]] = P
                P = Pn
                index = {int(i): 3 + 2 * q for q, i in enumerate(ckf.landmark_ids)}
        ckf.predict(Control(log.speed[k], log.steering[k]), log.dt[k])
        ekf.predict(Control(log.speed[k], log.steering[k]), log.dt[k])
        x, P = textbook_predict(x, P, log.speed[k], log.steering[k], log.dt[k], 1.0, ckf.Q)
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    # textbook CKF over the whole state: equal up to the rule's 4th-order terms
    assert np.abs(wrap(ckf.mean - x)).max() < 1e-9
    assert np.abs((ckf.covariance - P) / scale).max() < 1e-6
    # EKF: equal up to second-order terms of the nonlinearity
    assert np.abs(wrap(ckf.mean - ekf.mean)).max() < 1e-6
    assert np.abs((ckf.covariance - ekf.covariance) / scale).max() < 1e-3


def _ickf_epoch(seed=13, n_det=5):
    log = loop_log(n_landmarks=12, n_steps=400, seed=seed)
    est = _warm(ICKF(), log, 141)              # several epochs in
    j = int(np.searchsorted(log.obs_steps, 141))
    k, r, b, ids = log.epoch(j)
    keep = np.isin(ids, est.landmark_ids)
    assert keep.sum() >= 3
    return est, r[keep], b[keep], ids[keep]


def test_ickf_update_equals_the_literal_information_form():
    est, r, b, ids = _ickf_epoch()
    ref = DenseSubspaceCKF(est.config, est.mean, est.covariance)
    ref.index = {int(i): 3 + 2 * q for q, i in enumerate(est.landmark_ids)}
    Y = np.linalg.inv(ref.P)
    y = Y @ ref.x
    Rinv = np.linalg.inv(ref.R)
    I_sum, i_sum = np.zeros_like(Y), np.zeros_like(y)
    for rr, bb, i in zip(r, b, ids):
        nu, H = ref.pseudo_measurement(rr, bb, i)       # H = (Y Pxz)^T, all from the prior
        I_sum += H.T @ Rinv @ H
        i_sum += H.T @ Rinv @ (nu + H @ ref.x)
    P_post = np.linalg.inv(Y + I_sum)
    x_post = P_post @ (y + i_sum)
    est.update(Detections(r, b, ids))
    scale = np.sqrt(np.outer(np.diag(P_post), np.diag(P_post)))
    assert np.abs(wrap(est.mean - x_post)).max() < 1e-8
    assert np.abs((est.covariance - P_post) / scale).max() < 1e-8


def test_ickf_equals_the_covariance_form_batch_update_of_the_epoch():
    est, r, b, ids = _ickf_epoch(seed=14)
    ref = DenseSubspaceCKF(est.config, est.mean, est.covariance)
    ref.index = {int(i): 3 + 2 * q for q, i in enumerate(est.landmark_ids)}
    pairs = [ref.pseudo_measurement(rr, bb, i) for rr, bb, i in zip(r, b, ids)]
    nu = np.concatenate([p[0] for p in pairs])
    H = np.vstack([p[1] for p in pairs])
    S = H @ ref.P @ H.T + block_diag(*[ref.R] * len(pairs))
    K = ref.P @ H.T @ np.linalg.inv(S)
    x_post = ref.x + K @ nu
    P_post = ref.P - K @ S @ K.T
    # the pseudo-measurement matrices are zero outside [pose, own landmark] (module docstring)
    for (_, Hj), i in zip(pairs, ids):
        j = ref.index[int(i)]
        mask = np.ones(ref.x.size, dtype=bool)
        mask[[0, 1, 2, j, j + 1]] = False
        assert np.abs(Hj[:, mask]).max() < 1e-8 * np.abs(Hj).max()
    est.update(Detections(r, b, ids))
    assert np.abs(wrap(est.mean - x_post)).max() < 1e-9
    np.testing.assert_allclose(est.covariance, P_post, rtol=0, atol=1e-9)


def test_ickf_single_detection_matches_ckf_on_a_nearly_linear_problem():
    rng = np.random.default_rng(2)
    x, P = random_state(rng, 3)
    P *= 1e-6
    cfg = dict(sigma_r_m=1e-3, sigma_phi_rad=1e-4)
    a, c = make_estimator("ickf", **cfg), make_estimator("ckf", **cfg)
    set_state(a, x, P)
    set_state(c, x, P)
    z = h_obs(x[:3], x[5:7]) + np.array([1e-3, 1e-4])
    det = Detections(np.array([z[0]]), np.array([z[1]]), np.array([1]))
    a.update(det)
    c.update(det)
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert np.abs(wrap(a.mean - c.mean)).max() < 1e-8
    assert np.abs((a.covariance - c.covariance) / scale).max() < 1e-3


@pytest.mark.parametrize("name", ["ckf", "ickf"])
def test_cubature_filters_track_as_well_as_ekf(name):
    log = loop_log(n_landmarks=20, n_steps=3001, seed=15)
    errs = {}
    for n in (name, "ekf"):
        e = make_estimator(n)
        sq = []
        run(e, log, every=10, check=lambda est, k: sq.append(np.sum((est.pose[:2] - log.true_pose[k, :2]) ** 2)))
        errs[n] = math.sqrt(np.mean(sq))
    assert errs[name] < 1.3 * errs["ekf"] + 0.05, errs


def test_invalid_detections_are_dropped_and_counted():
    est = ICKF()
    est.update(Detections(np.array([5.0, np.inf, 4.0]), np.array([0.1, 0.0, -4.0]), np.array([0, 1, 2])))
    assert est.stats.detections_dropped == 2
    assert est.n_landmarks == 1
