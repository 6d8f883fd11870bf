"""A trained stable-baselines3 PPO navigation policy as an agent: ``act(obs) -> action``.

A policy directory (what ``lmkf-gym train``, ``imitate`` and ``select-checkpoint`` write, and
``agents/policies/<name>/``) is stored as data only (:mod:`agents.policy_files`: ``policy.json``,
``weights.pt``, ``arrays.npz``, optionally ``optimizer.pt``); nothing in it runs code when loaded.
The agent normalises each observation key as training did,

    o_norm = clip((o - mean) / sqrt(var + eps), -clip_obs, clip_obs),

and returns the deterministic action (the mean of the Gaussian policy, clipped to [-1, 1]).
stable-baselines3's pickled files (``policy.zip`` + ``vecnormalize.pkl``) load only with
``trust_pickle=True``. Needs the ``rl`` extra (stable-baselines3 and torch).
"""

from __future__ import annotations

import json
import os

import numpy as np

from lmkf_gym.agents import policy_files


class PPOPolicy:
    """A PPO policy network and its observation statistics.

    Parameters
    ----------
    policy : a stable-baselines3 policy (``MultiInputActorCriticPolicy``) in evaluation mode.
    obs_stats : {key: (mean, var, count)} of the normalised observation keys ({} for raw observations).
    clip_obs, epsilon : ``VecNormalize``'s clipping bound and variance offset.
    config : the run's ``config.json`` (estimator, difficulty, ...), for reference.
    """

    def __init__(self, policy, obs_stats: dict | None = None, clip_obs: float = 10.0, epsilon: float = 1e-8,
                 config: dict | None = None):
        self.policy = policy
        self.obs_stats = dict(obs_stats or {})
        self.clip_obs, self.epsilon = float(clip_obs), float(epsilon)
        self.config = dict(config or {})

    @staticmethod
    def config_path(path: str) -> str:
        """A policy directory's ``config.json``; for a checkpoint ``<run>/checkpoints/ckpt_<t>[.zip]``, the run's."""
        parent = os.path.dirname(os.path.abspath(path.rstrip(os.sep)))
        if os.path.basename(parent) == "checkpoints":
            return os.path.join(os.path.dirname(parent), "config.json")
        return os.path.join(path, "config.json")

    @classmethod
    def load(cls, path: str, *, trust_pickle: bool = False) -> "PPOPolicy":
        """Load a policy directory (or checkpoint directory) in the data format; stable-baselines3's
        pickled ``policy.zip`` / ``ckpt_<t>.zip`` only with ``trust_pickle`` (it runs code)."""
        cfg_path = cls.config_path(path)
        config = {}
        if os.path.isfile(cfg_path):
            with open(cfg_path) as f:
                config = json.load(f)
        if policy_files.check(path, trust_pickle=trust_pickle) == "pickle":
            model, vn = policy_files.load_pickled(path, trust_pickle=trust_pickle)
            stats = {k: (vn.obs_rms[k].mean, vn.obs_rms[k].var, vn.obs_rms[k].count) for k in vn.norm_obs_keys} \
                if vn.norm_obs else {}
            model.policy.set_training_mode(False)
            return cls(model.policy, stats, vn.clip_obs, vn.epsilon, config)
        policy, spec, arrays = policy_files.load(path)
        norm = spec.get("normalisation") or {}
        return cls(policy, policy_files.obs_statistics(spec, arrays), norm.get("clip_obs", 10.0),
                   norm.get("epsilon", 1e-8), config)

    def normalise(self, obs: dict) -> dict:
        """The observation as the network saw it in training, every key batched (leading axis 1)."""
        out = {}
        for key, value in obs.items():
            value = np.asarray(value)[None]
            if key in self.obs_stats:
                mean, var, _count = self.obs_stats[key]
                value = np.clip((value - mean) / np.sqrt(var + self.epsilon), -self.clip_obs,
                                self.clip_obs).astype(np.float32)
            out[key] = value
        return out

    def act(self, obs: dict) -> np.ndarray:
        """The deterministic action in [-1, 1]^2 for one observation (a dict of 1-D arrays)."""
        action, _ = self.policy.predict(self.normalise(obs), deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)

    def __call__(self, obs: dict) -> np.ndarray:
        return self.act(obs)
