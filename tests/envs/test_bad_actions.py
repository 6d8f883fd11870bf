"""Actions that are not real numbers are refused, not cast with a ComplexWarning (issue 12 sec. 1)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from envs.car_sensors import CarSensorsEnv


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
