"""What gymnasium's async vector env can give on this machine, whatever the env does.

``lmkf-gym bench env --random-worlds`` measures the async vector env on the SLAM env; this
module measures the same vector env on a stand-in env (:class:`BusyEnv`) that does no work but
spin for a given CPU time per step, so the speed-up of 2 async envs over one bare env splits
into what the protocol itself allows and what the env's own observation and info cost:

* ``protocol``: a flat 8-float Box observation and an empty info, the step spinning for the
  SLAM env's measured step time. Every async step is two pipe round trips (the action out, the
  small result tuple back) and a shared-memory write; on a 2-core machine the main process
  shares the cores with the two workers. This is the ceiling for an env of that step cost.
* ``with_env_io``: the same spin, returning a recorded observation (the SLAM env's dict space)
  and info dict of the real env, so the worker writes every key to shared memory and pickles
  the info, and the main process merges it (``VectorEnv._add_info``, per key and env).

Ratios are against the same :class:`BusyEnv` stepped alone in this process (one env, no vector
wrapper), as the target "2 async envs >= 1.6x one env" is stated.

The protocol's fixed cost C (:func:`protocol_cost_us`) is the wall time of one step of 2 async
stand-in envs that do no work at all. With a step of T seconds spent in each worker, a vector
step of 2 envs takes at least T + C, so 2 envs give at most 2 T / (T + C) times one bare env:
1.6x needs T >= 4 C.
"""

from __future__ import annotations

import argparse
import functools
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class BusyEnv(gym.Env):
    """An env that spins for ``step_s`` seconds of CPU per step and returns a fixed observation
    and info (``obs_space``/``obs``/``info``: by default an 8-float Box and an empty info).
    Episodes truncate after ``episode_steps`` steps (autoresets happen as in a real run)."""

    metadata = {"render_modes": []}

    def __init__(self, step_s=2e-4, obs_space=None, obs=None, info=None, episode_steps=600):
        self.step_s = float(step_s)
        self.observation_space = obs_space if obs_space is not None else spaces.Box(-1.0, 1.0, (8,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._obs = obs if obs is not None else np.zeros(8, np.float32)
        self._info = dict(info or {})
        self.episode_steps = int(episode_steps)
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._copy_obs(), {}

    def step(self, action):
        t_end = time.perf_counter() + self.step_s
        while time.perf_counter() < t_end:
            pass
        self._t += 1
        info = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in self._info.items()}
        return self._copy_obs(), 0.0, False, self._t >= self.episode_steps, info

    def _copy_obs(self):  # new arrays each call, as a real env returns (and check_env requires)
        if isinstance(self._obs, dict):
            return {k: v.copy() for k, v in self._obs.items()}
        return self._obs.copy()


def _single_rate(make, steps):
    env = make()
    env.reset(seed=0)
    a = env.action_space.sample()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _async_rate(make, n, steps):
    venv = gym.vector.AsyncVectorEnv([make] * n, shared_memory=True, copy=False)
    try:
        venv.reset(seed=0)
        a = np.zeros((n, 2), np.float32)
        for _ in range(20):
            venv.step(a)
        k = max(1, steps // n)
        t0 = time.perf_counter()
        for _ in range(k):
            venv.step(a)
        return n * k / (time.perf_counter() - t0)
    finally:
        venv.close()


def protocol_cost_us(steps=2000, repeats=3, n=2) -> float:
    """The wall time (us) of one step of ``n`` async :class:`BusyEnv` s that do no work (an
    8-float observation, an empty info): what gymnasium's async protocol costs per vector step
    by itself (best of ``repeats``)."""
    make = functools.partial(BusyEnv, 0.0)
    return 1e6 * n / max(_async_rate(make, n, steps) for _ in range(repeats))


def measure(step_s: float, obs_space=None, obs=None, info=None, steps=2000, repeats=3, cost_us=None) -> dict:
    """Best-of-``repeats`` steps/s of :class:`BusyEnv` alone and in gymnasium's async vector env
    with 1 and 2 envs (shared memory, ``copy=False``), for the protocol alone and, when
    ``obs_space``/``obs``/``info`` are given, with that observation and info; with the
    protocol's fixed cost (``cost_us``: measured here by :func:`protocol_cost_us` unless given)."""
    cases = {"protocol": functools.partial(BusyEnv, step_s)}
    if obs_space is not None:
        cases["with_env_io"] = functools.partial(BusyEnv, step_s, obs_space, obs, info)
    cost = protocol_cost_us(steps, repeats) if cost_us is None else float(cost_us)
    out = {"step_us": 1e6 * step_s, "steps": steps, "repeats": repeats, "protocol_cost_us": cost,
           "step_needed_for_1_6x_us": 4.0 * cost}  # 2 T / (T + C) >= 1.6  <=>  T >= 4 C
    for name, make in cases.items():
        single = max(_single_rate(make, steps) for _ in range(repeats))
        a1 = max(_async_rate(make, 1, steps) for _ in range(repeats))
        a2 = max(_async_rate(make, 2, steps) for _ in range(repeats))
        out[name] = dict(single_steps_per_s=single, async_1_over_single=a1 / single,
                         async_2_over_single=a2 / single)
    return out


def main(argv=None) -> int:
    """``python -m experiments.bench.vector_ceiling [--step-us 100 400 1000 ...]``: the protocol's
    ceiling (2 async envs over one bare env) for stand-in envs of those step times."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--step-us", type=float, nargs="+", default=[100.0, 200.0, 400.0, 1000.0, 3000.0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    cost = protocol_cost_us(args.steps, args.repeats)
    print(f"protocol cost: {cost:.0f} us a step of 2 async envs that do nothing; 2 envs >= 1.6x one "
          f"needs an env step >= {4 * cost:.0f} us", flush=True)
    for us in args.step_us:
        r = measure(us * 1e-6, steps=args.steps, repeats=args.repeats, cost_us=cost)["protocol"]
        print(f"step {us:6.0f} us: async 1 env {r['async_1_over_single']:.2f}x, 2 envs "
              f"{r['async_2_over_single']:.2f}x one bare env ({r['single_steps_per_s']:.0f} steps/s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
