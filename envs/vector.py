"""The batched env: N cars in one process, a native ``gymnasium.vector.VectorEnv``.

``gym.make_vec("LMKF/CarSlamNav-v0", num_envs=N, vectorization_mode="vector_entry_point",
**kwargs)`` (also ``LMKF/CarNav-v0``, ``LMKF/PolicyNav-v0``, ``LMKF/CarSensors-v0``) builds a
:class:`BatchedEnv` of N sub-envs made with the same kwargs as ``gym.make``. It drives the
sub-envs' own code (the same :class:`envs.task.NavigationTask` and observers as the single env:
no second copy of reward, observation or termination logic); what it batches is the physics.
Each step::

    for every car:   env.step_begin(action_i)        # action check, steering rate, controls
    all cars at once: env.step_physics()             # MuJoCo's mj_step, the control period's
                                                     # substeps, on a pool of ``physics_threads``
                                                     # threads (mj_step releases the GIL)
    for every car:   env.step_end(ok_i)              # sensors, task, observer (the estimator)

so sub-env i reset with seed s_i and driven with the same actions gives, bit for bit, what
``gym.make(id, **kwargs)`` with ``reset(seed=s_i)`` gives (tested, :mod:`tests.envs.test_vector`):
the physics is the same ``mj_step`` on the same ``MjData``, and every other number comes from
the same code on the same values.

``mujoco.rollout.Rollout(nthread=2)`` (one pooled model per world) was measured as the other way
to step all cars in one GIL-releasing call (docs/envs.md, "The batched env"): it restarts every
car from its full physics state at each call and does not hand back the solver's warmstart, so
its trajectories leave ``mj_step``'s (the bit-for-bit equivalence would be lost) for no gain at
these sizes.

Autoreset: ``autoreset_mode`` NEXT_STEP (Gymnasium's default: the step after an episode's end
resets that sub-env and returns its first observation, reward 0), SAME_STEP (what
stable-baselines3 expects: the sub-env is reset in the step that ended it, whose observation
and info are in ``info["final_obs"]`` / ``info["final_info"]``) or DISABLED (the caller resets
the finished sub-envs with ``reset(options={"reset_mask": mask})``), exactly as
``gymnasium.vector.SyncVectorEnv`` does; ``metadata["autoreset_mode"]`` says which.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from copy import deepcopy
from operator import itemgetter

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.envs.car_sensors import CarSensorsEnv
from lmkf_gym.envs.policy_nav import PolicyNavEnv

__all__ = ["BatchedEnv", "make_batched"]


class BatchedEnv(VectorEnv):
    """N sub-envs stepped together (module docstring).

    Parameters
    ----------
    env_fns : N callables, each building one sub-env (a :class:`envs.car_sensors.CarSensorsEnv`
        or an env with its ``step_begin`` / ``step_physics`` / ``step_end`` phases).
    autoreset_mode : ``gymnasium.vector.AutoresetMode`` NEXT_STEP (default), SAME_STEP or
        DISABLED, or its value as a string.
    physics_threads : threads stepping the physics (default 2, the machine's cores; 1 steps
        them in this thread). More threads than cars are not started.
    max_episode_steps : a step limit per episode (truncation, as ``gym.make``'s TimeLimit).
    copy : return copies of the batched observation (as SyncVectorEnv's ``copy``).
    """

    def __init__(self, env_fns, *, autoreset_mode=AutoresetMode.NEXT_STEP, physics_threads: int = 2,
                 max_episode_steps: int | None = None, copy: bool = True):
        self.envs = [fn() for fn in env_fns]
        if not self.envs:
            raise ValueError("BatchedEnv needs num_envs >= 1")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        if isinstance(physics_threads, bool) or not isinstance(physics_threads, int) or physics_threads < 1:
            raise ValueError(f"physics_threads must be an integer >= 1, got {physics_threads!r}")
        if max_episode_steps is not None and (isinstance(max_episode_steps, bool) or
                                              not isinstance(max_episode_steps, int) or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1 or None, got {max_episode_steps!r}")
        self.num_envs = len(self.envs)
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**first.metadata, "autoreset_mode": mode}
        self.render_mode = first.render_mode
        self.autoreset_mode = mode
        self.copy = bool(copy)
        self.max_episode_steps = max_episode_steps
        n_threads = min(physics_threads, self.num_envs)
        self._pool = ThreadPoolExecutor(n_threads) if n_threads > 1 else None
        self._n_threads = n_threads
        self._ok = np.ones(self.num_envs, dtype=bool)
        self._observations = create_empty_array(self.single_observation_space, n=self.num_envs)
        space = self.single_observation_space
        self._flat_keys = ([(key, sub.dtype) for key, sub in space.items()]
                           if isinstance(space, gym.spaces.Dict)
                           and all(isinstance(sub, gym.spaces.Box) for sub in space.values()) else None)
        self._env_obs = [None] * self.num_envs
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset_envs = np.zeros(self.num_envs, dtype=np.bool_)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)

    # -- the physics of every car ---------------------------------------------------------------
    @staticmethod
    def _step_share(envs) -> list:
        return [env.step_physics() for env in envs]

    def _physics(self, stepping) -> np.ndarray:
        """Step the physics of the sub-envs marked in ``stepping``; their ok flags."""
        ok = self._ok
        if self._pool is None:
            for i in np.flatnonzero(stepping).tolist():
                ok[i] = self.envs[i].step_physics()
            return ok
        n = self._n_threads
        idx = np.flatnonzero(stepping)
        shares = [[self.envs[i] for i in idx[t::n]] for t in range(n)]
        for t, res in enumerate(self._pool.map(self._step_share, shares)):
            ok[idx[t::n]] = res
        return ok

    # -- batching the sub-envs' outputs ----------------------------------------------------------
    def _batched_obs(self):
        """The sub-envs' observations as one batch of fresh arrays (NOTES.md: reusing one batch
        breaks SAME_STEP): what ``concatenate`` into the batch space gives (same values and
        dtypes). For a flat Dict of Boxes (every env here) one ``np.array`` of the sub-envs'
        rows per key: no deep copy, and a third of ``np.stack``'s cost at N = 16 (profile.txt)."""
        obs = self._env_obs
        if self._flat_keys is not None:
            out = {}
            for key, dtype in self._flat_keys:
                a = np.array([o[key] for o in obs])
                out[key] = a if a.dtype == dtype else a.astype(dtype)
            return out
        self._observations = concatenate(self.single_observation_space, obs, self._observations)
        return deepcopy(self._observations) if self.copy else self._observations

    def _batched_infos(self, infos: dict, env_infos: list) -> dict:
        """``env_infos`` (one dict per sub-env) added to ``infos`` as ``VectorEnv._add_info``
        adds them one by one (the same arrays, dtypes and ``_key`` masks), key by key over the
        batch when every sub-env has the same flat keys (the envs here always do)."""
        keys = env_infos[0].keys()
        if any(info.keys() != keys for info in env_infos) or any(
                isinstance(v, dict) or k == "final_obs" for k, v in env_infos[0].items()):
            for i, info in enumerate(env_infos):
                infos = self._add_info(infos, info, i)
            return infos
        n = self.num_envs
        mask = np.ones(n, dtype=np.bool_)
        keys = tuple(keys)
        if not keys:
            return infos
        # the values key by key: one itemgetter per sub-env and a transpose, not N dict look-ups
        # per key
        columns = zip(*map(itemgetter(*keys), env_infos)) if len(keys) > 1 else \
            ([info[keys[0]] for info in env_infos],)
        for key, values in zip(keys, columns):
            v0 = values[0]
            if type(v0) in (int, float, bool) or isinstance(v0, np.number):
                array = np.array(values, dtype=type(v0))
            elif isinstance(v0, np.ndarray):
                array = np.array(values)
                if array.dtype != v0.dtype:
                    array = array.astype(v0.dtype)
            else:
                array = np.empty(n, dtype=object)
                for i, v in enumerate(values):
                    array[i] = v
            infos[key], infos[f"_{key}"] = array, mask.copy()
        return infos

    # -- the VectorEnv API ---------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        if seed is None:
            seed = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seed = [int(seed) + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(f"If seeds are passed as a list the length must match num_envs={self.num_envs} "
                             f"but got length={len(seed)}.")
        if options is not None and "reset_mask" in options:   # reset some sub-envs (as SyncVectorEnv)
            options = dict(options)
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},), "
                                 f"got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            self._terminations[mask] = False
            self._truncations[mask] = False
            self._autoreset_envs[mask] = False
            infos = {}
            for i in np.flatnonzero(mask).tolist():
                self._env_obs[i], info = self.envs[i].reset(seed=seed[i], options=options)
                self._elapsed[i] = 0
                infos = self._add_info(infos, info, i)
            return self._batched_obs(), infos
        self._terminations[:] = False
        self._truncations[:] = False
        self._autoreset_envs[:] = False
        self._elapsed[:] = 0
        env_infos = []
        for i, (env, s) in enumerate(zip(self.envs, seed)):
            self._env_obs[i], info = env.reset(seed=s, options=options)
            env_infos.append(info)
        return self._batched_obs(), self._batched_infos({}, env_infos)

    def step(self, actions):
        if isinstance(self.single_action_space, gym.spaces.Box):
            actions = np.asarray(actions)          # rows: what iterate() yields for a Box
        else:
            actions = list(iterate(self.action_space, actions))
        mode = self.autoreset_mode
        n = self.num_envs
        if mode == AutoresetMode.DISABLED and self._autoreset_envs.any():
            raise ValueError(f"autoreset_mode DISABLED: sub-envs {np.flatnonzero(self._autoreset_envs).tolist()} "
                             "ended; reset them first (reset(options={'reset_mask': mask}))")
        resetting = (self._autoreset_envs.tolist() if mode == AutoresetMode.NEXT_STEP else [False] * n)
        envs = self.envs
        for i, env in enumerate(envs):
            if not resetting[i]:
                env.step_begin(actions[i])
        ok = self._physics(~np.array(resetting, dtype=bool)).tolist()
        infos = {}
        env_obs = self._env_obs
        env_infos = [None] * n
        rewards, terms, truncs = [0.0] * n, [False] * n, [False] * n
        elapsed = self._elapsed
        limit = self.max_episode_steps
        same_step = mode == AutoresetMode.SAME_STEP
        for i, env in enumerate(envs):
            if resetting[i]:
                env_obs[i], info = env.reset()
                elapsed[i] = 0
            else:
                obs, r, term, trunc, info = env.step_end(ok[i])
                elapsed[i] += 1
                if limit is not None and elapsed[i] >= limit:
                    trunc = True
                env_obs[i], rewards[i], terms[i], truncs[i] = obs, r, term, trunc
                if same_step and (term or trunc):
                    infos = self._add_info(infos, {"final_obs": obs, "final_info": info}, i)
                    env_obs[i], info = env.reset()
                    elapsed[i] = 0
            env_infos[i] = info
        infos = self._batched_infos(infos, env_infos)
        self._rewards = np.array(rewards, dtype=np.float64)
        self._terminations = np.array(terms, dtype=np.bool_)
        self._truncations = np.array(truncs, dtype=np.bool_)
        self._autoreset_envs = self._terminations | self._truncations
        return (self._batched_obs(), self._rewards.copy(), self._terminations.copy(),
                self._truncations.copy(), infos)

    def render(self):
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        for env in self.envs:
            env.close()


def make_batched(env_cls, num_envs: int = 1, *, autoreset_mode=AutoresetMode.NEXT_STEP,
                 physics_threads: int = 2, max_episode_steps: int | None = None, **kwargs) -> BatchedEnv:
    """A :class:`BatchedEnv` of ``num_envs`` ``env_cls(**kwargs)``."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    return BatchedEnv([lambda: env_cls(**kwargs)] * int(num_envs), autoreset_mode=autoreset_mode,
                      physics_threads=physics_threads, max_episode_steps=max_episode_steps)


# the vector entry points of the ids (envs/__init__.py registers them): make_vec calls them
# with num_envs and the kwargs of gym.make
def car_sensors(num_envs: int = 1, **kwargs) -> BatchedEnv:
    return make_batched(CarSensorsEnv, num_envs, **kwargs)


def car_nav(num_envs: int = 1, **kwargs) -> BatchedEnv:
    return make_batched(CarNavEnv, num_envs, **kwargs)


def car_slam_nav(num_envs: int = 1, **kwargs) -> BatchedEnv:
    return make_batched(CarSlamNavEnv, num_envs, **kwargs)


def policy_nav(num_envs: int = 1, **kwargs) -> BatchedEnv:
    return make_batched(PolicyNavEnv, num_envs, **kwargs)
