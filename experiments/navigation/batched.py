"""The policy task (``LMKF/PolicyNav-v0``, :class:`envs.policy_nav.PolicyNavEnv`) as N sub-envs in
one process: a ``gymnasium.vector.VectorEnv`` with the policy's observation layout and actions.

Two ways to build it (:func:`make_policy_vector`, ``mode=``):

* ``"native"`` (the default): the batched env :class:`envs.vector.BatchedEnv`
  (``gym.make_vec("LMKF/PolicyNav-v0", num_envs=N, vectorization_mode="vector_entry_point",
  ...)``: each sub-env's own step phases, run whole on 2 threads);
* ``"sync"``: gymnasium's ``SyncVectorEnv`` of N ``PolicyNavEnv`` (a Python loop over single
  envs), the reference.

Both take the same arguments as ``PolicyNavEnv``, so sub-env i reset with seed s_i is the single
env reset with s_i (the batched env's equivalence tests, tests/envs/test_vector.py).
``autoreset_mode`` defaults to ``SAME_STEP`` (the final observation in ``info["final_obs"]``, the
reset one returned: what stable-baselines3 expects; the adapter is
:class:`experiments.navigation.sb3_vec_env.SB3VecEnv`).
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.vector import AutoresetMode

import lmkf_gym.envs
from lmkf_gym.envs.policy_nav import PolicyNavEnv, inner_env_kwargs

POLICY_ID = "LMKF/PolicyNav-v0"
VECTOR_MODES = ("native", "sync")


def make_policy_vector(estimator: str = "lmkf", difficulty: int = 0, num_envs: int = 1, world_split: str = "train",
                       *, mode: str = "native", autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
                       physics_threads: int = 2, **policy_kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` sub-envs of ``PolicyNavEnv(estimator, difficulty, world_split, **policy_kwargs)``
    in one process (module docstring; ``physics_threads``: the native env's threads);
    ValueError naming a bad ``mode``, ``num_envs`` or env argument."""
    if mode not in VECTOR_MODES:
        raise ValueError(f"mode must be one of {list(VECTOR_MODES)}, got {mode!r}")
    if isinstance(num_envs, bool) or int(num_envs) != num_envs or int(num_envs) < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    inner_env_kwargs(estimator, difficulty, world_split, **policy_kwargs)  # validates the names first
    kw = dict(estimator=estimator, difficulty=difficulty, world_split=world_split, **policy_kwargs)
    if mode == "sync":
        return gym.vector.SyncVectorEnv([lambda: PolicyNavEnv(**kw)] * int(num_envs), autoreset_mode=autoreset_mode)
    return gym.make_vec(POLICY_ID, num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                        autoreset_mode=autoreset_mode, physics_threads=physics_threads, **kw)
