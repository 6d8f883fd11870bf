"""lmkf.isam2: the iSAM2 smoothing reference against a hand-built batch solve, on noise-free
data, causality, unknown association and the message without the gtsam extra."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf import registry
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise

gtsam = pytest.importorskip("gtsam")
from scipy.optimize import least_squares  # noqa: E402


# -- an independent batch solve of the same MAP problem (numpy + scipy) -------------------------
def _compose_inv(a, b):
    """a^-1 b for planar poses (3,)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], b[2] - a[2]])


def _logmap(p):
    """Pose2 logarithm (x, y, theta) -> (V^-1 t, theta)."""
    w = math.atan2(math.sin(p[2]), math.cos(p[2]))
    if abs(w) < 1e-10:
        return np.array([p[0], p[1], w])
    s, c1 = math.sin(w), math.cos(w) - 1.0
    V = np.array([[s, c1], [-c1, s]]) / w
    return np.concatenate([np.linalg.solve(V, p[:2]), [w]])


def _hand_batch(log, cfg):
    K = log.n_steps
    D = cfg.wheelbase_m
    Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
    ids = np.unique(log.det_id)
    col = {int(i): j for j, i in enumerate(ids)}
    between = []
    for k in range(K):
        v, G, dt = log.speed[k], log.steering[k], log.dt[k]
        dth = v * dt * math.sin(G) / D
        u = np.array([v * dt * math.cos(G), v * dt * math.sin(G), dth])
        Jw = np.array([[dt * math.cos(G), -v * dt * math.sin(G)], [dt * math.sin(G), v * dt * math.cos(G)],
                       [dt * math.sin(G) / D, v * dt * math.cos(G) / D]])
        c, s = math.cos(dth), math.sin(dth)
        J = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]]) @ Jw
        cov = J @ Q @ J.T + cfg.motion_floor_sigma ** 2 * np.eye(3)
        between.append((u, np.linalg.inv(np.linalg.cholesky(cov))))

    def residuals(z):
        X = z[:3 * (K + 1)].reshape(K + 1, 3)
        Lm = z[3 * (K + 1):].reshape(-1, 2)
        out = [_logmap(_compose_inv(np.array(cfg.initial_pose), X[0])) / cfg.prior_sigma]
        for k in range(K):
            u, W = between[k]
            out.append(W @ _logmap(_compose_inv(u, _compose_inv(X[k], X[k + 1]))))
            if np.isfinite(log.heading[k]):
                out.append([math.remainder(X[k, 2] - log.heading[k], 2 * math.pi) / cfg.sigma_theta_rad])
        for k, r, b, i in zip(log.det_step, log.det_range, log.det_bearing, log.det_id):
            d = Lm[col[int(i)]] - X[k, :2]
            out.append([math.remainder(math.atan2(d[1], d[0]) - X[k, 2] - b, 2 * math.pi) / cfg.sigma_phi_rad,
                        (math.hypot(*d) - r) / cfg.sigma_r_m])
        return np.concatenate([np.ravel(o) for o in out])

    x0 = np.concatenate([np.vstack([log.true_pose, log.true_pose[-1:]]).ravel(), log.landmarks[ids].ravel()])
    sol = least_squares(residuals, x0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return sol.x[:3 * (K + 1)].reshape(K + 1, 3), ids, sol.x[3 * (K + 1):].reshape(-1, 2)


def test_batch_solve_agrees_with_a_hand_built_batch_solve_on_a_tiny_scene():
    noise = lmkf.NoiseConfig.from_degrees(sigma_v_mps=0.2, sigma_G_deg=3.0, sigma_theta_deg=3.0)
    log = with_noise(square_log(1200).truncated(81), noise, 5)
    res = lmkf.replay(log, "isam2")
    cfg = lmkf.estimator_class("isam2").config_class.matching(noise, wheelbase_m=log.wheelbase_m,
                                                              initial_pose=tuple(log.true_pose[0]))
    poses, ids, lm = _hand_batch(log, cfg)
    assert res.smoothed_pose.shape == (log.n_steps, 3) and lm.shape[0] > 10
    np.testing.assert_allclose(res.smoothed_pose, poses[:-1], atol=1e-6)
    order = np.argsort(res.map_ids)
    assert res.map_ids[order].tolist() == ids.tolist()
    np.testing.assert_allclose(res.smoothed_map_means[order], lm, atol=1e-6)
    assert res.metrics["batch_rmse_position_m"] < res.metrics["rmse_position_m"]



def test_steps_without_a_measurement_share_one_composed_odometry_factor():
    """Compass and detections only at the epochs (every 20 steps, as on Victoria Park): one pose
    variable per epoch, the odometry between them one factor (its covariance propagated to
    first order). At the epochs the batch optimum equals the dense graph's (a pose per step,
    the hand-built solve) to the first-order error of that marginal; between them the poses
    are the odometry composed onto the epoch's optimum."""
    import dataclasses
    noise = lmkf.NoiseConfig.from_degrees(sigma_v_mps=0.2, sigma_G_deg=3.0, sigma_theta_deg=3.0)
    log = with_noise(square_log(1200).truncated(81), noise, 5)
    heading = np.full(log.n_steps, np.nan)
    heading[log.obs_steps] = log.heading[log.obs_steps]
    log = dataclasses.replace(log, heading=heading)
    from lmkf_gym.lmkf.replay import build_estimator
    est = build_estimator("isam2", log)
    res = lmkf.replay(log, est)
    assert est.state_size == 3 * (log.obs_steps.shape[0] + 1) + 2 * est.n_landmarks   # + the last step
    poses, ids, lm = _hand_batch(log, est.config)
    at = log.obs_steps
    d = res.smoothed_pose[at] - poses[at]
    assert np.abs(d).max() < 2e-3, np.abs(d).max()                  # measured: < 2e-3 (m, rad)
    np.testing.assert_allclose(res.smoothed_map_means[np.argsort(res.map_ids)], lm, atol=5e-3)   # 2.5e-3 m
    k = at[1] + 7                                  # between two epochs: composed odometry
    p = res.smoothed_pose[at[1]].copy()
    for i in range(at[1], k):
        v, G, dt = log.speed[i], log.steering[i], log.dt[i]
        u = np.array([v * dt * math.cos(G), v * dt * math.sin(G)])
        c, s = math.cos(p[2]), math.sin(p[2])
        p = np.array([p[0] + c * u[0] - s * u[1], p[1] + s * u[0] + c * u[1], p[2] + v * dt * math.sin(G) / est.config.wheelbase_m])
    np.testing.assert_allclose(res.smoothed_pose[k, :2], p[:2], atol=1e-9)


def test_isam2_estimate_equals_the_batch_optimum_of_the_same_graph():
    """Right after an epoch's update, iSAM2's estimate is the optimum of the graph so far when
    it relinearises at every update (the default does every 10th) and iterates (one
    Gauss-Newton step per iSAM2 update; the default takes one per epoch)."""
    from lmkf_gym.lmkf.estimator import Control, Detections
    from lmkf_gym.lmkf.replay import build_estimator

    log = with_noise(square_log(1200).truncated(101), lmkf.NoiseConfig.from_degrees(sigma_theta_deg=3.0), 6)
    est = build_estimator("isam2", log, estimator_config=dict(relinearize_threshold=1e-9, relinearize_skip=1,
                                                                iterations_per_epoch=6))
    for k in range(log.n_steps):
        if k in set(log.obs_steps.tolist()):
            j = int(np.searchsorted(log.obs_steps, k))
            _, r, b, i = log.epoch(j)
            est.update(Detections(r, b, i, log.heading[k]))
        if k == log.n_steps - 1:
            break
        est.predict(Control(log.speed[k], log.steering[k], log.heading[k]), log.dt[k])
    poses, ids, lm = est.batch_solve()
    np.testing.assert_allclose(est.landmark_means, lm, atol=1e-5)
    np.testing.assert_allclose(est.pose, poses[-1], atol=1e-5)
    assert np.max(np.abs(est.landmark_means - log.landmarks[ids])) > 0.02   # not the truth


def test_noise_free_log_reproduces_the_truth():
    log = square_log(1200)
    res = lmkf.replay(log, "isam2")
    assert res.metrics["rmse_position_m"] < 1e-6
    assert res.metrics["rmse_landmarks_m"] < 1e-6
    assert res.metrics["batch_rmse_position_m"] < 1e-6
    assert np.all(np.abs(res.pose[:, 2] - log.true_pose[:, 2]) < 1e-6)
    assert res.metrics["landmarks"] == res.metrics["landmarks_matched"] > 40


def test_association_computes_only_the_marginals_a_decision_needs(monkeypatch):
    """Unknown ids: the candidates' NIS with their last marginals bounds the exact NIS from
    below, so only the candidates some detection could still match (NIS <= gate_augment) get
    this epoch's marginal. The same decisions, hence the same run, as computing every
    candidate's marginal at every epoch, with a fraction of the marginals."""
    from lmkf_gym.lmkf.isam2 import ISAM2SLAM
    log = with_noise(square_log(1200), lmkf.NoiseConfig(), 3)
    calls = []
    real = gtsam.ISAM2.marginalCovariance

    def counted(self, key):
        calls.append(key)
        return real(self, key)
    monkeypatch.setattr(gtsam.ISAM2, "marginalCovariance", counted)
    lean = lmkf.replay(log, "isam2", estimator_config=dict(known_association=False))
    n_lean = len(calls)
    original = ISAM2SLAM._landmark_cov
    monkeypatch.setattr(ISAM2SLAM, "_landmark_cov", lambda self, j, fresh=True: original(self, j, fresh=True))
    calls.clear()
    every = lmkf.replay(log, "isam2", estimator_config=dict(known_association=False))
    for key in ("pose", "position_cov", "smoothed_pose", "map_means", "map_covs"):
        np.testing.assert_array_equal(getattr(lean, key), getattr(every, key))
    assert lean.metrics["landmarks_spurious"] == 0 and lean.metrics["landmarks"] > 40
    assert n_lean < 0.4 * len(calls), (n_lean, len(calls))          # measured: 503 of 1,981


def test_recorded_estimate_is_causal():
    log = with_noise(square_log(1200), lmkf.NoiseConfig(), 2)
    full = lmkf.replay(log, "isam2")
    part = lmkf.replay(log.truncated(600), "isam2")
    np.testing.assert_array_equal(full.pose[:600], part.pose)
    np.testing.assert_array_equal(full.position_cov[:600], part.position_cov)
    assert not np.allclose(full.smoothed_pose[:600], part.smoothed_pose, atol=1e-6)


def test_close_to_ekf_compass_and_consistent_on_the_square():
    rows = {n: [] for n in ("isam2", "ekf_compass")}
    for seed in range(3):
        for n in rows:
            rows[n].append(lmkf.replay(with_noise(square_log(1200), lmkf.NoiseConfig(), seed), n, seed=seed).metrics)
    mean = lambda n, k: float(np.mean([m[k] for m in rows[n]]))  # noqa: E731
    # same information, no linearisation error to speak of here: within 20 % of the EKF,
    # the batch optimum better than both, NEES of the causal estimate near 2
    assert mean("isam2", "rmse_position_m") < 1.2 * mean("ekf_compass", "rmse_position_m")
    assert mean("isam2", "batch_rmse_position_m") < mean("isam2", "rmse_position_m")
    assert 1.0 < mean("isam2", "nees_mean") < 3.5


def test_unknown_association_finds_the_same_map_as_known_ids():
    log = with_noise(square_log(1200), lmkf.NoiseConfig(), 4)
    known = lmkf.replay(log, "isam2")
    unknown = lmkf.replay(log, "isam2", estimator_config=dict(known_association=False))
    # gated nearest neighbour on the marginals: (nearly) every tree once, none twice
    assert known.metrics["landmarks"] - 2 <= unknown.metrics["landmarks"] <= known.metrics["landmarks"]
    assert unknown.metrics["landmarks_spurious"] == 0
    assert unknown.metrics["rmse_landmarks_m"] < 1.5 * known.metrics["rmse_landmarks_m"]
    assert unknown.metrics["rmse_position_m"] < 1.5 * known.metrics["rmse_position_m"]


def test_lever_arm_uses_the_sensor_pose():
    from lmkf_gym.envs.kinematic import simulate_log
    from lmkf_gym.lmkf.vehicle import observe
    log = square_log(400)
    off = (0.8, 0.4)
    z = observe(log.true_pose[log.det_step], log.landmarks[log.det_id], off)
    import dataclasses
    log = dataclasses.replace(log, det_range=z[:, 0], det_bearing=z[:, 1],
                              meta={**log.meta, "sensor_offset_m": list(off)})
    res = lmkf.replay(log, "isam2")
    assert res.metrics["rmse_position_m"] < 1e-6 and res.metrics["rmse_landmarks_m"] < 1e-6
    assert simulate_log is not None


def test_without_gtsam_asking_for_isam2_names_the_extra(monkeypatch):
    monkeypatch.delitem(registry._REGISTRY, "isam2")
    with pytest.raises(ValueError, match=r"optional extra 'gtsam'.*lmkf-gym\[gtsam\]"):
        registry.estimator_class("isam2")


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="ISAM2Config.relinearize_skip"):
        lmkf.make_estimator("isam2", relinearize_skip=0)
    with pytest.raises(ValueError, match="ISAM2Config.motion_floor_sigma"):
        lmkf.make_estimator("isam2", motion_floor_sigma=-1.0)


def test_factorization_is_checked_and_cholesky_still_available():
    with pytest.raises(ValueError, match="ISAM2Config.factorization must be 'QR' or 'CHOLESKY'"):
        lmkf.make_estimator("isam2", factorization="LU")
    log = with_noise(square_log(300), lmkf.NoiseConfig(), 1)
    qr = lmkf.replay(log, "isam2")
    ch = lmkf.replay(log, "isam2", estimator_config=dict(factorization="CHOLESKY"))
    np.testing.assert_allclose(qr.pose, ch.pose, atol=1e-6)   # the same solution, another elimination


def test_two_epochs_at_one_step_with_a_lever_arm_share_the_sensor_pose():
    """Issue 22 sec. 4: a first call that is an update followed by another (two updates without
    a predict) raised gtsam's raw 'key "s0" already exists' with a sensor lever arm (47 of 200
    random valid sequences); the second epoch now reuses s_k."""
    from lmkf_gym.lmkf.estimator import Control, Detections
    est = lmkf.make_estimator("isam2", sensor_offset_m=(0.95, 0.5))
    est.update(Detections(np.array([10.0, 7.0]), np.array([0.3, -0.4]), np.array([0, 1]), 0.0))
    est.update(Detections(np.array([10.1]), np.array([0.31]), np.array([0]), 0.0))
    est.predict(Control(1.0, 0.0, 0.0), 0.1)
    est.update(Detections(np.array([9.9]), np.array([0.3]), np.array([0]), 0.0))
    est.update(Detections(np.array([6.9]), np.array([-0.41]), np.array([1]), 0.0))
    keys = [gtsam.DefaultKeyFormatter(k) for k in est._initial.keys()]
    assert sorted(k for k in keys if k.startswith("s")) == ["s0", "s1"]
    assert est.stats.detections_used == 5 and est.n_landmarks == 2 and est.stats.solver_retries == 0
