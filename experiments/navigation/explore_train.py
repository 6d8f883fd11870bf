"""A learned explorer for ``LMKF/CarExplore-v0``: clone a baseline explorer, then PPO through the batched env.

The recipe (issue 25 sec. 2; the BC-then-RL recipe of ``lmkf-gym imitate``, Rajeswaran et al.
2018), one run per (estimator, seed):

1. **Demonstrations.** The teacher (``teacher``: :class:`agents.InfoGreedyExplorer` or
   :class:`agents.FrontierExplorer`, :func:`experiments.navigation.explore_eval.make_agent`)
   explores ``demos`` training worlds on the run's estimator, episode i = ``reset(seed=
   DEMO_SEED_STRIDE seed + i)`` of the ``train`` split (disjoint from the test worlds). The
   executed action is the teacher's plus Gaussian noise of ``noise`` in the [-1, 1] box, the label
   the teacher's clean action (DART, Laskey et al. 2017).
2. **Cloning** (:func:`experiments.navigation.imitate.clone`): the PPO policy's mean fitted to the
   labels, its critic to the discounted returns-to-go of the env's reward (information gain minus
   the contact penalty), the observation statistics set from the demonstrations; log std
   ``log_std``.
3. **PPO** (stable-baselines3) from that start on the env's own reward for ``ppo_steps`` steps,
   through the batched env (:func:`explore_vector`: ``gym.make_vec("LMKF/CarExplore-v0",
   num_envs=N, vectorization_mode="vector_entry_point")``, SAME_STEP autoreset, actions rescaled
   to [-1, 1], :class:`experiments.navigation.sb3_vec_env.SB3VecEnv`), ``VecNormalize`` on the
   observations only. Settings :data:`FINETUNE_PPO`: a smaller learning rate and clip range than
   PPO from scratch, so that the first updates (with a critic fitted to the teacher) do not
   undo the clone.
   ``ppo_env_kwargs`` change PPO's env only: ``terminate_on_collision=True`` ends a training
   episode at a touch (the clone drives into trees the teacher never came near, and without it
   an episode can spend a minute pushing against one).

Writes ``<out>/bc`` (the clone) and ``<out>/ppo`` (after PPO) as data-only policy directories
(:mod:`agents.policy_files`) with ``config.json``; evaluate either with ``lmkf-gym evaluate --task
explore --policy DIR``. The module imports stable-baselines3 and torch at the top (the ``rl`` extra,
like :mod:`experiments.navigation.sb3_vec_env`): only training code imports it.
"""

from __future__ import annotations

import json
import os
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import lmkf_gym.envs  # noqa: F401  (registers the ids)
from lmkf_gym.agents import policy_files
from lmkf_gym.envs.explore import CarExploreEnv
from lmkf_gym.experiments.navigation.explore_eval import make_agent
from lmkf_gym.experiments.navigation.imitate import clone, returns_to_go, set_obs_statistics
from lmkf_gym.experiments.navigation.sb3_vec_env import SB3VecEnv

EXPLORE_ID = "LMKF/CarExplore-v0"
TEACHERS = ("info_greedy", "frontier")
#: demonstration worlds of seed s start at reset(seed=DEMO_SEED_STRIDE * s): disjoint across seeds
DEMO_SEED_STRIDE = 10_000
#: PPO from the clone: 8 sub-envs x 256 steps a rollout, 5 epochs of batches of 256
FINETUNE_PPO = dict(n_steps=256, batch_size=256, n_epochs=5, learning_rate=1e-4, clip_range=0.1, gamma=0.99,
                    gae_lambda=0.95, ent_coef=0.0)
NET_ARCH = (128, 128)


def explore_vector(estimator: str, num_envs: int, *, difficulty: int = 0, world_split: str = "train",
                   env_kwargs: dict | None = None):
    """``num_envs`` CarExplore sub-envs in one process (the batched env), SAME_STEP autoreset,
    actions in [-1, 1]^2 (Gymnasium's vector ``RescaleAction``)."""
    v = gym.make_vec(EXPLORE_ID, num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                     autoreset_mode=AutoresetMode.SAME_STEP, estimator=estimator, difficulty=difficulty,
                     world_split=world_split, **(env_kwargs or {}))
    return gym.wrappers.vector.RescaleAction(v, -1.0, 1.0)


def collect(estimator: str, teacher: str, episodes: int, seed0: int, *, noise: float = 0.1, difficulty: int = 0,
            gamma: float = 0.99, env_kwargs: dict | None = None, verbose: bool = True):
    """The teacher's demonstrations: observations (dict of (n, ...) arrays), clean actions in
    [-1, 1] (n, 2), discounted returns-to-go (n,), and one row per episode (its metrics)."""
    if teacher not in TEACHERS:
        raise ValueError(f"teacher must be one of {list(TEACHERS)}, got {teacher!r}")
    env = CarExploreEnv(estimator, difficulty=difficulty, world_split="train", **(env_kwargs or {}))
    high = env.action_space.high
    rng = np.random.default_rng(np.random.SeedSequence([int(seed0), 25]))
    obs_rows, actions, returns, rows = {k: [] for k in env.observation_space.spaces}, [], [], []
    t0 = time.process_time()
    for i in range(int(episodes)):
        obs, _ = env.reset(seed=int(seed0) + i)
        act = make_agent(teacher, env, int(seed0) + i)
        rewards = []
        while True:
            a = np.clip(np.asarray(act(obs), dtype=float) / high, -1.0, 1.0)
            for k, v in obs.items():
                obs_rows[k].append(v)
            actions.append(a)
            obs, r, term, trunc, info = env.step(np.clip(a + noise * rng.standard_normal(2), -1.0, 1.0) * high)
            rewards.append(r)
            if term or trunc:
                break
        returns.append(returns_to_go(rewards, gamma))   # no bootstrap at the time limit: time_left is observed
        rows.append(dict(world_seed=int(info["world_seed"]), trees_mapped=int(info["trees_mapped"]),
                         collisions=int(info["collisions"]), steps=len(rewards)))
        if verbose:
            print(f"[explore-train] demo {i + 1}/{episodes} ({teacher}, {estimator}): {rows[-1]['trees_mapped']} "
                  f"trees, {rows[-1]['collisions']} collisions ({time.process_time() - t0:.0f} CPU-s)", flush=True)
    env.close()
    return ({k: np.asarray(v, dtype=np.float64) for k, v in obs_rows.items()}, np.asarray(actions),
            np.concatenate(returns), rows)


def _save(directory, model, venv, config) -> None:
    policy_files.save(directory, model, venv)
    with open(os.path.join(directory, "config.json"), "w") as f:
        json.dump(config, f, indent=1)


def train_explorer(out: str, estimator: str = "lmkf", seed: int = 0, *, teacher: str = "info_greedy",
                   demos: int = 40, noise: float = 0.1, epochs: int = 30, log_std: float = -1.6,
                   ppo_steps: int = 150_000, num_envs: int = 8, difficulty: int = 0, env_kwargs: dict | None = None,
                   ppo_env_kwargs: dict | None = None, verbose: bool = True) -> dict:
    """The recipe of the module docstring; returns the run's summary (also ``<out>/done.json``;
    a finished run is not redone). ``env_kwargs`` apply to the demonstrations and to PPO;
    ``ppo_env_kwargs`` on top of them to PPO's env only (e.g. ``terminate_on_collision=True``:
    a touch ends the training episode, so it costs the information still to be gained)."""
    done_path = os.path.join(out, "done.json")
    if os.path.exists(done_path):
        with open(done_path) as f:
            return json.load(f)
    torch.set_num_threads(1)
    set_random_seed(int(seed))
    c0, w0 = time.process_time(), time.time()
    obs, actions, returns, demo_rows = collect(estimator, teacher, demos, DEMO_SEED_STRIDE * int(seed), noise=noise,
                                               difficulty=difficulty, env_kwargs=env_kwargs, verbose=verbose)
    c_demo = time.process_time() - c0
    venv = VecNormalize(VecMonitor(SB3VecEnv(explore_vector(estimator, num_envs, difficulty=difficulty,
                                                            env_kwargs={**(env_kwargs or {}),
                                                                        **(ppo_env_kwargs or {})}))),
                        norm_obs=True, norm_reward=False, clip_obs=10.0)
    set_obs_statistics(venv, obs)
    arch = list(NET_ARCH)
    model = PPO("MultiInputPolicy", venv, seed=int(seed), device="cpu", verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch)), **FINETUNE_PPO)
    venv.seed(int(seed) * DEMO_SEED_STRIDE + 5_000)   # after PPO's own env.seed(seed): worlds after the demos'
    losses = clone(model.policy, venv.normalize_obs(obs), actions, returns, epochs=epochs, seed=int(seed),
                   log_std=log_std, verbose=verbose)
    config = dict(estimator=estimator, difficulty=difficulty, seed=int(seed), teacher=teacher, demos=int(demos),
                  noise=float(noise), epochs=int(epochs), log_std=float(log_std), samples=int(len(actions)),
                  teacher_trees_mapped=float(np.mean([r["trees_mapped"] for r in demo_rows])),
                  teacher_collisions=int(sum(r["collisions"] for r in demo_rows)), env_kwargs=env_kwargs,
                  ppo_env_kwargs=ppo_env_kwargs, num_envs=int(num_envs), ppo=dict(FINETUNE_PPO, net_arch=arch), **losses)
    _save(os.path.join(out, "bc"), model, venv, dict(config, stage="bc", ppo_steps=0))
    c1 = time.process_time()
    if ppo_steps > 0:
        model.learn(int(ppo_steps))
    c_ppo = time.process_time() - c1
    _save(os.path.join(out, "ppo"), model, venv, dict(config, stage="ppo", ppo_steps=int(ppo_steps)))
    venv.close()
    done = dict(config, ppo_steps=int(ppo_steps), demo_cpu_s=round(c_demo, 1), ppo_cpu_s=round(c_ppo, 1),
                cpu_s=round(time.process_time() - c0, 1), wall_s=round(time.time() - w0, 1))
    with open(done_path, "w") as f:
        json.dump(done, f, indent=1)
    if verbose:
        print(f"[explore-train] {out}: {done['cpu_s']} CPU-s ({done['demo_cpu_s']} demos, {done['ppo_cpu_s']} PPO), "
              f"{done['wall_s']} s wall", flush=True)
    return done
