"""Odometry is the mean over the control interval, as eq. (1) integrates it."""

import numpy as np

from lmkf_gym.agents import WaypointFollower
from lmkf_gym.envs import record_log
from lmkf_gym.models import load_scenario


def _interval_mismatch(log, skip=1):
    """|speed_k dt - distance moved by the reference point over [t_k, t_k+1]| per step."""
    moved = np.hypot(*np.diff(log.true_pose[:, :2], axis=0).T)
    return np.abs(log.speed[:-1] * log.dt[:-1] - moved)[skip:]


def test_odometry_matches_the_distance_moved_over_each_interval_while_accelerating():
    sc = load_scenario("open_loop")
    log = record_log(sc, WaypointFollower(sc.waypoints, 3.0), max_steps=60)
    err = _interval_mismatch(log)
    # the car accelerates from rest to 3 m/s over these steps (about 0.3 m/s per step, so an
    # instantaneous reading at t_k would be ~1.5 cm short every step)
    assert log.speed[20] > 2.5
    assert err.max() < 6e-3, err.max()


def test_log_speed_k_is_the_odometry_of_the_step_after_k():
    sc = load_scenario("open_loop")
    log = record_log(sc, WaypointFollower(sc.waypoints, 2.0), max_steps=40)
    assert log.speed[-1] == 0.0  # the last step is not driven
    moved = np.hypot(*np.diff(log.true_pose[:, :2], axis=0).T)
    np.testing.assert_allclose(log.speed[5:-1] * log.dt[5:-1], moved[5:], atol=6e-3)
