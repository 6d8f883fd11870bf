"""Checks shared by the four dense Gaussian SLAM filters (ekf, ekf_compass, ckf, ickf):
a 10,000-step replay that crosses +-pi, and unknown association."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaussian_slam_helpers import is_symmetric_psd, loop_log, run, wrap
from lmkf.registry import make_estimator

GAUSSIAN = ["ekf", "ekf_compass", "ckf", "ickf"]


@pytest.mark.parametrize("name", GAUSSIAN)
def test_long_replay_keeps_covariance_symmetric_psd_and_wraps_heading(name):
    log = loop_log(n_landmarks=25, n_steps=10_001, seed=6, loops=100)
    assert log.n_steps == 10_001
    true_heading = log.true_pose[:, 2]
    assert np.any(true_heading > 3.0) and np.any(true_heading < -3.0)   # crosses +-pi
    est = make_estimator(name)
    errors = []

    def check(e, k):
        assert is_symmetric_psd(e.covariance), k
        pose = e.pose
        assert -math.pi <= pose[2] < math.pi
        errors.append((np.hypot(*(pose[:2] - log.true_pose[k, :2])), abs(wrap(pose[2] - true_heading[k]))))

    run(est, log, every=250, check=check)
    errors = np.array(errors)
    assert np.all(np.isfinite(est.mean))
    assert errors[:, 0].max() < 3.0
    assert errors[:, 1].max() < math.radians(5.0)
    assert est.stats.covariance_repairs == 0


@pytest.mark.parametrize("name", GAUSSIAN)
def test_unknown_association_maps_as_many_landmarks_as_known(name):
    log = loop_log(n_landmarks=15, n_steps=1500, seed=7)
    known = run(make_estimator(name), log)
    unknown = run(make_estimator(name, known_association=False), log)
    assert unknown.n_landmarks == known.n_landmarks == len(set(log.det_id.tolist()))
    np.testing.assert_array_equal(unknown.landmark_ids, np.arange(unknown.n_landmarks))
    # same landmarks, same places (matched by nearest estimate)
    d = np.linalg.norm(unknown.landmark_means[:, None] - known.landmark_means[None], axis=2)
    assert d.min(axis=1).max() < 0.5
