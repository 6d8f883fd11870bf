"""envs.record_log: one physics run into a SensorLog (noise-free readings and truth)."""

import math

import numpy as np
import pytest

from lmkf_gym.agents.waypoint_follower import WaypointFollower
from lmkf_gym.envs import NoiseConfig, record_log
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.vehicle import motion, observe
from lmkf_gym.models import load_scenario
from lmkf_gym.envs.sensor_noise import with_noise


@pytest.fixture(scope="module")
def open_log():
    sc = load_scenario("open_loop")
    return record_log("open_loop", WaypointFollower(sc.waypoints, 3.0), noise=NoiseConfig(observation_period_s=1.0))


def test_log_round_trips_through_save_and_load(open_log, tmp_path):
    path = tmp_path / "open.npz"
    open_log.save(path)
    back = SensorLog.load(path)
    for name in ("t", "dt", "true_pose", "speed", "steering", "heading", "obs_steps", "det_step",
                 "det_range", "det_bearing", "det_id", "landmarks"):
        np.testing.assert_array_equal(getattr(back, name), getattr(open_log, name))
    assert back.meta == open_log.meta


def test_log_meta_describes_the_run(open_log):
    m = open_log.meta
    assert m["scenario"] == "open_loop" and m["wheelbase_m"] == 1.0 and m["speed"] == 3.0
    assert m["sensor_offset_m"] == [0.0, 0.0] and m["observation_period_s"] == 1.0
    assert m["control_period_s"] == pytest.approx(0.1) and m["max_range_m"] == 25.0
    assert m["driver_done"] and m["collisions"] == 0 and not m["sim_unstable"]
    assert open_log.obs_steps[0] == 0 and np.all(np.diff(open_log.obs_steps) == 10)


def test_log_readings_are_noise_free_and_consistent_with_truth(open_log):
    log = open_log
    err = (log.heading - log.true_pose[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.degrees(np.abs(err)).max() < 0.05
    for j in range(0, len(log.obs_steps), 7):
        k, r, b, ids = log.epoch(j)
        z = observe(log.true_pose[k], log.landmarks[ids])
        np.testing.assert_allclose(r, z[:, 0], atol=1e-6)
        np.testing.assert_allclose(b, z[:, 1], atol=1e-6)
    # dead reckoning with eq. (1) on the recorded (noise-free) readings stays near the truth
    pose = log.true_pose[0].copy()
    for k in range(300):
        pose = motion(pose, log.speed[k], log.steering[k], log.dt[k], log.wheelbase_m)
    assert np.hypot(*(pose[:2] - log.true_pose[300, :2])) < 1.0


def test_log_with_noise_is_reproducible_per_seed(open_log):
    a = with_noise(open_log, NoiseConfig(observation_period_s=2.0), seed=1)
    b = with_noise(open_log, NoiseConfig(observation_period_s=2.0), seed=1)
    np.testing.assert_array_equal(a.speed, b.speed)
    np.testing.assert_array_equal(a.det_range, b.det_range)
    assert np.all(np.diff(a.obs_steps) == 20)


def test_callable_driver_and_max_steps():
    log = record_log("closed_loop", lambda pose: (1.0, 0.05), max_steps=50, speed_mps=1.0)
    assert log.n_steps == 50 and log.meta["speed"] == 1.0 and not log.meta["driver_done"]
    assert log.true_pose[-1, 0] > 3.0
