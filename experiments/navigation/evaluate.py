"""``lmkf-gym evaluate``: a navigation policy (or the waypoint follower) on held-out worlds.

Episode i (i = 0 .. episodes-1) is ``reset(seed=seed0 + i)`` of
:class:`envs.policy_nav.PolicyNavEnv` with the chosen split and difficulty: the seed
draws the world (from the split's seed range, :mod:`envs.worlds`) and then the sensor noise. The
same arguments therefore give every policy and every estimator the same worlds and the same noise
(paired comparisons); ``world_seed`` is in the episode rows.

``--policy DIR`` is a policy directory (``lmkf-gym train``'s run, one of its checkpoints
``checkpoints/ckpt_<t>``, or ``agents/policies/<name>``), stored as data only
(:mod:`agents.policy_files`); stable-baselines3's pickled ``policy.zip`` / ``ckpt_<t>.zip`` load only
with ``--trust-pickle``, since unpickling runs whatever code the file holds;
``--policy follower`` is Bailey's waypoint follower (:class:`agents.EstimateFollower`) driving on
the same estimate at ``--follower-speed``. The policy may be evaluated under an estimator other
than the one it was trained on (``--estimator``).

Printed (``--json``): success_rate, collision_rate, mean_time_to_goal_s (over the episodes that
reached the goal), mean_cross_track_m (true distance to the route, averaged over the steps of an
episode, then over episodes), episodes, and ``ci95`` (95 % bootstrap intervals over episodes).
``--episodes-csv FILE`` writes one row per episode.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import os
import sys

import numpy as np

from lmkf_gym.experiments.cli.args import RL_INSTALL_HINT, output_dir, output_file, positive_int
from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.env_options import add_env_arguments, env_kwargs_from_args
from lmkf_gym.experiments.navigation.explore_eval import EXPLORE_FIELDS, evaluate_explore, summarise_explore
from lmkf_gym.experiments.navigation.stats import paired, summarise

EPISODE_FIELDS = ("episode", "world_seed", "success", "collision", "timeout", "estimator_failed", "time_s",
                  "mean_cross_track_m", "max_cross_track_m", "return", "steps", "route_length_m",
                  "mean_position_error_m")


def follower_agent(env, speed_mps: float = 2.0):
    """Bailey's follower (:class:`agents.EstimateFollower`) on the env's own ``waypoint``
    observation (on the estimate, or the truth), its action mapped into the policy box [-1, 1]^2."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.estimate_follower import EstimateFollower

    follower = EstimateFollower(min(speed_mps, env.v_max))

    def act(_obs):
        a = follower.act(env.inner_obs, env.dt)
        return np.array([2.0 * a[0] / env.v_max - 1.0, a[1] / env.g_max])

    act.follower = follower  # run_episode resets it at every episode
    return act


def run_episode(env, act, seed: int, episode: int = 0) -> dict:
    obs, info = env.reset(seed=seed)
    if hasattr(act, "follower"):
        act.follower.reset()
    total, steps, xt, pe = 0.0, 0, [], []
    while True:
        obs, reward, term, trunc, info = env.step(act(obs))
        total += reward
        steps += 1
        xt.append(float(info["cross_track_m"]))
        if "position_error_m" in info:
            pe.append(float(info["position_error_m"]))
        if term or trunc:
            break
    success = bool(info["goal_reached"])
    collision = bool(info["collision"])
    return dict(episode=episode, world_seed=int(info["world_seed"]), success=success, collision=collision,
                timeout=not (success or collision), estimator_failed=bool(info.get("estimator_failed", False)),
                time_s=float(info["time_s"]), mean_cross_track_m=float(np.mean(xt)), max_cross_track_m=float(np.max(xt)),
                **{"return": float(total)}, steps=steps, route_length_m=float(info["route_length_m"]),
                mean_position_error_m=float(np.mean(pe)) if pe else 0.0)


def _episodes_chunk(args):
    policy, estimator, difficulty, split, seeds, follower_speed, video, env_kwargs, trust_pickle = args  # video: (dir, speedup)
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    if policy != "follower":  # the follower needs no torch (the core install has none)
        # optional extra: torch (lmkf-gym[rl])
        import torch

        torch.set_num_threads(1)
    env = PolicyNavEnv(estimator, difficulty, split, render_mode="rgb_array" if video else None, **env_kwargs)
    if policy == "follower":
        act = follower_agent(env, follower_speed)
    else:
        # deferred: loads gymnasium, mujoco, kept out of the command's parser
        from lmkf_gym.agents.ppo_policy import PPOPolicy

        act = PPOPolicy.load(policy, trust_pickle=trust_pickle).act
    rows = []
    rec = None
    if video:
        from lmkf_gym.experiments.navigation.video import TimeLapseVideo  # deferred: parser module (gymnasium)

        rec = TimeLapseVideo(env, video[0], speedup=video[1], episode_trigger=lambda _i: True,
                             name_prefix=f"{estimator}_d{difficulty}", disable_logger=True)
    for seed, ep in seeds:
        rows.append(run_episode(rec if rec is not None else env, act, seed, ep))
    if rec is not None:
        rec.close()
    env.close()
    return rows


def evaluate(policy: str, estimator: str, *, difficulty: int = 0, world_split: str = "test", episodes: int = 100,
             seed0: int = 0, workers: int = 1, follower_speed: float = 2.0, video: str | None = None,
             video_episodes: int = 3, video_speedup: int = 5, env_kwargs: dict | None = None,
             trust_pickle: bool = False) -> list[dict]:
    """Run the episodes (in ``workers`` processes) and return their rows, in episode order.
    ``env_kwargs`` go to the env (e.g. ``landmark_source="lidar"``, ``world_kwargs={...}``).
    ``video``: a directory for the first ``video_episodes`` episodes' videos, one frame every
    ``video_speedup`` control steps (:class:`~experiments.navigation.video.TimeLapseVideo`).
    ``trust_pickle`` lets a pickled SB3 policy load (it runs the file's code)."""
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    env_kwargs = dict(env_kwargs or {})
    probe = PolicyNavEnv(estimator, difficulty, world_split, **env_kwargs)  # validate the names and values
    probe.close()
    if policy != "follower":
        # deferred: loads gymnasium, mujoco, kept out of the command's parser
        from lmkf_gym.agents import policy_files

        if policy_files.check(policy, trust_pickle=trust_pickle) == "data":  # the files, before any episode runs
            policy_files.check_observation_space(policy, probe.observation_space)
    if int(episodes) < 1 or int(workers) < 1:
        raise ValueError(f"episodes and workers must be >= 1, got {episodes}, {workers}")
    jobs = [(seed0 + i, i) for i in range(int(episodes))]
    rows = []
    if video:   # RecordVideo creates the directory (made here, it warned "Overwriting existing videos")
        rows += _episodes_chunk((policy, estimator, difficulty, world_split, jobs[:video_episodes], follower_speed,
                                 (video, video_speedup), env_kwargs, trust_pickle))
        jobs = jobs[video_episodes:]
    if not jobs:
        return rows
    if workers == 1:
        rows += _episodes_chunk((policy, estimator, difficulty, world_split, jobs, follower_speed, None, env_kwargs,
                                 trust_pickle))
    else:
        chunks = [jobs[i::workers] for i in range(workers)]
        with mp.get_context("forkserver").Pool(workers) as pool:
            for part in pool.map(_episodes_chunk, [(policy, estimator, difficulty, world_split, c, follower_speed, None,
                                                    env_kwargs, trust_pickle) for c in chunks if c]):
                rows += part
    return sorted(rows, key=lambda r: r["episode"])


def write_episodes(path, rows, fields=EPISODE_FIELDS) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    try:
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)
    except OSError as exc:  # a full disk fails in write or close, whose error names no file
        raise OSError(exc.errno, exc.strerror, path) from None


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a navigation policy or the follower on held-out worlds",
                       description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=("navigation", "explore"), default="navigation",
                   help="navigation (LMKF/PolicyNav-v0) or explore (LMKF/CarExplore-v0: --policy random, "
                        "frontier or info_greedy; experiments.navigation.explore_eval)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="--task explore: the time budget (s); default the env's")
    p.add_argument("--policy", required=True,
                   help="a run / policy / checkpoint directory, or 'follower'; with --task explore: "
                        "random, frontier or info_greedy")
    p.add_argument("--trust-pickle", action="store_true",
                   help="let a policy in stable-baselines3's pickled format (policy.zip + vecnormalize.pkl) load: "
                        "unpickling runs any code its author put in it; convert it once with convert-policy instead")
    p.add_argument("--estimator", default="lmkf", help="a name of lmkf.ESTIMATORS, or 'truth'")
    p.add_argument("--world-split", choices=("train", "test", "validation"), default="test")
    p.add_argument("--difficulty", type=int, default=0)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed0", type=int, default=0, help="episode i uses reset(seed=seed0 + i)")
    p.add_argument("--workers", type=int, default=1, help="processes")
    p.add_argument("--follower-speed", type=float, default=2.0,
                   help="m/s, for --policy follower (capped at the level's speed limit)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--episodes-csv", type=output_file, default=None, help="write one row per episode here")
    p.add_argument("--video", type=output_dir, default=None, metavar="DIR",
                   help="record the first 3 episodes into this directory")
    p.add_argument("--video-speedup", type=positive_int, default=5, metavar="S",
                   help="--video: one frame every S control steps, played at 10 fps: S times faster than "
                        "the simulation and S times fewer renders (about 67 ms of CPU each; 1: every step)")
    add_env_arguments(p)
    p.add_argument("--paired-with", default=None, metavar="EPISODES_CSV",
                   help="an --episodes-csv of another agent on the same episodes: print the paired "
                        "differences (success, collisions, time to goal on the episodes both reached)")
    p.set_defaults(func=run)


def run_explore(args) -> int:
    """``--task explore`` (:mod:`experiments.navigation.explore_eval`)."""
    env_kwargs = env_kwargs_from_args(args)
    if args.time_limit is not None:
        env_kwargs["time_limit_s"] = args.time_limit
    rows = evaluate_explore(args.policy, args.estimator, difficulty=args.difficulty, world_split=args.world_split,
                            episodes=args.episodes, seed0=args.seed0, workers=args.workers, env_kwargs=env_kwargs)
    if args.episodes_csv:
        write_episodes(args.episodes_csv, rows, EXPLORE_FIELDS)
    s = summarise_explore(rows)
    if args.json:
        print(json.dumps(jsonable(s), allow_nan=False))
        return 0
    print(f"{args.policy} exploring on {args.estimator}, level {args.difficulty}, {args.world_split} worlds, "
          f"{s['episodes']} episodes")
    for key in ("trees_mapped", "trees_mapped_fraction", "map_rmse_m", "ate_m", "area_covered_m2", "collisions",
                "final_nees", "return"):
        lo, hi = s["ci95"][f"mean_{key}"]
        print(f"  mean {key:<22}{s[f'mean_{key}']:.3f}  [{lo:.3f}, {hi:.3f}]")
    return 0


def run(args) -> int:
    if args.task == "explore":
        return run_explore(args)
    if args.policy != "follower":
        try:
            # optional extra: stable_baselines3 (lmkf-gym[rl])
            import stable_baselines3  # noqa: F401
        except ImportError:
            print(f"lmkf-gym evaluate --policy DIR needs the rl extra: {RL_INSTALL_HINT}", file=sys.stderr)
            return 2

    reference = None
    if args.paired_with:
        if not os.path.exists(args.paired_with):
            print(f"--paired-with: no such file {args.paired_with!r}", file=sys.stderr)
            return 2
        with open(args.paired_with) as f:
            reference = list(csv.DictReader(f))
    env_kwargs = env_kwargs_from_args(args)
    rows = evaluate(args.policy, args.estimator, difficulty=args.difficulty, world_split=args.world_split,
                    episodes=args.episodes, seed0=args.seed0, workers=args.workers,
                    follower_speed=args.follower_speed, video=args.video,
                    video_speedup=args.video_speedup, env_kwargs=env_kwargs, trust_pickle=args.trust_pickle)
    if args.episodes_csv:
        write_episodes(args.episodes_csv, rows)
    s = summarise(rows)
    if reference is not None:
        try:
            s["paired"] = paired(rows, reference)
        except ValueError as exc:
            print(f"--paired-with: {exc}", file=sys.stderr)
            return 2
    if args.json:  # NaN (no episode reached the goal) as null: strict JSON
        print(json.dumps(jsonable(s), allow_nan=False))
        return 0
    ci = s["ci95"]
    print(f"{args.policy} on {args.estimator}, level {args.difficulty}, {args.world_split} worlds, "
          f"{s['episodes']} episodes")
    for key, unit, scale in (("success_rate", "%", 100), ("collision_rate", "%", 100),
                             ("mean_time_to_goal_s", "s", 1), ("mean_cross_track_m", "m", 1)):
        v = s[key]
        txt = "n/a" if not math.isfinite(v) else f"{v * scale:.2f} {unit}  [{ci[key][0] * scale:.2f}, {ci[key][1] * scale:.2f}]"
        print(f"  {key:<22}{txt}")
    if reference is not None:
        p = s["paired"]
        print(f"  paired with {args.paired_with} on {p['episodes']} episodes: success {100 * p['success_rate_diff']:+.0f} "
              f"points [{100 * p['success_rate_diff_ci95'][0]:+.0f}, {100 * p['success_rate_diff_ci95'][1]:+.0f}] "
              f"(only this reached {p['only_this_reached']}, only the other {p['only_reference_reached']}); "
              f"time to goal on the {p['both_reached']} both reached: {p['time_to_goal_diff_s']:+.2f} s "
              f"[{p['time_to_goal_diff_s_ci95'][0]:+.2f}, {p['time_to_goal_diff_s_ci95'][1]:+.2f}]")
    return 0
