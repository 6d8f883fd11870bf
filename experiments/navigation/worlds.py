"""The policy experiments' env: ``LMKF/PolicyNav-v0`` (:mod:`envs.policy_nav`), re-exported.

The env, its observation layout and action mapping, and the world splits live in ``envs``
(:mod:`envs.policy_nav`, :data:`envs.worlds.WORLD_SPLITS`); the commands of
:mod:`experiments.navigation` import them from here or from there.
"""

from lmkf_gym.envs.policy_nav import (K_LANDMARKS, N_WAYPOINTS, OBS_KEYS, TRUTH, PolicyNavEnv, env_action,
                                      inner_env_kwargs, policy_observation, policy_spaces)
from lmkf_gym.envs.worlds import WORLD_SPLITS

__all__ = ["K_LANDMARKS", "N_WAYPOINTS", "OBS_KEYS", "PolicyNavEnv", "TRUTH", "WORLD_SPLITS", "env_action",
           "inner_env_kwargs", "policy_observation", "policy_spaces"]
