"""``lmkf-gym evaluate --task explore``: an exploration agent on held-out worlds of ``LMKF/CarExplore-v0``.

Episode i is ``reset(seed=seed0 + i)`` of the env with the chosen estimator, split and
difficulty (the seed draws the world, then the noise: every agent and estimator gets the same
worlds, paired). ``--policy`` is ``random`` (:class:`agents.RandomAgent`, seeded with the
episode's seed), ``frontier`` (:class:`agents.FrontierExplorer`), ``info_greedy``
(:class:`agents.InfoGreedyExplorer`) or a policy directory (a learned explorer,
:mod:`experiments.navigation.explore_train`; :class:`agents.PPOPolicy`, its [-1, 1] actions scaled
to the env's box). Each episode's row holds the env's metrics from the truth
(:data:`envs.explore_task.METRIC_KEYS`) with its return; the summary holds their means with 95 %
bootstrap intervals over episodes (:func:`experiments.navigation.stats.bootstrap_ci`).
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os

import numpy as np

from lmkf_gym.experiments.navigation.stats import bootstrap_ci

AGENTS = ("random", "frontier", "info_greedy")
#: the metrics of an episode row (envs.explore_task.METRIC_KEYS; kept here as data so that the
#: command's parser imports no MuJoCo), then the episode's bookkeeping
METRICS = ("trees_total", "trees_mapped", "trees_mapped_fraction", "map_rmse_m", "ate_m", "area_covered_m2",
           "collisions", "final_nees")
EXPLORE_FIELDS = ("episode", "world_seed", *METRICS, "return", "info_gain", "steps", "estimator_failed")


def check_agent(name: str) -> None:
    """ValueError naming the choices unless ``name`` is a baseline or a directory."""
    if name not in AGENTS and not os.path.isdir(name):
        raise ValueError(f"--policy for --task explore must be one of {list(AGENTS)} or a policy directory, "
                         f"got {name!r}")


@functools.lru_cache(maxsize=4)
def _policy(path: str):
    # deferred: loads gymnasium, mujoco, kept out of the command's parser (PPOPolicy loads torch
    # and stable_baselines3 itself when a policy is read)
    from lmkf_gym.agents import PPOPolicy

    return PPOPolicy.load(path)


def make_agent(name: str, env, seed: int):
    """``act(obs)`` of agent ``name`` (a baseline or a policy directory) on the (unwrapped)
    exploration env."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents import FrontierExplorer, InfoGreedyExplorer, RandomAgent

    if name == "random":
        agent = RandomAgent(env.action_space, seed=seed)
        return lambda obs: agent.act(obs, env.dt)
    if name == "frontier":
        agent = FrontierExplorer(env.grid_size, env.grid_cell_m, speed_mps=env.max_speed_mps)
        return lambda obs: agent.act(obs, env.dt)
    if name == "info_greedy":
        agent = InfoGreedyExplorer(env.noise, wheelbase_m=env.wheelbase_m, speed_mps=env.max_speed_mps,
                                   prior_sigma_m=env.task.prior_sigma_m, floor_m=env.task.floor_m,
                                   grid_size=env.grid_size, grid_cell_m=env.grid_cell_m,
                                   visit_radius_m=env.visit_radius_m)
        return lambda obs: agent.act(obs, env.dt, estimator=env.estimator)
    check_agent(name)
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents import policy_files

    policy_files.check_observation_space(name, env.observation_space)
    policy, high = _policy(os.path.abspath(name)), env.action_space.high
    return lambda obs: policy.act(obs) * high


def run_episode(env, agent: str, seed: int, episode: int = 0, trace: list | None = None) -> dict:
    """One episode; ``trace`` (a list) gets one (t, true x, true y, reward_info, landmark RMSE,
    landmarks mapped) tuple a step, for the figures."""
    obs, info = env.reset(seed=seed)
    act = make_agent(agent, env, seed)
    total, gain, steps = 0.0, 0.0, 0
    while True:
        obs, reward, term, trunc, info = env.step(act(obs))
        total += reward
        gain += info["reward_info"]
        steps += 1
        if trace is not None:
            tp = info["true_pose"]
            trace.append((info["time_s"], float(tp[0]), float(tp[1]), info["reward_info"],
                          info["landmark_rmse_m"], info["landmarks_mapped"]))
        if term or trunc:
            break
    row = dict(episode=episode, world_seed=int(info["world_seed"]), **{k: info[k] for k in METRICS})
    row.update({"return": float(total), "info_gain": float(gain), "steps": steps,
                "estimator_failed": bool(info["estimator_failed"])})
    return row


def _chunk(args):
    agent, estimator, difficulty, split, jobs, env_kwargs = args
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.envs.explore import CarExploreEnv

    env = CarExploreEnv(estimator, difficulty=difficulty, world_split=split, **env_kwargs)
    rows = [run_episode(env, agent, seed, ep) for seed, ep in jobs]
    env.close()
    return rows


def evaluate_explore(agent: str, estimator: str, *, difficulty: int = 0, world_split: str = "test",
                     episodes: int = 100, seed0: int = 0, workers: int = 1, env_kwargs: dict | None = None) -> list:
    """The episode rows in episode order (``workers`` processes)."""
    check_agent(agent)
    if int(episodes) < 1 or int(workers) < 1:
        raise ValueError(f"episodes and workers must be >= 1, got {episodes}, {workers}")
    env_kwargs = dict(env_kwargs or {})
    jobs = [(seed0 + i, i) for i in range(int(episodes))]
    if workers == 1:
        rows = _chunk((agent, estimator, difficulty, world_split, jobs, env_kwargs))
    else:
        with mp.get_context("forkserver").Pool(workers) as pool:
            rows = [r for part in pool.map(_chunk, [(agent, estimator, difficulty, world_split, jobs[i::workers],
                                                     env_kwargs) for i in range(workers)]) for r in part]
    return sorted(rows, key=lambda r: r["episode"])


def summarise_explore(rows: list) -> dict:
    """Means of the metrics with 95 % bootstrap intervals over episodes (NaN map RMSEs left out)."""
    out = {"episodes": len(rows), "ci95": {}}
    for key in (*METRICS, "return", "info_gain"):
        est, lo, hi = bootstrap_ci([float(r[key]) for r in rows])
        out[f"mean_{key}"] = est
        out["ci95"][f"mean_{key}"] = [lo, hi]
    out["collision_free_fraction"] = float(np.mean([r["collisions"] == 0 for r in rows]))
    return out
