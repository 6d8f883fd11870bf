"""Procedural worlds for ``scenario="random"``: which world a reset draws, from which seeds.

Every ``reset(seed=s)`` of an env built with ``scenario="random"`` draws a world seed from the
env's ``np_random`` (so the seed fixes the world, and then the noise of the episode) and builds
:func:`models.random_worlds.random_world` of the env's difficulty from it. The two splits draw world
seeds from disjoint ranges:

=========== ============================ =====================================================
split       world seeds                  use
=========== ============================ =====================================================
``train``   [0, 2**31)                   training (the default)
``test``    [2**31, 2**32)               held-out evaluation: never a training world
=========== ============================ =====================================================

so a policy evaluated on ``world_split="test"`` never sees a world it was trained on, whatever
seeds either side uses. ``reset(options={"world_seed": w})`` builds world ``w`` itself (it must
lie in the env's split).

The MuJoCo model is compiled once, with a pool of :meth:`WorldSampler.tree_slots` tree geoms
(enough for any world of the settings); a new world moves them (:func:`models.world.set_trees`).
With ``world_kwargs={"clutter_per_100m": c}`` it also has two pools of clutter geoms (boxes and
bushes, :attr:`WorldSampler.clutter_slots` each), moved and resized the same way
(:func:`models.world.set_clutter`).
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.models.random_worlds import DIFFICULTY_LEVELS, max_clutter, max_trees, random_world, world_settings

#: world seeds of each split: [start, stop). ``validation`` (for choosing among a training run's
#: checkpoints, ``lmkf-gym select-checkpoint``) lies beyond both, so that choosing a checkpoint
#: never looks at a test world and the train and test ranges stay as they were.
WORLD_SPLITS = {"train": (0, 2 ** 31), "test": (2 ** 31, 2 ** 32), "validation": (2 ** 32, 2 ** 32 + 2 ** 31)}


class WorldSampler:
    """Draws the worlds of one difficulty level and split.

    Parameters
    ----------
    difficulty : a level of :data:`models.random_worlds.DIFFICULTY_LEVELS` (0, 1, 2).
    world_split : ``"train"``, ``"test"`` or ``"validation"`` (:data:`WORLD_SPLITS`).
    world_kwargs : overrides of the level's world (:data:`models.random_worlds.WORLD_KWARGS`).
    """

    def __init__(self, difficulty: int = 0, world_split: str = "train", world_kwargs: dict | None = None):
        self.settings = world_settings(difficulty, world_kwargs)  # ValueError for bad values
        if world_split not in WORLD_SPLITS:
            raise ValueError(f"world_split must be one of {list(WORLD_SPLITS)}, got {world_split!r}")
        self.difficulty = int(difficulty)
        self.world_split = world_split
        self.world_kwargs = dict(world_kwargs or {})
        self.seed_range = WORLD_SPLITS[world_split]
        self.tree_slots = max_trees(difficulty, world_kwargs)
        #: size of each clutter pool (boxes, bushes); None without clutter (no pool compiled)
        self.clutter_slots = max_clutter(difficulty, world_kwargs) or None
        # the ground: a square around the origin that holds any route of these lengths
        self.extent_m = 1.05 * self.settings["route_length_m"][1] + 30.0

    @property
    def speed_mps(self) -> float:
        """The level's speed limit (m/s)."""
        return float(self.settings["speed_mps"])

    def noise(self) -> NoiseConfig:
        """The level's noise: Table 1 of the paper with sigma_theta = sigma_G = the level's."""
        s = math.radians(self.settings["sigma_deg"])
        return NoiseConfig(sigma_theta_rad=s, sigma_G_rad=s)

    def draw_seed(self, rng: np.random.Generator) -> int:
        lo, hi = self.seed_range
        return int(lo + rng.integers(0, hi - lo))

    def check_seed(self, world_seed) -> int:
        lo, hi = self.seed_range
        if isinstance(world_seed, bool) or not isinstance(world_seed, (int, np.integer)) \
                or not lo <= world_seed < hi:
            raise ValueError(f"options['world_seed'] must be an integer in [{lo}, {hi}) for "
                             f"world_split={self.world_split!r}, got {world_seed!r}")
        return int(world_seed)

    def world(self, world_seed: int):
        """The world of a seed (a :class:`models.Scenario`)."""
        return random_world(world_seed, self.difficulty, self.world_kwargs)


__all__ = ["DIFFICULTY_LEVELS", "WORLD_SPLITS", "WorldSampler"]
