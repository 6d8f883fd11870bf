"""stable-baselines3's ``VecEnv`` interface over any ``gymnasium.vector.VectorEnv``.

SB3 (2.x) has its own vector interface: ``reset() -> obs`` (seeds and options given before by
``seed()`` / ``set_options()``), ``step_async(actions)`` + ``step_wait() -> (obs, rewards,
dones, infos)`` with ``dones = terminated | truncated``, one info dict per sub-env, and a finished
sub-env reset inside the same ``step_wait``: its info carries the last observation of the
episode as ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` (truncated and
not terminated, which PPO bootstraps with the value of that observation), and the observation
returned for it is the first of the next episode (Gymnasium's ``SAME_STEP`` autoreset).
:class:`SB3VecEnv` maps a Gymnasium vector env onto that:

* ``autoreset_mode`` SAME_STEP: the final observation and info are read from the vector env's
  ``info["final_obs"]`` / ``info["final_info"]``; DISABLED: the adapter resets the finished
  sub-envs itself (``reset(options={"reset_mask": done})``). NEXT_STEP (Gymnasium's default)
  cannot be mapped (its reset happens one call later, taking an action) and is refused.
* Gymnasium's batched info (``info[key][i]`` with the mask ``info["_" + key]``) becomes SB3's
  list of dicts; a finished sub-env's dict is the info of its last step, as SB3's
  ``DummyVecEnv`` gives, and the reset's info goes to ``reset_infos``.
* Observations (a dict of arrays, or an array) are copied out of the vector env's buffers;
  rewards are float32 and dones bool, as ``DummyVecEnv`` returns them, so a run through
  ``SB3VecEnv(SyncVectorEnv(envs))`` equals one through ``DummyVecEnv(envs)`` step for step.
* ``get_attr`` / ``set_attr`` / ``env_method`` reach the sub-envs of Gymnasium's
  ``SyncVectorEnv`` and of the batched env (:class:`envs.vector.BatchedEnv`); on another vector
  env they use the vector env's own attribute or method, once, for every sub-env.
  ``env_is_wrapped`` is False (there are no per-env wrappers to find).

Episode statistics: wrap in SB3's ``VecMonitor``; observation normalisation: ``VecNormalize``.

This module imports stable-baselines3 at the top: it is part of the ``rl`` extra and is imported
only by code that trains (``experiments.navigation.train``, the bench), never by a core import.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv  # rl extra (module docstring)

from lmkf_gym.envs.vector import BatchedEnv

SUPPORTED_AUTORESET = (AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


def unbatch_info(info: dict, n: int) -> list[dict]:
    """Gymnasium's batched info (``info[key][i]`` present where ``info["_" + key][i]``; nested
    dicts alike) as ``n`` per-env dicts. Entries are copied, so a vector env that reuses its
    info arrays cannot change them later."""
    out = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        rows = range(n) if mask is None else np.flatnonzero(mask)
        if isinstance(value, dict):
            sub = unbatch_info(value, n)
            for i in rows:
                out[i][key] = sub[i]
        else:
            for i in rows:
                v = value[i]
                out[i][key] = v.copy() if isinstance(v, np.ndarray) else v
    return out


def _copy_obs(obs):
    if isinstance(obs, dict):
        return {k: np.array(v) for k, v in obs.items()}
    return np.array(obs)


def _obs_row(obs, i):
    if isinstance(obs, dict):
        return {k: np.array(v[i]) for k, v in obs.items()}
    return np.array(obs[i])


class SB3VecEnv(VecEnv):
    """A Gymnasium vector env (autoreset SAME_STEP or DISABLED) as an SB3 ``VecEnv`` (module
    docstring). ``vector_env`` is the wrapped env; closing the adapter closes it."""

    def __init__(self, vector_env: gym.vector.VectorEnv):
        mode = vector_env.metadata.get("autoreset_mode")
        if mode is not None and not isinstance(mode, AutoresetMode):
            mode = AutoresetMode(mode)
        if mode not in SUPPORTED_AUTORESET:
            raise ValueError(f"SB3VecEnv needs a vector env whose metadata['autoreset_mode'] is one of "
                             f"{[m.name for m in SUPPORTED_AUTORESET]}, got {mode}; build it with "
                             f"autoreset_mode=AutoresetMode.SAME_STEP")
        self.vector_env = vector_env
        self.autoreset_mode = mode
        self._actions = None
        super().__init__(vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space)

    # -- stepping ------------------------------------------------------------------------
    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options else {}
        if any(o != options for o in self._options):
            raise ValueError("SB3VecEnv: set_options with different options per sub-env is not supported "
                             "(a Gymnasium vector env takes one options dict)")
        obs, info = self.vector_env.reset(seed=seeds, options=dict(options) or None)
        self.reset_infos = unbatch_info(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return _copy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.vector_env.step(self._actions)
        terminated, truncated = np.asarray(terminated, dtype=bool), np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            final_obs, final_info = info.get("final_obs"), info.get("final_info", {})
            step_info = {k: v for k, v in info.items()
                         if k not in ("final_obs", "_final_obs", "final_info", "_final_info")}
            infos = unbatch_info(step_info, self.num_envs)
            finals = unbatch_info(final_info, self.num_envs) if dones.any() else None
            for i in np.flatnonzero(dones):
                self.reset_infos[i] = infos[i]          # the reset's info ...
                infos[i] = finals[i]                    # ... and the last step's, as DummyVecEnv
                infos[i]["terminal_observation"] = _obs_row(final_obs, i) if isinstance(final_obs, dict) \
                    else final_obs[i]
        else:  # DISABLED: reset the finished sub-envs here
            infos = unbatch_info(info, self.num_envs)
            if dones.any():
                for i in np.flatnonzero(dones):
                    infos[i]["terminal_observation"] = _obs_row(obs, i)
                obs, reset_info = self.vector_env.reset(options={"reset_mask": dones.copy()})
                resets = unbatch_info(reset_info, self.num_envs)
                for i in np.flatnonzero(dones):
                    self.reset_infos[i] = resets[i]
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return _copy_obs(obs), np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.vector_env.close()

    # -- attributes ----------------------------------------------------------------------
    def _sub_envs(self):
        base = self.vector_env.unwrapped
        return base.envs if isinstance(base, (gym.vector.SyncVectorEnv, BatchedEnv)) else None

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        envs = self._sub_envs()
        idx = self._get_indices(indices)
        if envs is None:
            return [getattr(self.vector_env, attr_name)] * len(list(idx))
        return [envs[i].get_wrapper_attr(attr_name) for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        envs = self._sub_envs()
        if envs is None:
            setattr(self.vector_env, attr_name, value)
            return
        for i in self._get_indices(indices):
            setattr(envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        envs = self._sub_envs()
        idx = list(self._get_indices(indices))
        if envs is None:
            return [getattr(self.vector_env, method_name)(*method_args, **method_kwargs)] * len(idx)
        return [envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs) for i in idx]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self):
        frames = self.vector_env.render()
        return list(frames) if frames is not None else [None] * self.num_envs
