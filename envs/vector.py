"""The batched env: N cars in one process, a native ``gymnasium.vector.VectorEnv``.

``gym.make_vec("LMKF/CarSlamNav-v0", num_envs=N, vectorization_mode="vector_entry_point",
**kwargs)`` (also ``LMKF/CarNav-v0``, ``LMKF/PolicyNav-v0``, ``LMKF/CarSensors-v0``) builds a
:class:`BatchedEnv` of N sub-envs made with the same kwargs as ``gym.make``. It drives the
sub-envs' own code (the same :class:`envs.task.NavigationTask` and observers as the single env:
no second copy of reward, observation or termination logic). Each step, every sub-env i runs its
step::

    for every car, in this thread:  env.step_begin(action_i)   # action check, steering rate, controls
    then for every car, threaded:   ok = env.step_physics()    # the control period's mj_step
                                                                # (releases the GIL)
                                    env.step_end(ok)           # sensors, task, observer (estimator)
                                    + its autoreset (SAME_STEP / NEXT_STEP) and the step limit

the threaded part on ``physics_threads`` threads (this one and a pool's workers; 1: all in this
thread), each taking the next sub-env from one shared counter when it is free (measured against
fixed shares, thread t taking sub-envs t, t + k, ..., and against a pipeline of this thread's
Python and one worker's physics: docs/results/batched_env/shares.txt). While one thread runs a
car's Python (GIL held), the other runs another car's ``mj_step`` (GIL released): what the
threads gain is the physics hidden behind the Python of other cars; the Python itself runs one
thread at a time, so a step costs at least its Python (docs/envs.md, "The batched env"). Sub-env i writes
its observation into row i of this step's freshly allocated batch arrays (one ``np.empty`` per
key: a reused batch breaks SAME_STEP, NOTES.md) and its info into slot i; the infos are batched
after the join, in index order. So sub-env i reset with seed s_i and driven with the same
actions gives, bit for bit, what ``gym.make(id, **kwargs)`` with ``reset(seed=s_i)`` gives, with
any number of threads and whatever their timing (tested, :mod:`tests.envs.test_vector`): each
number comes from the same code on the same values of one sub-env. A bad action is refused by its
sub-env's ``step_begin`` before any car has stepped (the lowest index's, as SyncVectorEnv; the
sub-envs before it have taken their steering command). An exception in the threaded part (a bug:
the envs raise none on valid actions) does not stop the other sub-envs; the lowest index's is
raised once all have run, whatever the threads' timing, and the batch must then be reset.
``info["estimator_ms"]`` (``timing_info=True``) is wall time, so with threads it includes the
waits for the GIL held by another sub-env's Python.

Thread safety (checked 2026-12-25 on models, lmkf, envs, agents): the sub-envs share no mutable
state. Each has its own ``MjModel`` and ``MjData`` (:class:`envs.physics.CarPhysics` compiles its
own; a new world moves that model's tree geoms), world sampler, random generators (its
``np_random`` and :mod:`envs.seeding` streams), estimator and renderer (``render`` is called
only from the caller's thread, never during a step). No module keeps a cache or mutable global
(no ``lru_cache``/``functools.cache``, no module-level dict or list written at run time, no class
attribute assigned at run time); the one lazily set global, ``lmkf.blas_threads._setter``, gets
the same value from any thread. ``numpy.errstate`` is per thread (a context variable in numpy
2.x: checked); ``warnings.catch_warnings`` is process-wide and not thread safe, and only
``lmkf.metrics.rmse_per_step`` (offline, never in a step) uses it.
:func:`lmkf.blas_threads.single_threaded` limits OpenBLAS per calling thread
(``openblas_set_num_threads_local``). In the batched env itself, sub-env i writes only slot i
of the step's arrays and lists (``dict`` and ``list`` item writes are atomic under the GIL).
A change to those modules that adds shared state breaks this (the threaded equivalence tests
would then fail only by chance: keep them free of it).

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
    physics_threads : threads stepping the sub-envs, this one included (default 2, the
        machine's cores; 1 steps them all in this thread). More threads than sub-envs are not
        started.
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
        # this thread runs one share itself: the pool has the other n_threads - 1 workers
        self._pool = ThreadPoolExecutor(n_threads - 1) if n_threads > 1 else None
        self._n_threads = n_threads
        self._observations = create_empty_array(self.single_observation_space, n=self.num_envs)
        space = self.single_observation_space
        self._flat_keys = ([(key, sub.shape, sub.dtype) for key, sub in space.items()]
                           if isinstance(space, gym.spaces.Dict)
                           and all(isinstance(sub, gym.spaces.Box) for sub in space.values()) else None)
        self._env_obs = [None] * self.num_envs
        self._autoreset_envs = np.zeros(self.num_envs, dtype=np.bool_)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)

    # -- stepping the sub-envs ------------------------------------------------------------------
    def _run(self, fn) -> None:
        """``fn(i)`` for every sub-env i: in this thread, or on this thread and the pool's
        workers (module docstring). An exception of a sub-env does not stop the others: the
        one of the lowest index is raised once all have run, whatever the threads' timing."""
        n = self.num_envs
        errors = {}

        def guarded(i):
            try:
                fn(i)
            except Exception as e:   # noqa: BLE001  (raised below, after the join)
                errors[i] = e
        if self._pool is None:
            for i in range(n):
                guarded(i)
        else:
            order = iter(range(n))          # next() on it is atomic under the GIL

            def share():
                for i in order:
                    guarded(i)
            futures = [self._pool.submit(share) for _ in range(1, self._n_threads)]
            share()
            for f in futures:
                f.result()
        if errors:
            raise errors[min(errors)]

    # -- batching the sub-envs' outputs ----------------------------------------------------------
    def _fresh_rows(self) -> list:
        """(key, np.empty((N,) + shape, dtype)) per key of a flat Dict-of-Boxes observation
        space (every env here), the rows filled by the sub-envs; [] for other spaces."""
        if self._flat_keys is None:
            return []
        n = self.num_envs
        return [(key, np.empty((n,) + shape, dtype)) for key, shape, dtype in self._flat_keys]

    def _batched_obs(self):
        """The sub-envs' observations as one batch of fresh arrays (NOTES.md: reusing one batch
        breaks SAME_STEP): what ``concatenate`` into the batch space gives (same values and
        dtypes). For a flat Dict of Boxes (every env here) one ``np.array`` of the sub-envs'
        rows per key: no deep copy, and a third of ``np.stack``'s cost at N = 16 (profile.txt)."""
        obs = self._env_obs
        if self._flat_keys is not None:
            out = {}
            for key, _, dtype in self._flat_keys:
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
            self._autoreset_envs[mask] = False
            infos = {}
            for i in np.flatnonzero(mask).tolist():
                self._env_obs[i], info = self.envs[i].reset(seed=seed[i], options=options)
                self._elapsed[i] = 0
                infos = self._add_info(infos, info, i)
            return self._batched_obs(), infos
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
        envs, env_obs, elapsed = self.envs, self._env_obs, self._elapsed
        limit = self.max_episode_steps
        same_step = mode == AutoresetMode.SAME_STEP
        # this step's outputs, fresh (NOTES.md: a reused batch breaks SAME_STEP); sub-env i
        # writes only its own slot i, so no two threads write the same memory
        rows = self._fresh_rows()
        rewards = np.zeros(n, dtype=np.float64)
        terms = np.zeros(n, dtype=np.bool_)
        truncs = np.zeros(n, dtype=np.bool_)
        env_infos = [None] * n
        finals = [None] * n

        # the actions first, on this thread, in index order: a bad one is refused (by its
        # sub-env's own check) before any sub-env has stepped
        for i in range(n):
            if not resetting[i]:
                envs[i].step_begin(actions[i])

        def step_one(i):
            env = envs[i]
            if resetting[i]:
                obs, info = env.reset()
                elapsed[i] = 0
            else:
                obs, r, term, trunc, info = env.step_end(env.step_physics())
                elapsed[i] += 1
                if limit is not None and elapsed[i] >= limit:
                    trunc = True
                rewards[i], terms[i], truncs[i] = r, term, trunc
                if same_step and (term or trunc):
                    finals[i] = {"final_obs": obs, "final_info": info}
                    obs, info = env.reset()
                    elapsed[i] = 0
            env_obs[i] = obs
            env_infos[i] = info
            for key, batch in rows:
                batch[i] = obs[key]

        self._run(step_one)
        infos = {}
        for i, final in enumerate(finals):
            if final is not None:
                infos = self._add_info(infos, final, i)
        infos = self._batched_infos(infos, env_infos)
        self._autoreset_envs = terms | truncs
        obs = dict(rows) if self._flat_keys is not None else self._batched_obs()
        return obs, rewards, terms, truncs, infos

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
