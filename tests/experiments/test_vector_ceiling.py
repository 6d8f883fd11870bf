"""experiments.bench.vector_ceiling: the stand-in env is a valid env that spins for its step
time and returns the recorded observation and info through the async vector env."""

import time

import numpy as np

import gymnasium as gym
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from lmkf_gym.experiments.bench import vector_ceiling
from lmkf_gym.experiments.bench.vector_ceiling import BusyEnv

SPACE = spaces.Dict({"pose": spaces.Box(-np.inf, np.inf, (3,), np.float64), "mask": spaces.Box(0.0, 1.0, (4,), np.float64)})
OBS = {"pose": np.array([1.0, -2.0, 0.5]), "mask": np.array([1.0, 0.0, 1.0, 0.0])}
INFO = {"collision": False, "true_pose": np.array([1.0, 2.0, 3.0]), "nees": 2.5}


def test_busy_env_passes_check_env_and_spins_for_its_step_time():
    env = BusyEnv(2e-3, SPACE, OBS, INFO, episode_steps=3)
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    t0 = time.perf_counter()
    obs, reward, term, trunc, info = env.step(env.action_space.sample())
    assert time.perf_counter() - t0 >= 2e-3
    assert all((obs[k] == OBS[k]).all() for k in OBS) and set(info) == set(INFO) and np.array_equal(info["true_pose"], INFO["true_pose"]) and not term and not trunc
    env.step(env.action_space.sample())
    assert env.step(env.action_space.sample())[3]  # truncates after episode_steps


def test_async_vector_env_carries_the_recorded_observation_and_info():
    make = lambda: BusyEnv(1e-5, SPACE, OBS, INFO)  # noqa: E731
    venv = gym.vector.AsyncVectorEnv([make] * 2, shared_memory=True, copy=False)
    try:
        venv.reset(seed=0)
        obs, _, _, _, info = venv.step(np.zeros((2, 2), np.float32))
    finally:
        venv.close()
    for k in OBS:
        np.testing.assert_array_equal(obs[k], np.stack([OBS[k]] * 2))
    np.testing.assert_array_equal(info["true_pose"], np.stack([INFO["true_pose"]] * 2))
    assert info["nees"].tolist() == [2.5, 2.5]


def test_measure_reports_the_protocol_and_the_env_io_cases():
    res = vector_ceiling.measure(1e-5, SPACE, OBS, INFO, steps=40, repeats=1)
    assert res["step_us"] == 10.0
    for case in ("protocol", "with_env_io"):
        r = res[case]
        assert r["single_steps_per_s"] > 0 and r["async_1_over_single"] > 0 and r["async_2_over_single"] > 0
    assert res["protocol_cost_us"] > 0 and res["step_needed_for_1_6x_us"] == 4 * res["protocol_cost_us"]
    assert set(vector_ceiling.measure(1e-5, steps=10, repeats=1)) == {"step_us", "steps", "repeats", "protocol",
                                                                     "protocol_cost_us", "step_needed_for_1_6x_us"}


def test_protocol_cost_is_the_time_of_one_vector_step_of_idle_envs():
    cost = vector_ceiling.protocol_cost_us(steps=60, repeats=1)
    # two pipe round trips and the vector env's bookkeeping: more than nothing, far less than 0.1 s
    assert 1.0 < cost < 1e5
