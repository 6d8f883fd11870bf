"""LMKF/CarSensors-v0 with landmark_source="lidar": detections from the tree extractor."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lmkf_gym.agents import WaypointFollower
from lmkf_gym.envs import CarSensorsEnv, NoiseConfig
from lmkf_gym.envs.slam_wrapper import SlamObservation
from lmkf_gym.lmkf.perception import model as pmodel
from lmkf_gym.models import Scenario


def _scenario(landmarks, radii):
    return Scenario(name="test", waypoints=[[0, 0], [50, 0]], landmarks=landmarks, landmark_radii=radii,
                    start_pose=[0, 0, 0])


def test_lidar_detections_have_unknown_ids_and_the_true_trunk_in_info():
    sc = _scenario([[10, 0], [8, 6], [15, -5]], [0.3, 0.2, 0.35])
    env = CarSensorsEnv(sc, NoiseConfig.noiseless(), landmark_source="lidar")
    obs, info = env.reset(seed=0)
    m = obs["det_mask"] == 1
    assert m.sum() == 3 and np.all(obs["det_id"] == -1) and "scan" in obs
    true_ids = info["true_ids"][:info["n_detections"]]  # fixed shape, -1 padding after
    assert sorted(true_ids.tolist()) == [0, 1, 2] and np.all(info["true_ids"][3:] == -1)
    truth = {0: (10.0, 0.0), 1: (10.0, math.atan2(6, 8)), 2: (math.hypot(15, 5), math.atan2(-5, 15))}
    for r, b, t in zip(obs["det_range"][m], obs["det_bearing"][m], true_ids):
        assert r == pytest.approx(truth[t][0], abs=1e-6) and b == pytest.approx(truth[t][1], abs=1e-7)


def test_lidar_mode_is_seeded_and_passes_the_gymnasium_checker():
    check_env(CarSensorsEnv("open_loop", landmark_source="lidar"), skip_render_check=True)
    a, b = (CarSensorsEnv("open_loop", landmark_source="lidar") for _ in range(2))
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    np.testing.assert_array_equal(oa["scan"], ob["scan"])
    np.testing.assert_array_equal(oa["det_range"], ob["det_range"])


def test_bad_landmark_source_is_rejected_with_the_choices():
    with pytest.raises(ValueError, match="landmark_source must be one of \\['oracle', 'lidar'\\]"):
        CarSensorsEnv("open_loop", landmark_source="camera")


def test_slam_wrapper_defaults_to_unknown_association_and_the_measured_lidar_noise():
    env = SlamObservation(gym.make("LMKF/CarSensors-v0", scenario="open_loop", landmark_source="lidar"), "ekf")
    env.reset(seed=0)
    cfg = env.estimator.config
    assert cfg.known_association is False
    assert cfg.sigma_r_m == pytest.approx(pmodel.ASSUMED_SIGMA_R_M)
    assert cfg.sigma_phi_rad == pytest.approx(pmodel.ASSUMED_SIGMA_PHI_RAD)
    forced = SlamObservation(CarSensorsEnv("open_loop", landmark_source="lidar"), "ekf", known_association=True)
    forced.reset(seed=0)
    assert forced.estimator.config.known_association is True
    oracle = SlamObservation(CarSensorsEnv("open_loop"), "ekf")
    oracle.reset(seed=0)
    assert oracle.estimator.config.known_association is True and oracle.estimator.config.sigma_r_m == 0.1


def test_assumed_lidar_noise_matches_a_measurement_of_the_extractor():
    """Drive 1,200 steps of the closed loop at 3 m/s in lidar mode and compare each matched
    detection with the true centre: the RMS errors are those lmkf.perception.model states
    (within 35 %: a 2x wrong assumption fails), recall is at least 60 % of the oracle's
    visible trunks and there is no false detection (no clutter in this world)."""
    env = CarSensorsEnv("closed_loop", landmark_source="lidar")
    obs, info = env.reset(seed=0)
    drv = WaypointFollower(env.scenario.waypoints, speed_mps=3.0)
    lm = env.scenario.landmarks
    er, eb, n_vis, n_true, n_false = [], [], 0, 0, 0
    for _ in range(1200):
        obs, _, _, _, info = env.step(np.asarray(drv.act(info["true_pose"], env.dt)))
        if not info["epoch"]:
            continue
        x, y, th = info["true_pose"]
        n_vis += len(env.clean_readings.det_id)
        m = obs["det_mask"] == 1
        for r, b, t in zip(obs["det_range"][m], obs["det_bearing"][m], info["true_ids"][:info["n_detections"]]):
            if t < 0:
                n_false += 1
                continue
            n_true += 1
            dx, dy = lm[t, 0] - x, lm[t, 1] - y
            er.append(r - math.hypot(dx, dy))
            eb.append((b - math.atan2(dy, dx) + th + math.pi) % (2 * math.pi) - math.pi)
    rms_r, rms_b = math.sqrt(np.mean(np.square(er))), math.sqrt(np.mean(np.square(eb)))
    assert n_false == 0 and n_true >= 0.6 * n_vis and n_true > 150
    assert 0.65 < rms_r / pmodel.MEASURED_SIGMA_R_M < 1.35
    assert 0.65 < rms_b / pmodel.MEASURED_SIGMA_PHI_RAD < 1.35
    assert pmodel.ASSUMED_SIGMA_R_M >= pmodel.MEASURED_SIGMA_R_M
    assert pmodel.ASSUMED_SIGMA_PHI_RAD >= pmodel.MEASURED_SIGMA_PHI_RAD


def test_slam_in_lidar_mode_maps_by_nearest_and_stays_close_to_the_truth():
    env = SlamObservation(CarSensorsEnv("closed_loop", landmark_source="lidar"), "lmkf")
    obs, info = env.reset(seed=1)
    drv = WaypointFollower(env.unwrapped.scenario.waypoints, speed_mps=3.0)
    for _ in range(600):
        obs, _, _, trunc, info = env.step(np.asarray(drv.act(info["true_pose"], 0.1)))
        assert not trunc
    assert info["landmarks_mapped"] > 10
    assert info["position_error_m"] < 1.0 and info["landmark_rmse_m"] < 1.0
