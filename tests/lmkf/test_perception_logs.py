"""Lidar logs (envs.lidar_log) and the association audit (lmkf.perception.audit)."""

import math

import numpy as np
import pytest

from lmkf_gym.lmkf import replay
from lmkf_gym.envs.kinematic import simulate_log
from lmkf_gym.lmkf.estimator import Detections, Estimator
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.perception.audit import AuditedEstimator
from lmkf_gym.envs.lidar_log import lidar_log
from lmkf_gym.lmkf.perception.synthetic import synthetic_scan
from lmkf_gym.lmkf.replay import build_estimator
from lmkf_gym.envs.sensor_noise import with_noise

LANDMARKS = np.array([[5, -6], [15, -6], [28, -2], [38, 10], [28, 22], [15, 26], [5, 26],
                      [-8, 22], [-18, 10], [-8, -2], [10, 10], [20, 10]], float)
RADIUS = 0.3


def _tiny():
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    wp = np.array([[0, 0], [20, 0], [30, 10], [20, 20], [0, 20], [-10, 10], [0, 0]], float)
    log = simulate_log(LANDMARKS, WaypointFollower(wp, 2.0), 900, noise=NoiseConfig.noiseless())
    steps, scans = [], []
    for k in log.obs_steps:
        x, y, th = log.true_pose[k]
        c, s = math.cos(th), math.sin(th)
        rel = (LANDMARKS - [x, y]) @ np.array([[c, -s], [s, c]])        # rows R^T (l - p)
        scans.append(synthetic_scan(np.c_[rel, np.full(len(rel), RADIUS)]))
        steps.append(k)
    return log, np.array(steps), np.array(scans)


def test_lidar_log_keeps_the_oracle_controls_and_replaces_the_detections():
    log, steps, scans = _tiny()
    noise = NoiseConfig()
    oracle = with_noise(log, noise, 4)
    lid = lidar_log(oracle, steps, scans, noise, 4)
    for name in ("speed", "steering", "heading", "true_pose", "obs_steps"):
        np.testing.assert_array_equal(getattr(lid, name), getattr(oracle, name))
    assert lid.meta["landmark_source"] == "lidar" and len(lid.det_id) > 0.6 * len(oracle.det_id)
    assert np.all(lid.det_id >= 0)                       # no clutter in this world
    # every detection is within centimetres of its true trunk centre
    x, y, th = lid.true_pose[lid.det_step].T
    px = x + lid.det_range * np.cos(th + lid.det_bearing)
    py = y + lid.det_range * np.sin(th + lid.det_bearing)
    err = np.hypot(px - LANDMARKS[lid.det_id, 0], py - LANDMARKS[lid.det_id, 1])
    assert np.sqrt(np.mean(err ** 2)) < 0.06
    again = lidar_log(with_noise(log, noise, 4), steps, scans, noise, 4)
    np.testing.assert_array_equal(again.det_range, lid.det_range)
    other = lidar_log(with_noise(log, noise, 5), steps, scans, noise, 5)
    assert not np.array_equal(other.det_range[:5], lid.det_range[:5])


def test_lidar_log_needs_a_scan_for_every_epoch():
    log, steps, scans = _tiny()
    with pytest.raises(ValueError, match="no recorded scan"):
        lidar_log(with_noise(log, NoiseConfig(), 0), steps[1:], scans[1:], NoiseConfig(), 0)
    with pytest.raises(ValueError, match="one row per scan step"):
        lidar_log(with_noise(log, NoiseConfig(), 0), steps, scans[1:], NoiseConfig(), 0)


def test_audit_counts_no_misassociation_with_known_ids():
    log, _, _ = _tiny()
    noisy = with_noise(log, NoiseConfig(), 1)
    est = AuditedEstimator(build_estimator("lmkf", noisy, NoiseConfig()))
    res = replay(noisy, est)
    assert est.audit["attributed"] > 50 and est.misassociation_rate == 0.0
    assert res.metrics["landmarks"] == len(np.unique(noisy.det_id))
    np.testing.assert_array_equal(est.pose, est.inner.pose)


class _FixedMap(Estimator):
    """A stub: the pose is the origin, the map two fixed landmarks."""

    def predict(self, control, dt):
        pass

    def update(self, detections):
        pass

    pose = property(lambda self: np.array([0.0, 0.0, 0.0]))
    pose_cov = property(lambda self: np.eye(3))
    landmark_ids = property(lambda self: np.array([0, 1]))
    landmark_means = property(lambda self: np.array([[10.0, 0.0], [0.0, 10.0]]))
    landmark_covs = property(lambda self: np.tile(np.eye(2), (2, 1, 1)))
    state_size = property(lambda self: 7)


def test_audit_counts_wrong_and_false_detections_fused_into_a_landmark():
    est = AuditedEstimator(_FixedMap())
    det = lambda r, b, i: Detections(np.array(r), np.array(b), np.array(i))  # noqa: E731
    est.update(det([10.0, 10.0], [0.0, math.pi / 2], [7, 8]))       # first: identities 7 and 8
    est.update(det([10.1, 9.9, 10.0, 30.0], [0.0, math.pi / 2, 0.01, 0.0], [7, 7, -1, 7]))
    a = est.audit
    assert (a["attributed"], a["correct"], a["misassociated"], a["false_fused"], a["unattributed"]) == (3, 1, 1, 1, 1)
    assert est.misassociation_rate == pytest.approx(2 / 3)
