"""``lmkf-gym imitate``: a PPO policy initialised by imitating the waypoint follower (behaviour cloning).

On level 1 (trees 1.5-2.5 m from the route) PPO started from a level-0 policy keeps the level-0
habit of cutting corners by 2-4 m and crashes in every episode, or learns to stand still
(``docs/results/policy_results.md``). This command gives PPO a start that already drives the
forest: the follower (:func:`experiments.navigation.evaluate.follower_agent`, Bailey's controller
on the same estimate) drives ``--episodes`` training worlds, and a policy with PPO's own
architecture is fitted to its actions, so that ``lmkf-gym train --init-policy DIR`` fine-tunes it
with PPO's objective (the usual BC-then-RL recipe, e.g. Rajeswaran et al. 2018, "Learning
complex dexterous manipulation with deep RL and demonstrations").

* **Data.** Episode i is ``reset(seed=seed + i)`` of the ``train`` split. The executed action is the
  follower's plus Gaussian noise of ``--noise`` (in the [-1, 1] box), the recorded label the
  follower's clean action (DART, Laskey et al. 2017: the data then hold the states just off the
  follower's path and the way back, which plain cloning never sees).
* **Observation statistics.** The mean and variance of every observation key over the data, stored
  as the ``VecNormalize`` statistics PPO continues with (in ``arrays.npz``).
* **Actor.** The Gaussian's mean is fitted to the labels by least squares (Adam, ``--epochs``
  passes, batches of 256); its log standard deviation is set to ``--log-std``.
* **Critic.** The value network is fitted to the discounted returns-to-go (gamma 0.99, the env's
  reward, with the same ``--cross-track-weight`` the fine-tuning will use) of the follower's
  episodes, so that PPO's first advantages are not those of a random critic.

``--landmarks oracle|lidar`` and ``--world-kwargs JSON`` choose the env as for ``train`` and
``evaluate`` (:mod:`experiments.navigation.env_options`), so a policy for lidar landmarks or
cluttered worlds starts from demonstrations made there.

Writes the policy as data only into ``DIR`` (:mod:`agents.policy_files`: ``policy.json``,
``weights.pt``, ``optimizer.pt``, ``arrays.npz``), ``config.json`` (the arguments, the fit's final
losses) and ``done.json``; a directory with ``done.json`` is not rebuilt.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from lmkf_gym.experiments.cli.args import RL_INSTALL_HINT, nonnegative_float, output_dir, positive_float, positive_int
from lmkf_gym.experiments.navigation.env_options import add_env_arguments, env_kwargs_from_args
from lmkf_gym.experiments.navigation.evaluate import follower_agent
from lmkf_gym.experiments.navigation.train import PPO_DEFAULTS


def collect(estimator="lmkf", difficulty=1, episodes=40, seed=0, noise=0.1, follower_speed=2.0,
            env_kwargs=None, gamma=0.99, verbose=True):
    """Observations (dict of arrays), clean follower actions, returns-to-go, and episode rows."""
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.policy_nav import OBS_KEYS, PolicyNavEnv

    env = PolicyNavEnv(estimator, difficulty, "train", **(env_kwargs or {}))
    act = follower_agent(env, follower_speed)
    rng = np.random.default_rng(seed)
    obs_rows = {k: [] for k in OBS_KEYS}
    actions, returns, episodes_out = [], [], []
    t0 = time.perf_counter()
    for i in range(int(episodes)):
        obs, info = env.reset(seed=seed + i)
        act.follower.reset()
        rewards = []
        while True:
            a = act(obs)
            for k in OBS_KEYS:
                obs_rows[k].append(obs[k])
            actions.append(a)
            executed = np.clip(a + noise * rng.standard_normal(2), -1.0, 1.0)
            obs, r, term, trunc, info = env.step(executed)
            rewards.append(r)
            if term or trunc:
                break
        returns.append(returns_to_go(rewards, gamma))  # no bootstrap: the follower's episodes end (goal, tree)
        episodes_out.append(dict(world_seed=int(info["world_seed"]), success=bool(info["goal_reached"]),
                                 collision=bool(info["collision"]), steps=len(rewards)))
        if verbose:
            print(f"[imitate] episode {i + 1}/{episodes}: {'goal' if info['goal_reached'] else 'no goal'}, "
                  f"{len(rewards)} steps ({time.perf_counter() - t0:.0f} s)", flush=True)
    env.close()
    return ({k: np.asarray(v, dtype=np.float64) for k, v in obs_rows.items()}, np.asarray(actions),
            np.concatenate(returns), episodes_out)


def returns_to_go(rewards, gamma: float) -> np.ndarray:
    """The discounted returns-to-go of one episode, G_k = r_k + gamma G_{k+1}, G_T = 0 (no
    bootstrap at the end): the critic's targets when cloning."""
    g, rtg = 0.0, np.empty(len(rewards))
    for k in range(len(rewards) - 1, -1, -1):
        g = rewards[k] + gamma * g
        rtg[k] = g
    return rtg


def set_obs_statistics(venv, obs: dict) -> None:
    """``venv``'s (a ``VecNormalize``) observation statistics set to the mean and variance of the
    demonstrations ``obs`` (a dict of (n, ...) arrays), which PPO then continues to update."""
    for k, x in obs.items():
        venv.obs_rms[k].mean = x.mean(axis=0)
        venv.obs_rms[k].var = x.var(axis=0)
        venv.obs_rms[k].count = float(len(x))


def clone(policy, norm_obs: dict, actions, returns, *, epochs=30, lr=1e-3, seed=0, log_std=-1.6, verbose=True) -> dict:
    """Fit a PPO policy to demonstrations (module docstring): the Gaussian's mean to ``actions`` (in
    the policy's [-1, 1] box) and the value network to the discounted ``returns`` (learned as
    returns / scale, scale = mean |return|, mapped back), Adam over ``epochs`` shuffled passes of
    batches of 256 on the normalised observations ``norm_obs``; then log std = ``log_std``.
    Returns the last pass's losses."""
    # optional extra: torch (lmkf-gym[rl])
    import torch

    x = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in norm_obs.items()}
    y = torch.as_tensor(actions, dtype=torch.float32)
    ret = torch.as_tensor(returns, dtype=torch.float32)[:, None]
    scale = float(ret.abs().mean().clamp(min=1.0))  # the critic learns returns / scale, mapped back below
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    n = len(y)
    gen = torch.Generator().manual_seed(seed)
    for epoch in range(int(epochs)):
        perm = torch.randperm(n, generator=gen)
        la = lv = 0.0
        for s in range(0, n, 256):
            idx = perm[s:s + 256]
            batch = {k: v[idx] for k, v in x.items()}
            features = policy.extract_features(batch)
            latent_pi, latent_vf = policy.mlp_extractor(features)
            mean = policy.action_net(latent_pi)
            value = policy.value_net(latent_vf)
            loss_a = torch.mean((mean - y[idx]) ** 2)
            loss_v = torch.mean((value / scale - ret[idx] / scale) ** 2)
            opt.zero_grad()
            (loss_a + loss_v).backward()
            opt.step()
            la += loss_a.item() * len(idx)
            lv += loss_v.item() * len(idx)
        if verbose and (epoch % 5 == 4 or epoch == epochs - 1):
            print(f"[imitate] epoch {epoch + 1}/{epochs}: action MSE {la / n:.4f}, value MSE (scaled) {lv / n:.4f}",
                  flush=True)
    with torch.no_grad():
        policy.log_std.fill_(float(log_std))
    return dict(action_mse=la / n, value_mse_scaled=lv / n, return_scale=scale)


def fit(obs, actions, returns, estimator, difficulty, *, epochs=30, log_std=-1.6, seed=0, env_kwargs=None,
        lr=1e-3, verbose=True):
    """A PPO model (the train recipe's architecture) and its VecNormalize fitted to the data."""
    # optional extras: stable_baselines3, torch (lmkf-gym[rl])
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    torch.set_num_threads(1)
    set_random_seed(seed)
    venv = VecNormalize(DummyVecEnv([lambda: PolicyNavEnv(estimator, difficulty, "train", **(env_kwargs or {}))]),
                        norm_obs=True, norm_reward=False, clip_obs=10.0)
    set_obs_statistics(venv, obs)
    arch = list(PPO_DEFAULTS["net_arch"])
    hp = {k: v for k, v in PPO_DEFAULTS.items() if k not in ("net_arch", "learning_rate_final", "n_steps")}
    model = PPO("MultiInputPolicy", venv, seed=seed, device="cpu", verbose=0, n_steps=1024,
                policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch)), **hp)
    losses = clone(model.policy, venv.normalize_obs(obs), actions, returns, epochs=epochs, lr=lr, seed=seed,
                   log_std=log_std, verbose=verbose)
    return model, venv, losses


def imitate(out, estimator="lmkf", difficulty=1, *, episodes=40, seed=0, noise=0.1, epochs=30, log_std=-1.6,
            cross_track_weight=0.0, follower_speed=2.0, env_kwargs=None, verbose=True) -> dict:
    from lmkf_gym.agents import policy_files  # after parsing: lmkf_gym.agents imports the envs (mujoco)
    done_path = os.path.join(out, "done.json")
    if os.path.exists(done_path):
        with open(done_path) as f:
            return json.load(f)
    if int(episodes) < 1 or int(epochs) < 1:
        raise ValueError(f"episodes and epochs must be >= 1, got {episodes}, {epochs}")
    env_kwargs = dict(env_kwargs or {})   # landmark_source, world_kwargs (env_options)
    if cross_track_weight:
        env_kwargs["cross_track_weight"] = float(cross_track_weight)
    env_kwargs = env_kwargs or None
    t0 = time.perf_counter()
    obs, actions, returns, eps = collect(estimator, difficulty, episodes, seed, noise, follower_speed, env_kwargs,
                                         verbose=verbose)
    model, venv, losses = fit(obs, actions, returns, estimator, difficulty, epochs=epochs, log_std=log_std,
                              seed=seed, env_kwargs=env_kwargs, verbose=verbose)
    os.makedirs(out, exist_ok=True)
    policy_files.save(out, model, venv)
    venv.close()
    config = dict(estimator=estimator, difficulty=difficulty, teacher="follower", follower_speed=follower_speed,
                  episodes=int(episodes), seed=int(seed), noise=float(noise), epochs=int(epochs),
                  log_std=float(log_std), env_kwargs=env_kwargs, samples=int(len(actions)),
                  teacher_success_rate=float(np.mean([e["success"] for e in eps])), **losses)
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(config, f, indent=1)
    done = dict(samples=int(len(actions)), seconds=round(time.perf_counter() - t0, 1))
    with open(done_path, "w") as f:
        json.dump(done, f, indent=1)
    if verbose:
        print(f"[imitate] written {out}: {len(actions)} samples, action MSE {losses['action_mse']:.4f}", flush=True)
    return done


def add_parser(sub) -> None:
    p = sub.add_parser("imitate", help="a PPO-shaped policy fitted to the waypoint follower (behaviour cloning), "
                                       "to start `train --init-policy` from (needs the rl extra)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--estimator", default="lmkf")
    p.add_argument("--difficulty", type=int, choices=(0, 1, 2), default=1)
    p.add_argument("--episodes", type=positive_int, default=40, help="follower episodes on training worlds")
    p.add_argument("--seed", type=int, default=0, help="episode i is reset(seed=seed + i) of the train split")
    p.add_argument("--noise", type=nonnegative_float, default=0.1, help="std of the executed action's noise (DART)")
    p.add_argument("--epochs", type=positive_int, default=30)
    p.add_argument("--log-std", type=float, default=-1.6, help="the policy's action log std after the fit")
    p.add_argument("--follower-speed", type=positive_float, default=2.0,
                   help="the teacher's commanded speed, m/s (at most the level's speed limit)")
    p.add_argument("--cross-track-weight", type=nonnegative_float, default=0.0,
                   help="the reward the critic is fitted on (use the fine-tuning's)")
    add_env_arguments(p)
    p.add_argument("--out", type=output_dir, required=True)
    p.set_defaults(func=run)


def run(args) -> int:
    env_kwargs = env_kwargs_from_args(args)   # a bad --world-kwargs: ValueError, reported by the CLI
    try:
        # optional extra: stable_baselines3 (lmkf-gym[rl])
        import stable_baselines3  # noqa: F401
    except ImportError:
        print(f"lmkf-gym imitate needs the rl extra: {RL_INSTALL_HINT}", file=sys.stderr)
        return 2
    imitate(args.out, args.estimator, args.difficulty, episodes=args.episodes, seed=args.seed, noise=args.noise,
            epochs=args.epochs, log_std=args.log_std, cross_track_weight=args.cross_track_weight,
            follower_speed=args.follower_speed, env_kwargs=env_kwargs)
    return 0
