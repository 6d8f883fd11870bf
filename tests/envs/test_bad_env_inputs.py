"""Env inputs that are not real numbers: actions are refused, not cast with a ComplexWarning
(issue 12 sec. 1); constructor numbers refuse bools and strings and take numpy scalars (issue 9 sec. 7)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import gymnasium as gym

import lmkf_gym.envs as envs  # noqa: F401
from lmkf_gym.envs.car_sensors import CarSensorsEnv


@pytest.mark.parametrize("action", [np.array([1 + 1j, 0.0]), [1.0, 0.5j], np.array([1.0, 0.0], dtype=complex),
                                    ["1", "0"], np.array([True, False]), [None, 0.0]])
def test_a_complex_string_or_bool_action_is_a_value_error(action):
    env = CarSensorsEnv("open_loop")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no ComplexWarning on the way
        with pytest.raises(ValueError, match=r"action must be 2 real numbers \[speed, steering\]"):
            env.step(action)
    env.close()


def test_integer_and_float32_actions_are_accepted():
    env = CarSensorsEnv("open_loop")
    env.reset(seed=0)
    env.step([1, 0])
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    env.close()


@pytest.mark.parametrize("env_id", ["LMKF/CarSensors-v0", "LMKF/CarSlamNav-v0"])
@pytest.mark.parametrize("field", ["wheelbase_m", "max_speed_mps", "timestep_s"])
@pytest.mark.parametrize("bad", [True, "2", None, 1 + 0j])
def test_constructor_numbers_refuse_bools_and_strings(env_id, field, bad):
    if field == "max_speed_mps" and bad is None:  # None is its default: 5 m/s, or the level's
        assert gym.make(env_id, max_speed_mps=None).unwrapped.max_speed_mps == 5.0
        return
    with pytest.raises(ValueError, match=rf"CarSensorsEnv\.{field} must be a real number"):
        gym.make(env_id, **{field: bad})


def test_constructor_numbers_take_numpy_scalars():
    env = gym.make("LMKF/CarSensors-v0", wheelbase_m=np.float32(2.0), max_speed_mps=np.int64(4))
    assert env.unwrapped.wheelbase_m == 2.0 and env.unwrapped.max_speed_mps == 4.0
    env.close()
