"""Every registered id with DEFAULT kwargs: gymnasium's and stable-baselines3's env checkers,
and vector envs (sync and async, 2 and 4 envs) through autoresets."""

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lmkf_gym.envs as envs
from lmkf_gym.envs import ENV_IDS

# advice the checkers give about every env here, by design: actions in physical units (m/s, rad)
# and unbounded Boxes for estimates and readings (a bound would clip a real estimate)
ALLOWED = ("symmetric and normalized", "infinity", "too low")


def _checked(fn, *args, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kw)
    return [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED)]


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes_with_default_kwargs(env_id):
    env = gym.make(env_id)
    try:
        assert not _checked(check_env, env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["LMKF/CarNav-v0", "LMKF/CarSlamNav-v0"])
def test_check_env_passes_on_random_worlds_with_default_kwargs(env_id):
    env = gym.make(env_id, scenario="random")
    try:
        assert not _checked(check_env, env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["LMKF/CarNav-v0", "LMKF/CarSlamNav-v0", "LMKF/PolicyNav-v0"])
def test_stable_baselines3_checker_passes_on_random_worlds(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.wrappers.RescaleAction(gym.make(env_id, scenario="random").unwrapped, -1.0, 1.0)
    # the remaining advice: float32 actions, and the (10, 2) lookahead points (2-D by design;
    # SB3's MultiInputPolicy flattens them)
    others = [m for m in _checked(sb3_checker.check_env, env, warn=True)
              if "dtype float64" not in m and "waypoints has an unconventional shape" not in m]
    assert not others, others


def _short(env_id, steps):
    """The id's spec with a step limit (kwargs stay the defaults)."""
    return dataclasses.replace(gym.spec(env_id), max_episode_steps=steps)


@pytest.mark.parametrize("num_envs", [2, 4])
@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_vector_envs_run_whole_episodes_through_autoresets(env_id, mode, num_envs):
    """Random actions for 130 steps with 40-step episodes: several autoresets and more than one
    observation epoch (detections of changing count: every info entry must keep its shape)."""
    venv = gym.make_vec(_short(env_id, 40), num_envs=num_envs, vectorization_mode=mode)
    try:
        obs, info = venv.reset(seed=3)
        rng = np.random.default_rng(0)
        low, high = venv.single_action_space.low, venv.single_action_space.high
        ends = 0
        for _ in range(130):
            obs, reward, term, trunc, info = venv.step(rng.uniform(low, high, (num_envs, 2)))
            ends += int(np.sum(term | trunc))
            assert venv.observation_space.contains(obs)
            assert info["true_pose"].shape == (num_envs, 3)
        assert ends >= num_envs * 3
    finally:
        venv.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_env_on_random_worlds_draws_a_new_world_per_episode(mode):
    venv = gym.make_vec(_short("LMKF/CarSlamNav-v0", 25), num_envs=2, vectorization_mode=mode,
                        scenario="random")
    try:
        _, info = venv.reset(seed=11)
        worlds = {int(w) for w in info["world_seed"]}
        for _ in range(80):
            _, _, _, _, info = venv.step(np.zeros((2, 2)))
            worlds |= {int(w) for w in info["world_seed"]}
        assert len(worlds) >= 6  # 2 envs x (1 + 3 autoresets)
    finally:
        venv.close()
