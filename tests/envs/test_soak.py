"""Soak (issue 12 sec. 4; issue 21 sec. 4 for the batched env): a long CarSlamNav episode, many
resets, and the batched env stepping through autoresets stay within a memory bound.

CI size by default (a few thousand steps, a few hundred resets); the longer profile of
docs/reliability.md is the same code with ``LMKF_SOAK_STEPS=100000 LMKF_SOAK_RESETS=2000``.
Memory is the process's resident set (``/proc/self/statm``), read after a warm-up of one whole
episode, so that one-off allocations (MuJoCo model, numpy caches, the map growing to all the
scenario's landmarks: about 3.5 MiB on the closed loop) are excluded.
"""

from __future__ import annotations

import gc
import os

import gymnasium as gym
import numpy as np
import pytest

import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)
from lmkf_gym.agents.estimate_follower import EstimateFollower

STEPS = int(os.environ.get("LMKF_SOAK_STEPS", "4000"))
RESETS = int(os.environ.get("LMKF_SOAK_RESETS", "200"))
SCENARIO = "open_loop"   # 577 m: an episode of ~2,000 steps at 3 m/s
#: resident-set growth allowed per 1,000 steps after warm-up. A leak of one 1 KiB object a
#: step (a kept info dict, a growing history) is ~1 MiB per 1,000 steps and fails this.
MIB_PER_1000_STEPS = 0.25
#: growth allowed over all the resets after warm-up (a leak of 10 KiB per reset fails it).
MIB_FOR_RESETS = 2.0

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc")


def rss_mib() -> float:
    gc.collect()
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def warm_up(env, follower, obs):
    """Drive until the first episode ends (the map has then seen every landmark once)."""
    for _ in range(20_000):
        obs, _, term, trunc, _ = env.step(follower.act(obs))
        if term or trunc:
            follower.reset()
            return env.reset()[0]
    raise AssertionError("the warm-up episode did not end in 20,000 steps")


def drive(env, follower, obs, n):
    ended = 0
    for _ in range(n):
        obs, _, term, trunc, info = env.step(follower.act(obs))
        assert np.all(np.isfinite(info["true_pose"]))
        if term or trunc:
            ended += 1
            obs, _ = env.reset()
            follower.reset()
    return obs, ended


@pytest.mark.slow
def test_a_long_episode_keeps_memory_flat():
    env = gym.make("LMKF/CarSlamNav-v0", scenario=SCENARIO)
    obs, _ = env.reset(seed=0)
    follower = EstimateFollower(3.0)
    obs = warm_up(env, follower, obs)
    samples, ended = [], 0
    for _ in range(STEPS // 1000):
        samples.append(rss_mib())
        obs, n = drive(env, follower, obs, 1000)
        ended += n
    samples.append(rss_mib())
    env.close()
    slope = np.polyfit(np.arange(len(samples)), samples, 1)[0]  # MiB per 1,000 steps
    assert ended >= 1                      # the window spans an episode end and a reset
    print(f"soak: {STEPS} steps ({ended} episode ends) after warm-up, RSS {samples[0]:.1f} -> {samples[-1]:.1f} MiB, "
          f"{slope * 1024:.1f} KiB per 1,000 steps")
    assert slope < MIB_PER_1000_STEPS, samples


@pytest.mark.slow
def test_many_resets_keep_memory_flat():
    env = gym.make("LMKF/CarSlamNav-v0", scenario=SCENARIO)
    obs, _ = env.reset(seed=0)
    follower = EstimateFollower(3.0)
    for i in range(20):                                    # warm-up
        env.reset(seed=i)
        drive(env, follower, obs, 5)
    before = rss_mib()
    for i in range(RESETS):
        obs, _ = env.reset(seed=1000 + i)
        follower.reset()
        obs, _ = drive(env, follower, obs, 5)
    after = rss_mib()
    env.close()
    print(f"soak: {RESETS} resets, RSS {before:.1f} -> {after:.1f} MiB "
          f"({(after - before) * 1024 / RESETS:.2f} KiB per reset)")
    assert after - before < MIB_FOR_RESETS


BATCH = 4


@pytest.mark.slow
def test_the_batched_env_keeps_memory_flat_through_steps_and_autoresets():
    """The native batched env (envs.vector.BatchedEnv, 4 CarSlamNav sub-envs on level-0 random
    worlds: episodes of 500-750 steps, so the window holds several autoresets into new worlds),
    on its threaded path (physics_threads=2: two threads each running whole sub-env steps and
    their autoresets), one follower per sub-env, after a warm-up in which every sub-env
    finished an episode: the RSS slope per 1,000 env steps is within the single env's bound."""
    venv = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=BATCH, vectorization_mode="vector_entry_point",
                        scenario="random", difficulty=0, physics_threads=2)
    assert venv.unwrapped._n_threads == 2
    followers = [EstimateFollower(2.0) for _ in range(BATCH)]
    obs, _ = venv.reset(seed=0)

    def step(obs):
        a = np.stack([f.act({"waypoint": obs["waypoint"][i], "route_done": obs["route_done"][i]})
                      for i, f in enumerate(followers)])
        obs, _, term, trunc, info = venv.step(a)
        assert np.all(np.isfinite(info["true_pose"]))
        done = term | trunc
        for i in np.flatnonzero(done):
            followers[i].reset()
        return obs, done

    ended = np.zeros(BATCH, dtype=bool)
    for _ in range(5000):                                   # warm-up: every sub-env ends once
        obs, done = step(obs)
        ended |= done
        if ended.all():
            break
    assert ended.all(), "a warm-up episode did not end in 5,000 steps"
    samples, n_ended = [], 0
    for _ in range(max(2, STEPS // 1000)):
        samples.append(rss_mib())
        for _ in range(1000 // BATCH):
            obs, done = step(obs)
            n_ended += int(done.sum())
    samples.append(rss_mib())
    venv.close()
    slope = np.polyfit(np.arange(len(samples)), samples, 1)[0]  # MiB per 1,000 env steps
    assert n_ended >= 2                    # the window spans autoresets
    print(f"soak (batched, {BATCH} sub-envs): {STEPS} env steps ({n_ended} episode ends) after warm-up, RSS "
          f"{samples[0]:.1f} -> {samples[-1]:.1f} MiB, {slope * 1024:.1f} KiB per 1,000 env steps")
    assert slope < MIB_PER_1000_STEPS, samples
