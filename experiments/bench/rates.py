"""Timing helpers shared by ``bench env`` and ``bench env --batched``: steps/s of one env and of
a vector env driven by followers, and PPO end to end.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from lmkf_gym.experiments.navigation.train import train


def rate(make_env, act, steps: int, warmup: int, reset_driver=lambda: None, clock=time.perf_counter) -> float:
    """Steps/s of ``steps`` steps after ``warmup``; ``clock=time.process_time`` counts this
    process's CPU time only (what a free core would give, on a loaded machine)."""
    env = make_env()
    try:
        obs, info = env.reset(seed=0)
        for _ in range(warmup):
            obs, _, term, trunc, info = env.step(act(obs, info))
        t0 = clock()
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(act(obs, info))
            if term or trunc:  # e.g. a crash: start again (the reset is timed too)
                reset_driver()
                obs, info = env.reset()
        return steps / (clock() - t0)
    finally:
        env.close()


def follow_vector(venv, n, steps, autoreset_next_step=True):
    """Env steps/s of a vector env driven by one follower per sub-env on obs["waypoint"]."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents import EstimateFollower

    followers = [EstimateFollower(2.0) for _ in range(n)]
    obs = venv.reset() if not autoreset_next_step else venv.reset(seed=0)[0]  # SB3: seeded by .seed()

    def actions(o):
        return np.stack([f.act({"waypoint": o["waypoint"][i], "route_done": o["route_done"][i]}, 0.1)
                         for i, f in enumerate(followers)])

    t0 = time.perf_counter()
    for _ in range(max(1, steps // n)):
        out = venv.step(actions(obs))
        obs, done = out[0], (out[2] | out[3]) if autoreset_next_step else out[2]
        for i in np.flatnonzero(done):
            followers[i].reset()
    return n * max(1, steps // n) / (time.perf_counter() - t0)


def measure_ppo(difficulty=1, steps=8192, n_envs=2, vec="subproc") -> dict | None:
    """PPO end to end (collection and updates) on the random-world policy env with lmkf:
    :func:`experiments.navigation.train.train` with the default recipe for ``steps`` env steps
    (whole rollouts) over ``n_envs`` sub-envs run the ``vec`` way (``subproc``: SubprocVecEnv
    workers, today's recipe; ``batched``: in this process), seed 0, in a temporary directory;
    env steps per wall second and per CPU second (main process and workers), and the seconds
    spent collecting rollouts and updating. None without the rl extra."""
    try:
        # optional extras: stable_baselines3, torch (lmkf-gym[rl])
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        return None

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = train("lmkf", timesteps=steps, n_envs=n_envs, seed=0, out=tmp, difficulty=difficulty,
                     checkpoint_every=10 ** 9, vec=vec, verbose=False)
        wall = time.perf_counter() - t0
    return dict(envs=n_envs, vec=vec,
                timesteps=done["timesteps"], wall_s=wall, steps_per_s=done["timesteps"] / wall,
                steps_per_cpu_s=done["timesteps"] / done["cpu_seconds"], train_s=done["train_seconds"],
                collect_s=done["collect_seconds"], update_s=done["train_seconds"] - done["collect_seconds"],
                note="wall_s includes the start-up (workers: about 1 s)")
