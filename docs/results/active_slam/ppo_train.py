"""PPO on LMKF/CarExplore-v0 (one estimator, one seed), then its episodes on held-out test worlds
in the rows of ``lmkf-gym evaluate --task explore`` (episode i = reset(seed=i), paired with the
baselines' CSVs).

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/ppo_train.py ESTIMATOR SEED STEPS EPISODES

Recipe (close to the navigation probe's, docs/navigation.md): MultiInputPolicy 128x128,
VecNormalize on observations and rewards, one env, n_steps 2048, batch 256, 10 epochs, lr 3e-4,
actions RescaleAction to [-1, 1], the env's default 120 s budget, level-0 train worlds.
"""

import csv
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from lmkf_gym.envs.explore import CarExploreEnv
from lmkf_gym.experiments.navigation.explore_eval import EXPLORE_FIELDS, METRICS

torch.set_num_threads(1)
est, seed, steps, episodes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
make = lambda split: gym.wrappers.RescaleAction(CarExploreEnv(est, world_split=split), -1.0, 1.0)  # noqa: E731
venv = VecNormalize(DummyVecEnv([lambda: make("train")]), norm_obs=True, norm_reward=True)
model = PPO("MultiInputPolicy", venv, n_steps=2048, batch_size=256, n_epochs=10, learning_rate=3e-4,
            policy_kwargs=dict(net_arch=[128, 128]), seed=seed, verbose=0)
t0, w0 = time.process_time(), time.time()
model.learn(steps)
print(f"{est} seed {seed}: trained {steps} steps in {time.process_time() - t0:.0f} CPU-s, "
      f"{time.time() - w0:.0f} s wall", flush=True)
venv.training = False
env = make("test")
rows = []
for ep in range(episodes):
    obs, info = env.reset(seed=ep)
    total = gain = 0.0
    n = 0
    done = False
    while not done:
        o = venv.normalize_obs({k: v[None] for k, v in obs.items()})
        obs, r, term, trunc, info = env.step(model.predict(o, deterministic=True)[0][0])
        total += r
        gain += info["reward_info"]
        n += 1
        done = term or trunc
    rows.append(dict(episode=ep, world_seed=int(info["world_seed"]), **{k: info[k] for k in METRICS},
                     **{"return": total}, info_gain=gain, steps=n, estimator_failed=bool(info["estimator_failed"])))
out = f"docs/results/active_slam/ppo{seed}_{est}.csv"
with open(out, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=EXPLORE_FIELDS)
    w.writeheader()
    w.writerows(rows)
print(out, "mean trees mapped", np.mean([r["trees_mapped"] for r in rows]),
      "collisions", np.sum([r["collisions"] for r in rows]), flush=True)
