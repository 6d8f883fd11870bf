"""A random agent: uniform actions from the action space, seeded.

The baseline any learned policy must beat; also the agent of the ecosystem tests (it exercises
every part of the action box, including its limits).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class RandomAgent:
    """Draw actions uniformly from a :class:`gymnasium.spaces.Box`, from its own seeded generator.

    Parameters
    ----------
    action_space : the env's action space (a bounded ``Box``).
    seed : seed of the agent's generator (independent of the env's), or None.

    The observation passed to :meth:`act` is ignored. The same seed gives the same actions.
    """

    def __init__(self, action_space: gym.spaces.Box, seed: int | None = None):
        if not isinstance(action_space, gym.spaces.Box):
            raise ValueError(f"RandomAgent needs a Box action space, got {type(action_space).__name__}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError("RandomAgent needs a bounded action space (finite low and high)")
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the generator (a new seed, or a fresh unseeded one when None)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, observation=None, dt: float | None = None) -> np.ndarray:
        """One action, uniform in [low, high], with the space's dtype."""
        low, high = self.action_space.low, self.action_space.high
        return self.rng.uniform(low, high).astype(self.action_space.dtype)

    def __call__(self, observation=None, dt: float | None = None) -> np.ndarray:
        return self.act(observation, dt)
