"""The random streams of an episode, all from the one ``numpy.random.SeedSequence`` of the seed.

``reset(seed=s)`` seeds Gymnasium's ``np_random`` with ``Generator(PCG64(SeedSequence(s)))``:
the *root* sequence. From it an episode takes three streams that are never the same::

    root = SeedSequence(s)                      # Gymnasium's np_random_seed
    world      <- np_random (the root's own stream)        world seed of scenario="random"
    noise, est <- root.spawn(2)                 # children (2e,), (2e + 1,) of episode e
        noise      Generator(PCG64(noise))      odometry, compass, detection, lidar noise
        estimator  est                          the estimator's own draws (UnFS particles)

The world stays on the root stream so that ``reset(seed=s)`` draws the world it drew before
this split (the committed evaluations name their world seeds). A reset without a seed goes on
from the last one: ``np_random`` continues and the root spawns the next pair of children, so
every episode of a run has streams of its own.

Before this split (CHANGELOG.md, 2026-12-25) the noise came from ``np_random`` after the world
seed and UnFS's particle seed from ``default_rng(s)``, i.e. the same stream as the world seed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EpisodeSeeds", "estimator_seed"]


class EpisodeSeeds:
    """The spawned streams of an env's episodes (module docstring)."""

    __slots__ = ("_root", "noise_rng", "estimator_seq")

    def __init__(self):
        self._root = None
        self.noise_rng: np.random.Generator | None = None
        self.estimator_seq: np.random.SeedSequence | None = None

    def reset(self, np_random_seed: int, seeded: bool) -> None:
        """New streams for an episode; ``seeded``: ``reset`` was given a seed (a new root)."""
        if seeded or self._root is None:
            if np_random_seed is None or np_random_seed < 0:  # np_random set by hand: no entropy known
                raise ValueError("the env's np_random was replaced without a seed; call reset(seed=...)")
            self._root = np.random.SeedSequence(np_random_seed)
        noise, est = self._root.spawn(2)
        self.noise_rng = np.random.Generator(np.random.PCG64(noise))
        self.estimator_seq = est


def estimator_seed(seq: np.random.SeedSequence) -> int:
    """The integer ``seed`` field of an estimator's config (``uses_rng``) from its stream."""
    return int(seq.generate_state(1, np.uint32)[0])
