"""envs.sensor_noise: the simulated sensors' noise (sample statistics, seeds, compass errors, logs)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.envs.sensor_noise import (compass_error_free, noisy_control_floats, noisy_control_normals, noisy_controls,
                                        noisy_detections, with_noise)
from lmkf_gym.lmkf.noise import NoiseConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lmkf"))
from lmkf_scenes import square_log  # noqa: E402


def test_sample_standard_deviations_match_the_configuration():
    noise = NoiseConfig(sigma_v_mps=0.3, sigma_G_rad=0.02, sigma_theta_rad=0.05, sigma_r_m=0.2,
                        sigma_phi_rad=0.01)
    rng = np.random.default_rng(0)
    n = 5000
    z = np.zeros(n)
    v, g, h = noisy_controls(z + 1.0, z, z, noise, rng)
    r, b, _ = noisy_detections(z + 10.0, z, np.arange(n), noise, rng)
    for sample, sigma in ((v, 0.3), (g, 0.02), (h, 0.05), (r, 0.2), (b, 0.01)):
        assert abs(np.std(sample) / sigma - 1.0) < 0.1


def test_same_seed_same_noise():
    noise = NoiseConfig(p_miss=0.2, clutter_per_epoch=2.0)
    out = [noisy_detections(np.full(30, 10.0), np.zeros(30), np.arange(30), noise, np.random.default_rng(3))
           for _ in range(2)]
    for a, b in zip(*out):
        assert np.array_equal(a, b)


def test_missed_detections_and_clutter():
    noise = NoiseConfig(p_miss=0.5, clutter_per_epoch=3.0)
    rng = np.random.default_rng(1)
    kept, clutter = 0, 0
    for _ in range(400):
        r, b, i = noisy_detections(np.full(10, 10.0), np.zeros(10), np.arange(10), noise, rng)
        kept += int((i >= 0).sum())
        clutter += int((i < 0).sum())
        assert np.all(r >= 0) and np.all(np.abs(b) <= math.pi)
    assert abs(kept / 4000 - 0.5) < 0.05 and abs(clutter / 400 - 3.0) < 0.3


def test_compass_bias_and_hard_iron():
    psi = np.linspace(-3.0, 3.0, 7)
    assert np.allclose(compass_error_free(psi), psi)
    hi = compass_error_free(psi, (0.1, 0.0))
    assert not np.allclose(hi, psi) and np.max(np.abs(hi - psi)) < 0.11
    noise = NoiseConfig.noiseless(compass_bias_rad=0.05)
    _, _, h = noisy_controls(psi, psi, psi, noise, np.random.default_rng(0))
    assert np.allclose(h, psi + 0.05)


def test_with_noise_is_reproducible_and_keeps_truth():
    log = square_log(400)
    noise = lmkf.NoiseConfig()
    a, b, c = with_noise(log, noise, 5), with_noise(log, noise, 5), with_noise(log, noise, 6)
    assert np.array_equal(a.speed, b.speed) and np.array_equal(a.det_bearing, b.det_bearing)
    assert not np.array_equal(a.speed, c.speed)
    assert np.array_equal(a.true_pose, log.true_pose)
    assert a.meta["noise_seed"] == 5 and a.meta["noise"]["sigma_v_mps"] == noise.sigma_v_mps


def test_with_noise_subsamples_epochs_and_limits_range():
    log = square_log(400)
    slow = with_noise(log, lmkf.NoiseConfig.noiseless(observation_period_s=4.0), 0)
    assert np.array_equal(slow.obs_steps, log.obs_steps[::2])
    near = with_noise(log, lmkf.NoiseConfig.noiseless(max_range_m=10.0), 0)
    assert near.det_range.max() <= 10.0 and near.det_range.size < log.det_range.size
    with pytest.raises(ValueError, match="whole multiple"):
        with_noise(log, lmkf.NoiseConfig.noiseless(observation_period_s=3.0), 0)


def test_control_noise_from_given_normals_is_the_drawn_path():
    """noisy_control_normals with the three normals of standard_normal(3) is noisy_control_floats
    (with and without hard iron), and a block of normals drawn at once is the same sequence as
    one draw per step (what the env's block of control noise relies on)."""
    for noise in (NoiseConfig(), NoiseConfig(hard_iron=(0.05, -0.02), compass_bias_rad=0.01)):
        a, b = np.random.default_rng(4), np.random.default_rng(4)
        block = b.standard_normal(3 * 50).tolist()
        for i in range(50):
            speed, steer, head = 1.0 + 0.1 * i, 0.01 * i, 0.3 * i - 7.0
            want = noisy_control_floats(speed, steer, head, noise, a)
            assert noisy_control_normals(speed, steer, head, noise, *block[3 * i:3 * i + 3]) == want
