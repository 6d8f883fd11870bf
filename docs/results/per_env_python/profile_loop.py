"""The stepping loop that profile.sh samples with py-spy: one CarSlamNavEnv (level 1, random
worlds), ``reset(seed=0)``, N random actions (uniform over the action space, one fixed
generator), driven through the three phases the batched env calls (step_begin, step_physics,
step_end); a finished episode is reset.

    PYTHONPATH=<checkout>/tests/checkout python profile_loop.py ESTIMATOR N
"""

import sys

import numpy as np

import lmkf_gym.models.gl_backend  # noqa: F401  (MUJOCO_GL before mujoco)
from lmkf_gym.envs.car_nav import CarSlamNavEnv

estimator = sys.argv[1] if len(sys.argv) > 1 else "lmkf"
n = int(sys.argv[2]) if len(sys.argv) > 2 else 15000
env = CarSlamNavEnv(estimator=estimator, scenario="random", difficulty=1)
env.reset(seed=0)
rng = np.random.default_rng(0)
for a in rng.uniform(env.action_space.low, env.action_space.high, size=(n, 2)):
    env.step_begin(a)
    ok = env.step_physics()
    out = env.step_end(ok)
    if out[2] or out[3]:
        env.reset()
