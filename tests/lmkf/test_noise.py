"""lmkf.noise: the noise model's parameters (defaults, validation); the generator is tested in tests/envs/test_sensor_noise.py."""

from __future__ import annotations

import math

import pytest

from lmkf_gym.lmkf.noise import NoiseConfig


def test_defaults_are_the_papers_table_1():
    n = NoiseConfig()
    assert n.sigma_v_mps == 0.1 and n.sigma_r_m == 0.1 and n.max_range_m == 25.0
    for name in ("sigma_G_rad", "sigma_theta_rad", "sigma_phi_rad"):
        assert getattr(n, name) == pytest.approx(math.radians(1.0))
    assert n.observation_period_s == 2.0 and n.control_period_s == 0.1 and n.steps_per_observation == 20


@pytest.mark.parametrize("field, value", [("sigma_v_mps", -0.1), ("sigma_r_m", float("nan")),
                                          ("max_range_m", 0.0), ("p_miss", 1.0),
                                          ("observation_period_s", 0.25), ("hard_iron", (1.0, 0.5))])
def test_invalid_configuration_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**{field: value})
