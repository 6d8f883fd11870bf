"""Every registered estimator through the same interface checks (one parametrised test set).

A 10,000-step replay keeps a symmetric positive semi-definite pose covariance (and finite
particle weights), headings wrap through +-pi, bad detections are dropped and counted, and an
unknown name is a ValueError listing the names.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.replay import build_estimator
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise


# dead reckoning drifts: no SLAM accuracy bound applies; isam2 (the smoothing reference, opt-in)
# takes ~20 s on the 10,000-step replay
ESTIMATOR_PARAMS = list(lmkf.slam_estimators()) + [pytest.param(n, marks=pytest.mark.slow) for n in lmkf.ESTIMATORS if n == "isam2"]


def _is_psd(P, tol=1e-9):
    P = np.asarray(P, dtype=float)
    if not np.all(np.isfinite(P)):
        return False
    if not np.allclose(P, np.swapaxes(P, -1, -2), atol=1e-9 * max(1.0, float(np.abs(P).max(initial=0)))):
        return False
    w = np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, -1, -2)))
    return bool(np.all(w >= -tol * max(1.0, float(np.abs(w).max(initial=0)))))


@pytest.fixture(scope="module")
def long_noisy_log():
    """10,000 steps: 8+ laps of the square (headings cross +-pi on every west leg)."""
    log = square_log(10_000, loops=9)
    assert log.n_steps == 10_000
    return with_noise(log, lmkf.NoiseConfig(), seed=4)


@pytest.mark.parametrize("name", ESTIMATOR_PARAMS)
def test_long_replay_keeps_psd_covariance_and_wraps_angles(name, long_noisy_log):
    log = long_noisy_log
    est = build_estimator(name, log)
    K = log.n_steps
    epoch = {int(k): j for j, k in enumerate(log.obs_steps)}
    worst_heading, worst_pos, crossed = 0.0, 0.0, 0
    for k in range(K):
        if k in epoch:
            _, r, b, i = log.epoch(epoch[k])
            est.update(Detections(r, b, i, heading_rad=log.heading[k]))
        p = est.pose
        assert p.shape == (3,) and np.all(np.isfinite(p)), (k, p)
        assert -math.pi <= p[2] <= math.pi, (k, p)
        if k % 10 == 0:
            assert _is_psd(est.pose_cov), (k, est.pose_cov)
        true = log.true_pose[k]
        worst_heading = max(worst_heading, abs(lmkf.wrap_angle(p[2] - true[2])))
        worst_pos = max(worst_pos, float(np.hypot(*(p[:2] - true[:2]))))
        crossed += abs(true[2]) > 3.0
        est.predict(Control(log.speed[k], log.steering[k], log.heading[k]), log.dt[k])
    assert crossed > 100                      # the route really drives through +-pi
    assert worst_heading < math.radians(10)   # no 2 pi jumps in the heading estimate
    assert worst_pos < 3.0
    assert _is_psd(est.pose_cov)
    covs = est.landmark_covs
    assert covs.shape == (est.n_landmarks, 2, 2) and all(_is_psd(c) for c in covs)
    assert est.landmark_means.shape == (est.n_landmarks, 2) and np.all(np.isfinite(est.landmark_means))
    assert est.stats.covariance_repairs == 0
    weights = getattr(est, "weights", None)
    if weights is not None:
        assert np.all(np.isfinite(weights)) and abs(float(np.sum(weights)) - 1.0) < 1e-9
    assert est.state_size >= 2 + 2 * est.n_landmarks


@pytest.mark.parametrize("name", ESTIMATOR_PARAMS)
def test_bad_detections_are_dropped_and_counted(name):
    est = lmkf.make_estimator(name)
    r = np.array([5.0, np.nan, -2.0, 7.0, 6.0, np.inf])
    b = np.array([0.1, 0.0, 0.2, 3.5, -0.4, 0.1])
    est.update(Detections(r, b, np.arange(6), heading_rad=0.0))
    assert est.stats.detections_dropped == 4
    assert sorted(est.landmark_ids.tolist()) == [0, 4]
    assert np.all(np.isfinite(est.landmark_means))


@pytest.mark.parametrize("name", ESTIMATOR_PARAMS)
def test_views_are_fresh_copies(name):
    est = lmkf.make_estimator(name)
    est.update(Detections(np.array([5.0]), np.array([0.1]), np.array([0]), heading_rad=0.0))
    for view in ("pose", "pose_cov", "landmark_means", "landmark_covs"):
        a = getattr(est, view)
        a[...] = 1e9
        assert not np.any(getattr(est, view) == 1e9), view
    assert est.position_cov.shape == (2, 2)


def test_unknown_estimator_name_lists_the_names():
    with pytest.raises(ValueError) as info:
        lmkf.make_estimator("kalman")
    for name in lmkf.ESTIMATORS:
        assert name in str(info.value)
