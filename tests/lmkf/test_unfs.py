"""Unscented FastSLAM against independent unscented computations (filterpy), and its particle
bookkeeping: resampling copies, the N_eff threshold, finite weights, PSD covariances, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter, unscented_transform
from filterpy.monte_carlo import stratified_resample, systematic_resample

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.landmarks import landmark_position
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import make_estimator
from lmkf_gym.lmkf.replay import build_estimator, replay
from lmkf_gym.lmkf.unfs import EPS, UnFSConfig, UnscentedFastSLAM, resample_indices, sut_weights
from lmkf_gym.lmkf.vehicle import motion, observe
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise

ALPHA, BETA, KAPPA = 0.9, 2.0, 0.0


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _merwe(n, kappa_extra=0.0):
    """filterpy sigma points with the code's spread: chol((n + lambda) P + eps I)."""
    sqrt = lambda A: np.linalg.cholesky(A + EPS * np.eye(A.shape[0])).T  # noqa: E731 (rows = columns of L)
    return MerweScaledSigmaPoints(n, ALPHA, BETA, KAPPA + kappa_extra, sqrt_method=sqrt)


def _spd(rng, n, scale):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + n * np.eye(n)) / n


def _one_particle(**kw):
    cfg = UnFSConfig(n_particles=1, sigma_v_mps=0.3, sigma_G_rad=math.radians(3), sigma_r_m=0.2,
                     sigma_phi_rad=math.radians(2), **kw)
    return UnscentedFastSLAM(cfg)


def test_sut_weights_equal_filterpy_merwe_weights_with_the_codes_lambda_shift():
    for n, shift in ((5, 2.0), (5, 0.0), (4, 0.0), (2, 0.0)):
        wm, wc, c = sut_weights(n, ALPHA, BETA, KAPPA, shift)
        ref = MerweScaledSigmaPoints(n, ALPHA, BETA, KAPPA + shift / ALPHA ** 2)
        np.testing.assert_allclose(wm, ref.Wm, rtol=0, atol=1e-12)
        np.testing.assert_allclose(wc, ref.Wc, rtol=0, atol=1e-12)
        assert c == pytest.approx(ref.alpha ** 2 * (n + ref.kappa))
    # the code's numbers (setconfigfile.m): lambda_r = 0.81 * 5 - 5 + 2 = 1.05
    wm, wc, c = sut_weights(5, ALPHA, BETA, KAPPA, 2.0)
    assert c == pytest.approx(6.05) and wm[0] == pytest.approx(1.05 / 6.05)


def test_vehicle_prediction_equals_filterpy_unscented_transform():
    rng = np.random.default_rng(3)
    est = _one_particle()
    xv = np.array([3.0, -2.0, 0.7])
    Pv = _spd(rng, 3, 0.05)
    est.xv[0], est.Pv[0] = xv, Pv
    v, G, dt, D = 2.5, 0.2, 0.1, est.config.wheelbase_m
    est.predict(Control(v, G), dt)

    points = _merwe(5, kappa_extra=2.0 / ALPHA ** 2)
    Q = np.diag([0.3 ** 2, math.radians(3) ** 2])
    x_aug = np.concatenate([xv, [0.0, 0.0]])
    P_aug = np.block([[Pv, np.zeros((3, 2))], [np.zeros((2, 3)), Q]])
    sig = points.sigma_points(x_aug, P_aug)
    out = np.array([motion(s[:3], v + s[3], G + s[4], dt, D) for s in sig])
    mean, cov = unscented_transform(out, points.Wm, points.Wc)
    np.testing.assert_allclose(est.xv[0], mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.Pv[0], cov, rtol=0, atol=1e-12)


def test_vehicle_prediction_wraps_heading_through_pi():
    """Heading at pi - 0.01 turning left: the sigma points straddle +-pi; the mean and covariance
    equal the unwrapped transform (computed here with the headings unwrapped by hand)."""
    rng = np.random.default_rng(4)
    est = _one_particle()
    xv = np.array([0.0, 0.0, math.pi - 0.01])
    Pv = _spd(rng, 3, 0.01)
    est.xv[0], est.Pv[0] = xv, Pv
    v, G, dt, D = 3.0, 0.3, 0.1, est.config.wheelbase_m
    est.predict(Control(v, G), dt)
    points = _merwe(5, kappa_extra=2.0 / ALPHA ** 2)
    Q = np.diag([0.3 ** 2, math.radians(3) ** 2])
    sig = points.sigma_points(np.concatenate([xv, [0, 0]]),
                              np.block([[Pv, np.zeros((3, 2))], [np.zeros((2, 3)), Q]]))
    out = np.array([motion(s[:3], v + s[3], G + s[4], dt, D) for s in sig])
    assert out[:, 2].max() > 3.0 and out[:, 2].min() < -3.0      # straddles the cut
    out[:, 2] = np.unwrap(out[:, 2])
    mean, cov = unscented_transform(out, points.Wm, points.Wc)
    assert -math.pi <= est.xv[0, 2] < math.pi
    np.testing.assert_allclose(est.xv[0, :2], mean[:2], atol=1e-12)
    assert _wrap(est.xv[0, 2] - mean[2]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(est.Pv[0], cov, rtol=0, atol=1e-12)


def _map_one_landmark(est, lm, lP, xv, Pv):
    """Give the single particle one landmark (id 0) with the given prior and the given pose."""
    est.update(Detections(np.array([5.0]), np.array([0.1]), np.array([0])))
    est.lm[0, 0], est.lP[0, 0] = lm, lP
    est.xv[0], est.Pv[0] = xv, Pv


def test_proposal_and_weight_equal_filterpy_ukf_update_over_pose_and_landmark():
    rng = np.random.default_rng(5)
    est = _one_particle()
    xv, Pv = np.array([1.0, 2.0, 0.4]), _spd(rng, 3, 0.04)
    lm, lP = np.array([9.0, 6.0]), _spd(rng, 2, 0.3)
    _map_one_landmark(est, lm, lP, xv, Pv)
    z = np.array([8.7, 0.05])
    R = est.R

    ukf = UnscentedKalmanFilter(dim_x=5, dim_z=2, dt=1.0, fx=lambda s, dt: s,
                                hx=lambda s: observe(s[:3], s[3:]), points=_merwe(5, 2.0 / ALPHA ** 2))
    ukf.x = np.concatenate([xv, lm])
    ukf.P = np.block([[Pv, np.zeros((3, 2))], [np.zeros((2, 3)), lP]])
    ukf.Q = np.zeros((5, 5))
    ukf.R = R
    ukf.predict()          # identity: keeps x and P, stores the sigma points of the prior
    ukf.update(z)

    # the weight factor: call the proposal step alone on the same prior
    twin = _one_particle()
    _map_one_landmark(twin, lm, lP, xv, Pv)
    twin.logw[:] = 0.0
    matched = np.ones((1, 1), dtype=bool)
    twin._proposals(matched, np.array([0]), np.array([0]), np.array([0]), z[None, :])
    np.testing.assert_allclose(twin.xv[0], ukf.x[:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(twin.Pv[0], ukf.P[:3, :3], rtol=0, atol=1e-9)
    assert twin.logw[0] == pytest.approx(ukf.log_likelihood, abs=1e-9)

    # the full update keeps the refined proposal as its pose posterior, then samples from it
    est.update(Detections(z[:1], z[1:], np.array([0])))
    post_x, post_P = est._post
    np.testing.assert_allclose(post_x[0], ukf.x[:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(post_P[0], ukf.P[:3, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.pose_cov, ukf.P[:3, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.Pv[0], EPS * np.eye(3))                 # sampled: P_v <- eps I


def test_landmark_update_equals_filterpy_ukf_with_noise_in_the_sigma_points():
    rng = np.random.default_rng(6)
    est = _one_particle()
    lm, lP = np.array([9.0, 6.0]), _spd(rng, 2, 0.3)
    _map_one_landmark(est, lm, lP, np.array([1.0, 2.0, 0.4]), _spd(rng, 3, 0.04))
    z = np.array([8.7, 0.05])
    est.update(Detections(z[:1], z[1:], np.array([0])))
    pose = est.xv[0].copy()                           # the sampled pose, exact for the landmark update

    ukf = UnscentedKalmanFilter(dim_x=4, dim_z=2, dt=1.0, fx=lambda s, dt: s,
                                hx=lambda s: observe(pose, s[:2]) + s[2:], points=_merwe(4))
    ukf.x = np.concatenate([lm, [0.0, 0.0]])
    ukf.P = np.block([[lP, np.zeros((2, 2))], [np.zeros((2, 2)), est.R]])
    ukf.Q = np.zeros((4, 4))
    ukf.R = np.zeros((2, 2))
    ukf.predict()
    ukf.update(z)
    np.testing.assert_allclose(est.lm[0, 0], ukf.x[:2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.lP[0, 0], ukf.P[:2, :2], rtol=0, atol=1e-9)


def test_new_landmark_is_the_unscented_transform_of_the_inverse_observation():
    est = _one_particle()
    est.xv[0] = [2.0, -1.0, 0.3]
    r, b = 12.0, -0.4
    est.update(Detections(np.array([r]), np.array([b]), np.array([7])))
    pose = est.xv[0]                                      # sampled before adding
    points = MerweScaledSigmaPoints(2, ALPHA, BETA, KAPPA)
    sig = points.sigma_points(np.array([r, b]), est.R)
    out = np.array([landmark_position(pose, s[0], s[1]) for s in sig])
    mean, cov = unscented_transform(out, points.Wm, points.Wc)
    np.testing.assert_allclose(est.landmark_means[0], mean, atol=1e-12)
    np.testing.assert_allclose(est.landmark_covs[0], cov, atol=1e-12)
    assert est.landmark_ids.tolist() == [7]


@pytest.mark.parametrize("kind, ref", [("stratified", stratified_resample), ("systematic", systematic_resample)])
def test_resample_indices_equal_filterpys_resamplers(kind, ref):
    rng = np.random.default_rng(7)
    for trial in range(50):
        N = int(rng.integers(1, 12))
        w = rng.random(N) ** 3
        w /= w.sum()
        np.random.seed(trial)
        expected = ref(w)
        np.random.seed(trial)
        positions = ((np.random.random(N) + np.arange(N)) / N if kind == "stratified"
                     else (np.random.random() + np.arange(N)) / N)
        np.testing.assert_array_equal(resample_indices(w, positions), expected)


def _weights_with_neff(N, neff):
    """Weights [p, q, q, ...] with 1 / sum w^2 = neff."""
    # p^2 + (1 - p)^2 / (N - 1) = 1 / neff, p >= 1/N
    a, b, c = 1 + 1 / (N - 1), -2 / (N - 1), 1 / (N - 1) - 1 / neff
    p = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    w = np.full(N, (1 - p) / (N - 1))
    w[0] = p
    return w


def test_resampling_triggers_only_below_half_the_particles():
    est = make_estimator("unfs", n_particles=5, seed=1)
    for neff, expect in ((2.6, False), (2.51, False), (2.49, True), (1.2, True)):
        est.logw = np.log(_weights_with_neff(5, neff))
        assert est.effective_particles() == pytest.approx(neff)
        before = est.stats.resamples
        idx = est._maybe_resample()
        assert (idx is not None) == expect
        assert est.stats.resamples - before == int(expect)
        if expect:
            np.testing.assert_allclose(est.weights, 0.2)


def test_resampled_particles_share_no_arrays():
    log = with_noise(square_log(1200), NoiseConfig(), seed=2)
    est = build_estimator("unfs", log)
    replay(log.truncated(400), est)
    assert est.n_landmarks > 0
    est.logw = np.array([0.0, -60.0, -60.0, -60.0, -60.0])     # every copy comes from particle 0
    old = dict(xv=est.xv, Pv=est.Pv, lm=est.lm, lP=est.lP, nlm=est.nlm)
    idx = est._maybe_resample()
    assert idx.tolist() == [0, 0, 0, 0, 0]
    for name, arr in old.items():
        assert not np.shares_memory(getattr(est, name), arr), name
    lm1, lP1, xv1, Pv1 = est.lm[1].copy(), est.lP[1].copy(), est.xv[1].copy(), est.Pv[1].copy()
    est.lm[0] += 100.0
    est.lP[0] *= 7.0
    est.xv[0] += 1.0
    est.Pv[0] *= 3.0
    np.testing.assert_array_equal(est.lm[1], lm1)
    np.testing.assert_array_equal(est.lP[1], lP1)
    np.testing.assert_array_equal(est.xv[1], xv1)
    np.testing.assert_array_equal(est.Pv[1], Pv1)
    # and the particles evolve independently afterwards (own pose samples)
    k0 = 400
    epoch = {int(k): j for j, k in enumerate(log.obs_steps)}
    for k in range(k0, k0 + 60):
        if k in epoch:
            _, r, b, i = log.epoch(epoch[k])
            est.update(Detections(r, b, i))
        est.predict(Control(log.speed[k], log.steering[k]), log.dt[k])
    assert len({tuple(x) for x in np.round(est.xv, 12)}) > 1


def test_zero_noise_follows_the_true_path():
    log = square_log(1200)                                   # noise-free sensor values
    noise = NoiseConfig.noiseless()
    est = build_estimator("unfs", log, noise)                # assumed sigmas floored at 1e-6
    res = replay(log, est)
    assert res.metrics["max_position_error_m"] < 1e-3
    assert res.metrics["rmse_landmarks_m"] < 1e-3
    assert est.stats.weight_resets == 0 and est.stats.covariance_repairs == 0
    assert np.max(np.abs(_wrap(res.pose[:, 2] - log.true_pose[:, 2]))) < 1e-4


def _psd(P, tol=1e-9):
    P = np.asarray(P)
    scale = max(1.0, float(np.abs(P).max()))
    if not np.all(np.isfinite(P)) or np.abs(P - np.swapaxes(P, -1, -2)).max() > 1e-12 * scale:
        return False
    return bool(np.linalg.eigvalsh(P).min() >= -tol * scale)


def test_long_replay_keeps_weights_finite_covariances_psd_and_headings_wrapped():
    log = with_noise(square_log(10_000, loops=9), NoiseConfig(), seed=3)
    assert log.n_steps == 10_000
    est = build_estimator("unfs", log)
    epoch = {int(k): j for j, k in enumerate(log.obs_steps)}
    crossings, worst = 0, 0.0
    for k in range(log.n_steps):
        if k in epoch:
            _, r, b, i = log.epoch(epoch[k])
            est.update(Detections(r, b, i))
            assert np.all(np.isfinite(est.logw)) and est.weights.sum() == pytest.approx(1.0)
        th = est.pose[2]
        assert -math.pi <= th <= math.pi
        worst = max(worst, abs(_wrap(th - log.true_pose[k, 2])))
        if k % 50 == 0:
            assert _psd(est.pose_cov)
        if k and abs(log.true_pose[k, 2] - log.true_pose[k - 1, 2]) > math.pi:
            crossings += 1
        est.predict(Control(log.speed[k], log.steering[k]), log.dt[k])
    assert crossings >= 8
    assert worst < math.radians(10)
    assert _psd(est.Pv) and _psd(est.lP[:, :est.n_landmarks])
    assert np.all(np.isfinite(est.lm)) and est.stats.weight_resets == 0
    assert est.stats.resamples > 0


def test_same_seed_same_result_other_seed_other_result():
    log = with_noise(square_log(1200), NoiseConfig(), seed=5)
    a = replay(log, build_estimator("unfs", log, estimator_config=dict(seed=11)))
    b = replay(log, build_estimator("unfs", log, estimator_config=dict(seed=11)))
    c = replay(log, build_estimator("unfs", log, estimator_config=dict(seed=12)))
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.position_cov, b.position_cov)
    np.testing.assert_array_equal(a.map_means, b.map_means)
    assert not np.array_equal(a.pose, c.pose)


@pytest.mark.parametrize("seed", [0, 3])
def test_unknown_association_maps_each_landmark_once_and_tracks(seed):
    """Per-particle gated NN (no ids), before the loop closes: one map entry per landmark.

    (At the loop closure of this square, a 5-particle UnFS whose pose has drifted by metres
    while its particles' pose covariances are centimetres makes duplicates; that is the
    algorithm, measured in the report, not tested here.)"""
    log = with_noise(square_log(1200).truncated(1000), NoiseConfig(), seed=seed)
    unknown = replay(log, "unfs", estimator_config=dict(known_association=False))
    n_true = np.unique(log.det_id).size
    assert abs(unknown.metrics["landmarks"] - n_true) <= 2
    assert unknown.metrics["landmarks_matched"] >= n_true - 2
    assert unknown.metrics["rmse_position_m"] < 2.0


def test_pose_is_the_weighted_circular_mean_and_mixture_covariance():
    est = make_estimator("unfs", n_particles=3)
    est.xv = np.array([[1.0, 2.0, math.pi - 0.1], [2.0, 1.0, -math.pi + 0.1], [0.0, 0.0, math.pi - 0.2]])
    est.Pv = np.stack([np.eye(3) * s for s in (0.1, 0.2, 0.3)])
    est.logw = np.log(np.array([0.5, 0.3, 0.2]))
    est._moments = None
    w = np.array([0.5, 0.3, 0.2])
    th = math.atan2(w @ np.sin(est.xv[:, 2]), w @ np.cos(est.xv[:, 2]))
    mean = np.array([w @ est.xv[:, 0], w @ est.xv[:, 1], th])
    np.testing.assert_allclose(est.pose, mean, atol=1e-12)
    d = est.xv - mean
    d[:, 2] = _wrap(d[:, 2])
    cov = sum(w[i] * (est.Pv[i] + np.outer(d[i], d[i])) for i in range(3))
    np.testing.assert_allclose(est.pose_cov, cov, atol=1e-12)
    np.testing.assert_allclose(est.position_cov, cov[:2, :2], atol=1e-12)


def test_all_weights_underflowing_resets_to_uniform_and_is_counted():
    est = make_estimator("unfs", n_particles=4)
    est.logw = np.full(4, -np.inf)
    est._normalise()
    np.testing.assert_allclose(est.weights, 0.25)
    assert est.stats.weight_resets == 1


@pytest.mark.parametrize("field, value", [("resampling", "multinomial"), ("n_particles", 0),
                                          ("alpha", 0.0), ("resample_threshold", 1.5),
                                          ("sigma_r_m", -0.1), ("seed", 1.5)])
def test_bad_config_is_a_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        make_estimator("unfs", **{field: value})


def test_registry_builds_unfs_with_the_papers_five_particles():
    est = lmkf.make_estimator("unfs")
    assert isinstance(est, UnscentedFastSLAM) and est.n_particles == 5
    assert est.config.alpha == 0.9 and est.config.beta == 2.0 and est.config.kappa == 0.0
    assert est.config.resampling == "stratified" and est.pose_cov.shape == (3, 3)


def _kim_batch(xv, Pv, lms, lPs, zs, R):
    """sample_proposaluf.m written out with filterpy's sigma points: per feature the SUT of
    [x_v; x_f] (n = 5, the code's lambda + 2), deviations stacked into one 2k-vector per sigma
    point, S = sum W_c a a^T + blkdiag(R), U = sum W_c (X - x_v) a^T, K = U S^-1."""
    pts = _merwe(5, 2.0 / ALPHA ** 2)
    Wm, Wc = pts.Wm, pts.Wc
    A, zhat, nus, X = [], [], [], None
    for lm, lP, z in zip(lms, lPs, zs):
        P = np.block([[Pv, np.zeros((3, 2))], [np.zeros((2, 3)), lP]])
        sig = pts.sigma_points(np.concatenate([xv, lm]), P)            # (11, 5)
        X = sig[:, :3]
        Zi = np.array([observe(s[:3], s[3:]) for s in sig])
        Zi[:, 1] = _wrap(Zi[:, 1] - Zi[0, 1])
        zh = Wm @ Zi
        A.append(Zi - zh)
        nu = z - zh
        nu[1] = _wrap(nu[1] - observe(sig[0, :3], sig[0, 3:])[1])
        nus.append(nu)
    A = np.concatenate(A, axis=1)                                      # (11, 2k)
    k = len(lms)
    S = sum(Wc[q] * np.outer(A[q], A[q]) for q in range(11)) + np.kron(np.eye(k), R)
    U = sum(Wc[q] * np.outer(X[q] - xv, A[q]) for q in range(11))
    K = U @ np.linalg.inv(S)
    nu = np.concatenate(nus)
    ll = -0.5 * (nu @ np.linalg.solve(S, nu) + np.linalg.slogdet(S)[1]) - k * math.log(2 * math.pi)
    return xv + K @ nu, Pv - K @ U.T, ll


@pytest.mark.parametrize("k", [1, 3])
def test_batch_proposal_equals_kims_stacked_update(k):
    rng = np.random.default_rng(11)
    est = _one_particle(proposal="batch")
    est.update(Detections(np.array([5.0, 7.0, 9.0]), np.array([0.1, -0.4, 0.8]), np.array([0, 1, 2])))
    xv, Pv = np.array([1.0, 2.0, 0.4]), _spd(rng, 3, 0.04)
    lms = np.array([[9.0, 6.0], [4.0, -3.0], [-2.0, 8.0]])
    lPs = np.stack([_spd(rng, 2, 0.3) for _ in range(3)])
    est.lm[0, :3], est.lP[0, :3] = lms, lPs
    est.xv[0], est.Pv[0] = xv, Pv
    est.logw[:] = 0.0
    zs = np.array([observe(xv, lm) for lm in lms]) + [[0.3, 0.02], [-0.2, -0.03], [0.1, 0.04]]
    x_ref, P_ref, ll_ref = _kim_batch(xv, Pv, lms[:k], lPs[:k], zs[:k], est.R)
    matched = np.ones((1, k), dtype=bool)
    est._proposals(matched, np.zeros(k, dtype=int), np.arange(k), np.arange(k), zs[:k])
    np.testing.assert_allclose(est.xv[0], x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.Pv[0], P_ref, rtol=0, atol=1e-9)
    assert est.logw[0] == pytest.approx(ll_ref, abs=1e-9)
    if k > 1:   # the sequential default differs (no cross-terms between the landmarks)
        seq = _one_particle()
        seq.update(Detections(np.array([5.0, 7.0, 9.0]), np.array([0.1, -0.4, 0.8]), np.array([0, 1, 2])))
        seq.lm[0, :3], seq.lP[0, :3], seq.xv[0], seq.Pv[0] = lms, lPs, xv, Pv
        seq._proposals(matched, np.zeros(k, dtype=int), np.arange(k), np.arange(k), zs[:k])
        assert np.abs(seq.xv[0] - x_ref).max() > 1e-6


def test_proposal_choice_is_checked():
    with pytest.raises(ValueError, match="proposal must be one of"):
        UnFSConfig(proposal="joint")
