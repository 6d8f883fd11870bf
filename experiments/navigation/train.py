"""Train stable-baselines3 PPO on ``LMKF/CarSlamNav-v0`` and evaluate it against the waypoint follower.

The policy sees only the SLAM estimate (:class:`envs.SlamObservation`'s Dict: estimated pose and
covariance, the current waypoint in the estimated vehicle frame, the nearest mapped landmarks,
measured speed and steering) and is rewarded by the *true* progress along the route
(:class:`envs.car_nav.CarNavEnv`). Actions are rescaled to [-1, 1] (``RescaleAction``) and the
observations normalised on line (``VecNormalize``, observations only).

Needs the ``rl`` extra (stable-baselines3 and a CPU torch)::

    python -m experiments.navigation.train --timesteps 30000 --route-length 60 --out out/ppo

writes ``ppo_carslamnav.zip`` (the policy), ``vecnormalize.pkl`` (the observation statistics),
``learning_curve.csv`` and ``learning_curve.png`` (mean episode return of the last 10 training
episodes against timesteps), and prints PPO next to the waypoint follower on the same evaluation
seeds (success rate, mean return, mean route progress).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np


def make_env(estimator="lmkf", scenario="open_loop", route_length_m=60.0, time_limit_s=None,
             speed_limit_mps=3.0, noise=None):
    """CarSlamNav on a short route with actions rescaled to [-1, 1].

    ``time_limit_s`` defaults to the time to drive the route at 1 m/s plus 20 s. The action box
    is [-speed_limit, speed_limit] x [-G_max, G_max] before rescaling.
    """
    import gymnasium as gym

    from envs.car_nav import CarSlamNavEnv

    if time_limit_s is None:
        time_limit_s = float(route_length_m) / 1.0 + 20.0
    env = CarSlamNavEnv(estimator, scenario, noise, route_length_m=route_length_m, time_limit_s=time_limit_s,
                        max_speed_mps=speed_limit_mps)
    return gym.wrappers.RescaleAction(env, -1.0, 1.0)


def _episode(env, act, seed):
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, term, trunc, info = env.step(act(obs))
        total += reward
        steps += 1
        if term or trunc:
            return dict(ret=total, steps=steps, success=bool(info["goal_reached"]),
                        collision=bool(info["collision"]), progress_m=float(info["progress_m"]))


def evaluate(model, vecnorm, env_kwargs, seeds, speed_mps=2.0) -> dict:
    """PPO (deterministic) and the waypoint follower on the estimate, on the same noise seeds."""
    from agents.estimate_follower import EstimateFollower

    rows = {}
    env = make_env(**env_kwargs)
    base = env.unwrapped
    low, high = env.unwrapped.action_space.low, env.unwrapped.action_space.high

    def ppo_act(obs):
        o = vecnorm.normalize_obs({k: v[None] for k, v in obs.items()}) if vecnorm is not None else obs
        a, _ = model.predict(o, deterministic=True)
        return np.asarray(a).reshape(-1)

    follower = None

    def follower_act(obs):
        a = follower.act(obs, base.dt)
        return 2.0 * (a - low) / (high - low) - 1.0  # into the rescaled [-1, 1] box

    for name, act in (("ppo", ppo_act), ("waypoint_follower", follower_act)):
        eps = []
        for s in seeds:
            follower = EstimateFollower(base.route.waypoints, speed_mps)
            eps.append(_episode(env, act, s))
        rows[name] = dict(success_rate=float(np.mean([e["success"] for e in eps])),
                          mean_return=float(np.mean([e["ret"] for e in eps])),
                          mean_progress_m=float(np.mean([e["progress_m"] for e in eps])),
                          collisions=int(sum(e["collision"] for e in eps)),
                          mean_steps=float(np.mean([e["steps"] for e in eps])))
    env.close()
    return rows


def train(total_timesteps=30_000, *, estimator="lmkf", scenario="open_loop", route_length_m=60.0,
          seed=0, n_steps=512, batch_size=64, learning_rate=3e-4, eval_episodes=5, out=None,
          progress_bar=False, verbose=0) -> dict:
    """Train PPO, evaluate it against the follower; returns the learning curve and the evaluation."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env_kwargs = dict(estimator=estimator, scenario=scenario, route_length_m=route_length_m)

    def factory():
        env = Monitor(make_env(**env_kwargs))
        env.reset(seed=seed)
        return env

    venv = VecNormalize(DummyVecEnv([factory]), norm_obs=True, norm_reward=False)
    venv.seed(seed)
    curve = []

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            buf = self.model.ep_info_buffer
            if buf:
                recent = list(buf)[-10:]
                curve.append((int(self.num_timesteps), float(np.mean([e["r"] for e in recent])),
                              float(np.mean([e["l"] for e in recent])), len(buf)))

    model = PPO("MultiInputPolicy", venv, n_steps=n_steps, batch_size=batch_size, learning_rate=learning_rate,
                seed=seed, verbose=verbose, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(total_timesteps), callback=Curve(), progress_bar=progress_bar)
    train_s = time.perf_counter() - t0
    venv.training = False
    seeds = [10_000 + i for i in range(int(eval_episodes))]
    evaluation = evaluate(model, venv, env_kwargs, seeds)
    result = dict(timesteps=int(model.num_timesteps), train_seconds=train_s, curve=curve, evaluation=evaluation,
                  config=dict(env_kwargs, seed=seed, n_steps=n_steps, batch_size=batch_size,
                              learning_rate=learning_rate, eval_seeds=seeds))
    if out:
        os.makedirs(out, exist_ok=True)
        model.save(os.path.join(out, "ppo_carslamnav.zip"))
        venv.save(os.path.join(out, "vecnormalize.pkl"))
        with open(os.path.join(out, "learning_curve.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["timesteps", "mean_return_last10", "mean_length_last10", "episodes"])
            w.writerows(curve)
        _plot_curve(curve, evaluation, os.path.join(out, "learning_curve.png"))
        with open(os.path.join(out, "result.json"), "w") as f:
            json.dump(result, f, indent=1)
    venv.close()
    return result


def _plot_curve(curve, evaluation, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    if curve:
        c = np.asarray(curve)
        ax.plot(c[:, 0], c[:, 1], label="PPO (mean return, last 10 episodes)")
    ax.axhline(evaluation["waypoint_follower"]["mean_return"], color="k", ls="--",
               label="waypoint follower on the estimate")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("episode return")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    from lmkf.registry import ESTIMATORS

    p = argparse.ArgumentParser(prog="python -m experiments.navigation.train", description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=30_000)
    p.add_argument("--estimator", choices=ESTIMATORS, default="lmkf")
    p.add_argument("--scenario", choices=("open_loop", "closed_loop"), default="open_loop")
    p.add_argument("--route-length", type=float, default=60.0, help="metres of the route to drive")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-steps", type=int, default=512, help="PPO rollout length")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--out", default=os.path.join("out", "ppo"))
    p.add_argument("--progress", action="store_true", help="SB3 progress bar")
    args = p.parse_args(argv)
    if args.timesteps < 1 or args.route_length <= 0 or args.n_steps < 2 or args.batch_size < 2:
        p.error("--timesteps >= 1, --route-length > 0, --n-steps >= 2 and --batch-size >= 2 are required")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        p.exit(2, "train_ppo needs the rl extra: pip install -e '.[rl]'\n")
    res = train(args.timesteps, estimator=args.estimator, scenario=args.scenario, route_length_m=args.route_length,
                seed=args.seed, n_steps=args.n_steps, batch_size=args.batch_size,
                eval_episodes=args.eval_episodes, out=args.out, progress_bar=args.progress)
    print(f"PPO on CarSlamNav ({args.estimator}, {args.scenario} first {args.route_length:g} m): "
          f"{res['timesteps']} steps in {res['train_seconds']:.0f} s")
    print(f"{'agent':<20}{'success':>9}{'return':>9}{'progress m':>12}{'crashes':>9}")
    for name, r in res["evaluation"].items():
        print(f"{name:<20}{r['success_rate'] * 100:>8.0f}%{r['mean_return']:>9.1f}{r['mean_progress_m']:>12.1f}"
              f"{r['collisions']:>9d}")
    print(f"written: {args.out}/ (ppo_carslamnav.zip, vecnormalize.pkl, learning_curve.csv/.png, result.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
