"""Small kinematic worlds for the LMKF, replay, metrics and interface tests.

Logs come from :func:`envs.kinematic.simulate_log` (eq. 1, no physics) driven by Bailey's
waypoint follower; noise is drawn at replay time from a seed.
"""

from __future__ import annotations

import functools

import numpy as np

from lmkf_gym.agents.waypoint_follower import WaypointFollower
from lmkf_gym.envs.kinematic import simulate_log

# Counter-clockwise square: headings 0, pi/2, +-pi (west leg), -pi/2, so every loop crosses +-pi.
SQUARE = np.array([[60.0, 0.0], [60.0, 60.0], [0.0, 60.0], [0.0, 0.0]])


def square_landmarks(seed: int = 1) -> np.ndarray:
    """80 landmarks: four rows beside the square's sides and 20 scattered inside."""
    rng = np.random.default_rng(seed)
    s = np.linspace(-5.0, 65.0, 15)
    rows = [np.stack([s, np.full(15, -8.0)], 1), np.stack([s, np.full(15, 68.0)], 1),
            np.stack([np.full(15, -8.0), s], 1), np.stack([np.full(15, 68.0), s], 1),
            rng.uniform(10.0, 50.0, (20, 2))]
    return np.concatenate(rows)


@functools.lru_cache(maxsize=8)
def square_log(n_steps: int = 1200, loops: int = 1, speed: float = 2.0):
    """A noise-free log of ``loops`` laps of :data:`SQUARE` (cached; logs are immutable)."""
    return simulate_log(square_landmarks(), WaypointFollower(SQUARE, speed, loops=loops), n_steps)
