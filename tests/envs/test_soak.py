"""Soak (issue 12 sec. 4): a long CarSlamNav episode and many resets stay within a memory bound.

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
