"""The policy task (:class:`experiments.navigation.worlds.PolicyNavEnv`) as N sub-envs in one
process: a ``gymnasium.vector.VectorEnv`` with the policy's observation layout and actions.

Two ways to build it (:func:`make_policy_vector`, ``mode=``):

* ``"native"``: the batched env registered for ``LMKF/CarSlamNav-v0`` with a
  ``vector_entry_point`` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``: N cars
  stepped in one call), mapped to the policy layout by :class:`PolicyNavVector`. Refused with a
  clear error while that id has no ``vector_entry_point``, and for ``estimator="truth"``, whose
  observation needs each world's true trees.
* ``"sync"``: gymnasium's ``SyncVectorEnv`` of N :class:`PolicyNavEnv` (a Python loop over
  single envs): the reference the native env is tested against, and the way until it exists.

Both take the same arguments as :class:`PolicyNavEnv`, so sub-env i reset with seed s_i is the
single env reset with s_i. ``autoreset_mode`` defaults to ``SAME_STEP`` (the final observation
in ``info["final_obs"]``, the reset one returned: what stable-baselines3 expects; the adapter is
:class:`experiments.navigation.sb3_vec_env.SB3VecEnv`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from lmkf_gym.experiments.navigation.worlds import (
    TRUTH,
    PolicyNavEnv,
    env_action,
    inner_env_kwargs,
    policy_observation,
    policy_spaces,
)

SLAM_ID = "LMKF/CarSlamNav-v0"
VECTOR_MODES = ("native", "sync")


class PolicyNavVector(gym.vector.VectorWrapper):
    """A vector env of CarSlamNav (built with ``k_landmarks=K_LANDMARKS``) in the policy layout:
    observations by :func:`~experiments.navigation.worlds.policy_observation` (also the
    ``final_obs`` of a SAME_STEP autoreset), actions in [-1, 1]^2 mapped by
    :func:`~experiments.navigation.worlds.env_action` with the env's speed and steering limits.
    Rewards, terminations, truncations and info pass unchanged."""

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        obs_space, act_space = policy_spaces()
        self.single_observation_space, self.single_action_space = obs_space, act_space
        self.observation_space = batch_space(obs_space, env.num_envs)
        self.action_space = batch_space(act_space, env.num_envs)
        high = env.single_action_space.high
        self.v_max, self.g_max = float(high[0]), float(high[1])

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return policy_observation(obs), info

    def step(self, actions):
        obs, reward, term, trunc, info = self.env.step(env_action(actions, self.v_max, self.g_max))
        if "final_obs" in info:
            final = np.array(info["final_obs"], dtype=object, copy=True)
            for i in np.flatnonzero(info["_final_obs"]):
                final[i] = policy_observation(final[i])
            info = dict(info, final_obs=final)
        return policy_observation(obs), reward, term, trunc, info


def native_available() -> bool:
    """Whether ``LMKF/CarSlamNav-v0`` is registered with a ``vector_entry_point``."""
    import lmkf_gym.envs  # noqa: F401  (registers the ids)

    return gym.spec(SLAM_ID).vector_entry_point is not None


def make_policy_vector(estimator: str = "lmkf", difficulty: int = 0, num_envs: int = 1, world_split: str = "train",
                       *, mode: str = "sync", autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
                       **policy_kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` sub-envs of ``PolicyNavEnv(estimator, difficulty, world_split, **policy_kwargs)``
    in one process (module docstring); ValueError naming a bad ``mode`` or ``num_envs``."""
    if mode not in VECTOR_MODES:
        raise ValueError(f"mode must be one of {list(VECTOR_MODES)}, got {mode!r}")
    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    kw = inner_env_kwargs(estimator, difficulty, world_split, **policy_kwargs)  # validates the names
    if mode == "sync":
        def make():
            return PolicyNavEnv(estimator, difficulty, world_split, **policy_kwargs)
        return gym.vector.SyncVectorEnv([make] * int(num_envs), autoreset_mode=autoreset_mode)
    if estimator == TRUTH:
        raise ValueError("mode='native' needs a SLAM estimator (the truth observation reads each world's trees); "
                         "use mode='sync' for estimator='truth'")
    if not native_available():
        raise ValueError(f"mode='native': {SLAM_ID} has no vector_entry_point registered (the native batched env "
                         f"is not in this checkout); use mode='sync'")
    venv = gym.make_vec(SLAM_ID, num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                        estimator=estimator, autoreset_mode=autoreset_mode, **kw)
    return PolicyNavVector(venv)
