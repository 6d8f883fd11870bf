"""One learned explorer (issue 25 sec. 2): ``experiments.navigation.explore_train.train_explorer``
for ESTIMATOR and SEED with RECIPE into runs/explore/ESTIMATOR_seedSEED[_RECIPE] (bc/ and ppo/ policy
directories, done.json), and a copy of done.json (the run's settings, losses, CPU seconds) into
docs/results/active_slam/ppo[_RECIPE]/.

Recipes: ``base`` (the module's defaults: 40 info-greedy demonstrations, clone, PPO on the env's
reward) and ``toc`` (the same, PPO's training episodes terminated at a touch of a tree).

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/ppo_explore.py ESTIMATOR SEED [PPO_STEPS [RECIPE]]
"""

import json
import os
import sys

from lmkf_gym.experiments.navigation.explore_train import train_explorer

RECIPES = {"base": {}, "toc": {"terminate_on_collision": True}}

est, seed = sys.argv[1], int(sys.argv[2])
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 150_000
recipe = sys.argv[4] if len(sys.argv) > 4 else "base"
if recipe not in RECIPES:
    raise SystemExit(f"RECIPE must be one of {list(RECIPES)}, got {recipe!r}")
suffix = "" if recipe == "base" else f"_{recipe}"
done = train_explorer(f"runs/explore/{est}_seed{seed}{suffix}", est, seed, ppo_steps=steps,
                      ppo_env_kwargs=RECIPES[recipe] or None)
os.makedirs(f"docs/results/active_slam/ppo{suffix}", exist_ok=True)
with open(f"docs/results/active_slam/ppo{suffix}/{est}_seed{seed}_train.json", "w") as f:
    json.dump(done, f, indent=1)
