"""A trained stable-baselines3 PPO navigation policy as an agent: ``act(obs) -> action``.

A policy directory (what ``lmkf-gym train`` writes, and ``agents/policies/<estimator>_seed<S>/``)
holds ``policy.zip`` (the SB3 PPO model) and ``vecnormalize.pkl`` (the running mean and variance
of the observations it was trained on). The agent normalises each observation key as training did,

    o_norm = clip((o - mean) / sqrt(var + eps), -clip_obs, clip_obs),

and returns the deterministic action (the mean of the Gaussian policy, clipped to [-1, 1]).
Needs the ``rl`` extra (stable-baselines3 and torch).
"""

from __future__ import annotations

import json
import os
import pickle

import numpy as np


class PPOPolicy:
    """A PPO policy and its observation statistics.

    Parameters
    ----------
    model : a ``stable_baselines3.PPO``.
    vecnormalize : the pickled ``VecNormalize`` of its training (its ``obs_rms``, ``clip_obs``,
        ``epsilon``), or None for a policy trained on raw observations.
    config : the run's ``config.json`` (estimator, difficulty, ...), for reference.
    """

    def __init__(self, model, vecnormalize=None, config: dict | None = None):
        self.model = model
        self.vecnormalize = vecnormalize
        self.config = dict(config or {})

    @staticmethod
    def files(path: str) -> tuple[str, str, str]:
        """(model, statistics, config) paths of a policy directory or of a training checkpoint
        ``<run>/checkpoints/ckpt_<t>.zip`` (its statistics ``ckpt_<t>_vecnormalize.pkl``)."""
        if path.endswith(".zip"):
            run = os.path.dirname(os.path.dirname(os.path.abspath(path)))
            return path, path[:-4] + "_vecnormalize.pkl", os.path.join(run, "config.json")
        return (os.path.join(path, "policy.zip"), os.path.join(path, "vecnormalize.pkl"),
                os.path.join(path, "config.json"))

    @classmethod
    def load(cls, directory: str) -> "PPOPolicy":
        """Load ``directory/policy.zip`` and ``directory/vecnormalize.pkl`` (or a checkpoint's
        ``ckpt_<t>.zip`` and its ``ckpt_<t>_vecnormalize.pkl``)."""
        from stable_baselines3 import PPO

        path, vn_path, cfg_path = cls.files(directory)
        if not os.path.exists(path):
            raise ValueError(f"policy {directory!r}: no {os.path.basename(path)} (train one with `lmkf-gym train`)")
        model = PPO.load(path, device="cpu")
        vn = None
        if os.path.exists(vn_path):
            with open(vn_path, "rb") as f:
                vn = pickle.load(f)  # VecNormalize.load without attaching a vector env
            vn.training = False
        config = json.load(open(cfg_path)) if os.path.exists(cfg_path) else {}
        return cls(model, vn, config)

    def normalise(self, obs: dict) -> dict:
        if self.vecnormalize is None:
            return obs
        return self.vecnormalize.normalize_obs({k: np.asarray(v)[None] for k, v in obs.items()})

    def act(self, obs: dict) -> np.ndarray:
        """The deterministic action in [-1, 1]^2 for one observation (a dict of 1-D arrays)."""
        action, _ = self.model.predict(self.normalise(obs), deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)

    def __call__(self, obs: dict) -> np.ndarray:
        return self.act(obs)
