"""Sensors of LMKF/CarSensors-v0: compass, odometry, ray-cast landmarks, lidar, noise."""

import math

import numpy as np
import pytest

from lmkf_gym.envs import CarSensorsEnv, NoiseConfig
from lmkf_gym.lmkf.vehicle import observe
from lmkf_gym.models import Scenario

NOISELESS = NoiseConfig.noiseless()


def _scenario(landmarks, radii, start=(0.0, 0.0, 0.0)):
    return Scenario(name="test", waypoints=[[0, 0], [50, 0]], landmarks=landmarks,
                    landmark_radii=radii, start_pose=start)


def _drive(env, steps, action, seed=0):
    obs, info = env.reset(seed=seed)
    out = [(obs, info, env.unwrapped.clean_readings)]
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.asarray(action, dtype=float))
        out.append((obs, info, env.unwrapped.clean_readings))
    return out


def test_landmark_hidden_behind_another_is_not_reported():
    sc = _scenario([[10, 0], [20, 0], [20, 5]], [0.3, 0.3, 0.3])
    env = CarSensorsEnv(sc, NOISELESS)
    obs, info = env.reset(seed=0)
    ids = obs["det_id"][obs["det_mask"] == 1]
    assert sorted(ids.tolist()) == [0, 2]
    # info["true_ids"] has the fixed shape of the detection arrays, -1 padding past n_detections
    assert info["true_ids"].shape == obs["det_id"].shape and info["n_detections"] == 2
    np.testing.assert_array_equal(info["true_ids"][:2], ids)
    assert np.all(info["true_ids"][2:] == -1)


def test_landmarks_out_of_range_or_behind_are_not_reported():
    sc = _scenario([[-8, 0], [0, -26], [24, 0], [3, 3]], [0.3, 0.3, 0.3, 0.3])
    env = CarSensorsEnv(sc, NOISELESS)
    obs, _ = env.reset(seed=0)
    assert sorted(obs["det_id"][obs["det_mask"] == 1].tolist()) == [2, 3]


def test_range_and_bearing_are_exact_without_noise():
    env = CarSensorsEnv("closed_loop", NOISELESS.replace(observation_period_s=0.5))
    n_checked = 0
    for obs, info, clean in _drive(env, 120, [2.0, math.radians(15)]):
        if not obs["epoch"][0]:
            continue
        m = obs["det_mask"] == 1
        ids = obs["det_id"][m]
        expected = observe(info["true_pose"], env.scenario.landmarks[ids])
        np.testing.assert_allclose(obs["det_range"][m], expected[:, 0], atol=1e-6, rtol=0)
        np.testing.assert_allclose(obs["det_bearing"][m], expected[:, 1], atol=1e-6, rtol=0)
        n_checked += int(m.sum())
    assert n_checked > 50


def test_compass_heading_within_005_deg_of_true_yaw_without_noise():
    env = CarSensorsEnv("closed_loop", NOISELESS)
    worst = 0.0
    for obs, info, _ in _drive(env, 300, [3.0, math.radians(20)]):
        err = (obs["heading"][0] - info["true_pose"][2] + math.pi) % (2 * math.pi) - math.pi
        worst = max(worst, abs(err))
    assert math.degrees(worst) < 0.05


def test_speed_is_the_front_axle_speed_from_rear_encoders_and_steering():
    env = CarSensorsEnv("closed_loop", NOISELESS)
    run = _drive(env, 150, [1.5, math.radians(25)])
    poses = np.array([info["true_pose"] for _, info, _ in run])
    moved = np.hypot(*np.diff(poses[:, :2], axis=0).T) / env.dt          # front-axle speed, truth
    speed = np.array([obs["speed"][0] for obs, _, _ in run])
    rear = np.array([info["rear_wheel_speed"] for _, info, _ in run])
    steer = np.array([obs["steering"][0] for obs, _, _ in run])
    k = slice(100, 150)                                                    # steady turn
    assert np.all(np.abs(steer[k] - math.radians(25)) < math.radians(0.2))
    np.testing.assert_allclose(speed[k], rear[k] / np.cos(steer[k]), rtol=1e-9)
    np.testing.assert_allclose(speed[k], moved[k], rtol=0.01)
    assert np.all(speed[k] > rear[k] * 1.09)                               # 1 / cos 25 deg = 1.103


def test_noise_sample_std_matches_the_configuration():
    noise = NoiseConfig.from_degrees(sigma_v_mps=0.2, sigma_G_deg=2.0, sigma_theta_deg=3.0,
                                     sigma_phi_deg=1.5, sigma_r_m=0.3, observation_period_s=0.1)
    env = CarSensorsEnv("closed_loop", noise)
    dv, dg, dh, dr, db = [], [], [], [], []
    for obs, _, clean in _drive(env, 2100, [1.0, 0.0]):
        dv.append(obs["speed"][0] - clean.speed)
        dg.append(obs["steering"][0] - clean.steering)
        dh.append((obs["heading"][0] - clean.heading + math.pi) % (2 * math.pi) - math.pi)
        m = obs["det_mask"] == 1
        np.testing.assert_array_equal(obs["det_id"][m], clean.det_id)
        dr.extend(obs["det_range"][m] - clean.det_range)
        db.extend((obs["det_bearing"][m] - clean.det_bearing + math.pi) % (2 * math.pi) - math.pi)
    assert len(dr) >= 2000
    for values, sigma in ((dv, noise.sigma_v_mps), (dg, noise.sigma_G_rad), (dh, noise.sigma_theta_rad),
                          (dr, noise.sigma_r_m), (db, noise.sigma_phi_rad)):
        assert abs(np.std(values) / sigma - 1) < 0.10
        assert abs(np.mean(values)) < 4 * sigma / math.sqrt(len(values))


def test_missed_detections_and_clutter_follow_the_configuration():
    noise = NoiseConfig.noiseless(p_miss=0.3, clutter_per_epoch=2.0, observation_period_s=0.1)
    env = CarSensorsEnv("closed_loop", noise)
    n_true = n_kept = n_clutter = 0
    for obs, info, clean in _drive(env, 400, [1.0, 0.0]):
        ids = obs["det_id"][obs["det_mask"] == 1]
        n_true += len(clean.det_id)
        n_kept += int(np.sum(ids >= 0))
        n_clutter += int(np.sum(ids == -1))
        assert set(ids[ids >= 0]) <= set(clean.det_id)
    assert abs(n_kept / n_true - 0.7) < 0.05
    assert abs(n_clutter / 401 - 2.0) < 0.3


def test_lidar_scan_sees_a_tree_straight_ahead():
    sc = _scenario([[10, 0], [0, 15]], [0.5, 0.4])
    env = CarSensorsEnv(sc, NOISELESS, lidar=True)
    obs, _ = env.reset(seed=0)
    scan = obs["scan"]
    rmax = NOISELESS.lidar_max_range_m
    assert scan.shape == (361,)
    assert scan[180] == pytest.approx(9.5, abs=1e-6)             # beam 180 points forward
    assert scan[360] == pytest.approx(14.6, abs=1e-6)            # the last beam points left (+90 deg)
    assert np.sum(scan < rmax) < 20 and scan[0] == rmax           # nothing behind or right


def test_lidar_noise_is_added_to_returns_only_and_quantised():
    sc = _scenario([[10, 0]], [0.5])
    noise = NoiseConfig(lidar_sigma_r_m=0.2, lidar_range_resolution_m=0.01, lidar_p_dropout=0.0)
    env = CarSensorsEnv(sc, noise, lidar=True)
    obs, _ = env.reset(seed=1)
    clean = env.clean_readings.scan
    hits = clean < noise.lidar_max_range_m
    assert hits.sum() == 11                          # 2 asin(0.5 / 10) / 0.5 deg = 11.5 beams
    diff = obs["scan"] - clean
    assert np.all(diff[~hits] == 0) and np.all(diff[hits] != 0)
    assert np.all(np.abs(diff[hits]) < 5 * 0.2)
    np.testing.assert_allclose(obs["scan"][hits] / 0.01, np.round(obs["scan"][hits] / 0.01), atol=1e-9)


def test_noisy_scan_statistics_match_the_configuration():
    from lmkf_gym.envs.sensor_noise import noisy_scan
    noise = NoiseConfig(lidar_sigma_r_m=0.01, lidar_range_resolution_m=0.0, lidar_p_dropout=0.05)
    clean = np.full((400, 361), 12.0)
    clean[:, :10] = noise.lidar_max_range_m                       # no return: stays max range
    scan = noisy_scan(clean, noise, np.random.default_rng(3))
    lost = scan[:, 10:] == noise.lidar_max_range_m
    assert abs(lost.mean() - 0.05) < 0.003                         # 140k beams: 3 sigma ~ 0.0017
    err = (scan[:, 10:] - 12.0)[~lost]
    assert abs(err.std() - 0.01) < 0.0002 and abs(err.mean()) < 0.0002
    assert np.all(scan[:, :10] == noise.lidar_max_range_m)
    again = noisy_scan(clean, noise, np.random.default_rng(3))
    np.testing.assert_array_equal(scan, again)


def test_lidar_default_noise_is_the_lms_class_figure():
    d = NoiseConfig()
    assert (d.lidar_sigma_r_m, d.lidar_range_resolution_m) == (0.01, 0.01)
    assert d.lidar_max_range_m >= d.max_range_m


@pytest.mark.parametrize("field,value", [("lidar_sigma_r_m", -0.1), ("lidar_p_dropout", 1.0),
                                         ("lidar_max_range_m", 0.0), ("lidar_range_resolution_m", float("nan"))])
def test_bad_lidar_noise_is_rejected_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**{field: value})


@pytest.mark.parametrize("hard_iron,bias", [((0.0, 0.0), 0.0), ((0.1, -0.05), 0.03)])
def test_scalar_fast_path_of_noisy_controls_equals_the_array_path(hard_iron, bias):
    from lmkf_gym.envs.sensor_noise import noisy_controls
    noise = NoiseConfig(hard_iron=hard_iron, compass_bias_rad=bias, sigma_theta_rad=0.5)
    for seed, (v, G, h) in enumerate([(1.0, 0.1, 3.1), (2.5, -0.4, -3.14), (0.0, 0.0, 0.0)]):
        fast = noisy_controls(v, G, h, noise, np.random.default_rng(seed))
        slow = noisy_controls(np.array([v]), np.array([G]), np.array([h]), noise, np.random.default_rng(seed))
        for f, s in zip(fast, slow):
            assert f.shape == () and f == pytest.approx(s[0], abs=1e-12)
