"""A short PPO run on LMKF/CarExplore-v0 (lmkf, level 0): checks that the env trains end to end
with stable-baselines3 (MultiInputPolicy on the flat Dict, RescaleAction to [-1, 1]), then
evaluates the policy on 5 held-out test worlds. Not a trained explorer: see active_slam.md.

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/ppo_smoke.py [steps]
"""

import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from lmkf_gym.envs.explore import CarExploreEnv

torch.set_num_threads(1)
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 8192
env = gym.wrappers.RescaleAction(CarExploreEnv("lmkf", time_limit_s=60.0), -1.0, 1.0)
model = PPO("MultiInputPolicy", env, n_steps=1024, batch_size=256, seed=0, verbose=0)
t0 = time.process_time()
model.learn(steps)
print(f"trained {steps} steps in {time.process_time() - t0:.0f} CPU-s")
test = gym.wrappers.RescaleAction(CarExploreEnv("lmkf", world_split="test", time_limit_s=60.0), -1.0, 1.0)
mapped = []
for seed in range(5):
    obs, info = test.reset(seed=seed)
    done = False
    while not done:
        obs, r, term, trunc, info = test.step(model.predict(obs, deterministic=True)[0])
        done = term or trunc
    mapped.append((info["trees_mapped"], info["trees_total"], info["collisions"]))
print("test worlds 0-4 (trees mapped, trees, collisions):", mapped, "mean mapped", np.mean([m[0] for m in mapped]))
