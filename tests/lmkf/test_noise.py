"""lmkf.noise: the one noise model (sample statistics, seeds, validation, compass errors)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lmkf_gym.lmkf.noise import NoiseConfig, compass_error_free, noisy_controls, noisy_detections


def test_defaults_are_the_papers_table_1():
    n = NoiseConfig()
    assert n.sigma_v_mps == 0.1 and n.sigma_r_m == 0.1 and n.max_range_m == 25.0
    for name in ("sigma_G_rad", "sigma_theta_rad", "sigma_phi_rad"):
        assert getattr(n, name) == pytest.approx(math.radians(1.0))
    assert n.observation_period_s == 2.0 and n.control_period_s == 0.1 and n.steps_per_observation == 20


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


@pytest.mark.parametrize("field, value", [("sigma_v_mps", -0.1), ("sigma_r_m", float("nan")),
                                          ("max_range_m", 0.0), ("p_miss", 1.0),
                                          ("observation_period_s", 0.25), ("hard_iron", (1.0, 0.5))])
def test_invalid_configuration_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**{field: value})


def test_control_noise_from_given_normals_is_the_drawn_path():
    """noisy_control_normals with the three normals of standard_normal(3) is noisy_control_floats
    (with and without hard iron), and a block of normals drawn at once is the same sequence as
    one draw per step (what the env's block of control noise relies on)."""
    from lmkf_gym.lmkf.noise import noisy_control_floats, noisy_control_normals
    for noise in (NoiseConfig(), NoiseConfig(hard_iron=(0.05, -0.02), compass_bias_rad=0.01)):
        a, b = np.random.default_rng(4), np.random.default_rng(4)
        block = b.standard_normal(3 * 50).tolist()
        for i in range(50):
            speed, steer, head = 1.0 + 0.1 * i, 0.01 * i, 0.3 * i - 7.0
            want = noisy_control_floats(speed, steer, head, noise, a)
            assert noisy_control_normals(speed, steer, head, noise, *block[3 * i:3 * i + 3]) == want
