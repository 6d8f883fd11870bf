"""The committed policies' actions on a fixed batch of observations, computed with the loader of
commit a5c0392 (stable-baselines3's ``PPO.load`` of ``policy.zip`` and ``pickle.load`` of
``vecnormalize.pkl``, the statistics applied by ``VecNormalize.normalize_obs``), before the
policies were converted to the data-only format (agents/policy_files.py).

Run from a checkout that still holds the pickled files (commit a5c0392):

    python docs/results/policy_format/expected_actions.py agents/policies tests/agents/data/policy_actions.npz

For every policy directory (one holding policy.zip and vecnormalize.pkl) it stores 32
observations (key k: mean_k + 2 sqrt(var_k) z, and 4 of them at 15 sigma to exercise the
clipping; z standard normal from SeedSequence(2026, spawn_key=(i,)) for the i-th directory in
sorted order) and the deterministic actions, under ``<dir>|obs|<key>`` and ``<dir>|actions``.
tests/agents/test_policy_files.py checks the converted policies against them.
"""

import os
import pickle
import sys

import numpy as np
from stable_baselines3 import PPO

N, N_FAR = 32, 4


def old_actions(directory, obs):
    model = PPO.load(os.path.join(directory, "policy.zip"), device="cpu")
    with open(os.path.join(directory, "vecnormalize.pkl"), "rb") as f:
        vn = pickle.load(f)
    vn.training = False
    out = []
    for i in range(N):
        one = {k: v[i][None] for k, v in obs.items()}
        action, _ = model.predict(vn.normalize_obs(one), deterministic=True)
        out.append(np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0))
    return np.array(out), vn


def main(root, target):
    dirs = sorted(os.path.relpath(d, root) for d, _sub, files in os.walk(root) if "policy.zip" in files)
    data = {}
    for i, name in enumerate(dirs):
        with open(os.path.join(root, name, "vecnormalize.pkl"), "rb") as f:
            vn = pickle.load(f)
        rng = np.random.default_rng(np.random.SeedSequence(2026, spawn_key=(i,)))
        obs = {}
        for key, rms in vn.obs_rms.items():
            z = rng.standard_normal((N,) + rms.mean.shape)
            z[:N_FAR] *= 7.5
            obs[key] = rms.mean + 2.0 * np.sqrt(rms.var) * z
        actions, _ = old_actions(os.path.join(root, name), obs)
        data[f"{name}|actions"] = actions
        data.update({f"{name}|obs|{k}": v for k, v in obs.items()})
        print(name, actions[:2].round(4).tolist())
    np.savez_compressed(target, **data)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
