"""The residual of eq. (1) on logs whose departure from it is known by construction."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.envs.kinematic import simulate_log
from lmkf_gym.lmkf.model_error import ModelError, measure_model_error, motion_residuals
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.replay import replay
from lmkf_gym.envs.sensor_noise import with_noise


def _straight(n=200, v=2.0, G=0.0):
    return simulate_log(np.zeros((0, 2)), lambda pose, dt: (v, G), n)


def test_kinematic_log_follows_eq1_exactly():
    log = simulate_log(np.zeros((0, 2)), lambda pose, dt: (2.0, 0.1 * math.sin(pose[0] / 5)), 400)
    res = motion_residuals(log)
    assert res.shape == (399, 3)
    assert np.abs(res).max() < 1e-12
    m = measure_model_error(log)
    assert m.model_error.sigma_v_mps < 1e-10 and m.model_error.sigma_G_rad < 1e-10


def test_odometry_reading_2_percent_fast_is_an_along_track_error_of_2_percent_of_v():
    log = _straight(v=2.0, G=0.05)
    fast = dataclasses.replace(log, speed=log.speed * 1.02)
    m = measure_model_error(fast)
    dt = float(log.dt[0])
    # predicted step 1.02 v dt along theta + G, true step v dt along the same direction
    assert m.along_mean_m == pytest.approx(-0.02 * 2.0 * dt, rel=1e-9)
    assert m.along_rms_m == pytest.approx(0.02 * 2.0 * dt, rel=1e-9)
    assert abs(m.cross_mean_m) < 1e-12
    assert m.model_error.sigma_v_mps == pytest.approx(0.02 * 2.0, rel=1e-9)  # 2 % of the true speed
    assert m.speed_mps == pytest.approx(2.04)


def test_steering_reading_off_by_delta_is_a_direction_error_of_delta():
    delta = math.radians(0.5)
    log = _straight(v=3.0, G=0.0)
    biased = dataclasses.replace(log, steering=log.steering + delta)
    m = measure_model_error(biased)
    dt = float(log.dt[0])
    assert m.cross_mean_m == pytest.approx(-3.0 * dt * math.sin(delta), rel=1e-6)
    assert m.model_error.sigma_G_rad == pytest.approx(math.sin(delta), rel=1e-6)
    assert m.model_error.sigma_v_mps < 1e-3  # along: v dt (1 - cos delta), second order


def test_measuring_a_noisy_log_is_refused():
    noisy = with_noise(_straight(), NoiseConfig(), seed=1)
    with pytest.raises(ValueError, match="noise-free"):
        measure_model_error(noisy)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), True, "1"])
def test_model_error_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="ModelError.sigma_G_rad"):
        ModelError(sigma_G_rad=bad)


def test_matching_adds_the_variances_only_when_switched_on():
    noise = NoiseConfig.from_degrees(sigma_G_deg=1.0, sigma_theta_deg=1.0, sigma_v_mps=0.1)
    off = FilterConfig.matching(noise)
    on = FilterConfig.matching(noise, model_error=ModelError(sigma_v_mps=0.3, sigma_G_rad=math.radians(2.0)))
    assert off.sigma_v_mps == pytest.approx(0.1) and off.sigma_G_rad == pytest.approx(math.radians(1.0))
    assert on.sigma_v_mps == pytest.approx(math.hypot(0.1, 0.3))
    assert on.sigma_G_rad == pytest.approx(math.radians(math.sqrt(5.0)))
    assert on.sigma_theta_rad == off.sigma_theta_rad and on.sigma_r_m == off.sigma_r_m


def test_replay_passes_the_switch_to_the_filter():
    log = _straight(n=100)
    noise = NoiseConfig()
    me = ModelError(sigma_v_mps=0.5, sigma_G_rad=0.1)
    off = replay(with_noise(log, noise, 0), "ekf", seed=0)
    on = replay(with_noise(log, noise, 0), "ekf", seed=0, model_error=me)
    assert on.config["sigma_v_mps"] == pytest.approx(math.hypot(noise.sigma_v_mps, 0.5))
    # more process noise: a larger position covariance at the end of the run
    assert np.trace(on.position_cov[-1]) > 2 * np.trace(off.position_cov[-1])
