"""The one interface every SLAM estimator implements, and the data it consumes.

Order of calls per control step k (Algorithm 1 of the paper: data update, then prediction)::

    if k is an observation epoch:
        estimator.update(Detections(ranges, bearings, ids, heading_rad=compass_k))
    estimator.predict(Control(speed_k, steering_k, compass_k), dt_k)

The compass reading of step k is passed to both calls (the same value), since LMKF uses
theta_k both to convert the epoch's observations (eq. 14) and in the motion model (eq. 5).
Estimators that do not use a compass ignore it.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Control:
    """Measured inputs of one control step: speed v (m/s), steering G (rad), compass heading (rad)."""

    speed_mps: float
    steering_rad: float
    heading_rad: float = float("nan")


@dataclass(frozen=True)
class Detections:
    """One observation epoch: ranges (m), bearings (rad, 0 = forward, positive left), ids.

    ``ids`` holds the true landmark id of each detection, or -1 where it is unknown (clutter,
    real data). ``heading_rad`` is the compass reading at the epoch (NaN when there is none).
    Arrays are validated by :func:`lmkf.validation.check_detections`.
    """

    ranges: np.ndarray
    bearings: np.ndarray
    ids: np.ndarray | None = None
    heading_rad: float = float("nan")

    def __len__(self) -> int:
        return int(np.shape(self.ranges)[0])


@dataclass
class EstimatorStats:
    """Counters every estimator keeps; reported in replay results."""

    updates: int = 0
    predictions: int = 0
    detections_used: int = 0
    detections_dropped: int = 0      # rejected input (NaN, negative range, bad bearing)
    associations_rejected: int = 0   # between the gates: neither matched nor new
    landmarks_added: int = 0
    covariance_repairs: int = 0      # times a covariance was repaired to stay PSD
    resamples: int = 0               # particle filters only

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Estimator(abc.ABC):
    """Base class of the SLAM estimators in :data:`lmkf.ESTIMATORS`.

    Subclasses implement :meth:`predict`, :meth:`update` and the read-only views below.
    All returned arrays are fresh copies the caller may keep.
    """

    name: str = "estimator"

    def __init__(self):
        self.stats = EstimatorStats()

    @abc.abstractmethod
    def predict(self, control: Control, dt: float) -> None:
        """Propagate the state over one control period ``dt`` (s) with the measured inputs."""

    @abc.abstractmethod
    def update(self, detections: Detections) -> None:
        """Fuse one epoch of range-bearing detections (known or unknown association)."""

    @property
    @abc.abstractmethod
    def pose(self) -> np.ndarray:
        """Pose mean [x, y, theta]. For LMKF, theta is the compass reading it last used."""

    @property
    @abc.abstractmethod
    def pose_cov(self) -> np.ndarray:
        """Pose covariance: 2x2 over (x, y) for LMKF, 3x3 over (x, y, theta) for the others."""

    @property
    def position_cov(self) -> np.ndarray:
        """Covariance of the (x, y) marginal (what NEES compares across filters)."""
        return np.array(self.pose_cov[:2, :2], dtype=float)

    @property
    @abc.abstractmethod
    def landmark_ids(self) -> np.ndarray:
        """Ids of the mapped landmarks (true ids with known association, else 0..n-1)."""

    @property
    @abc.abstractmethod
    def landmark_means(self) -> np.ndarray:
        """Landmark position estimates, shape (n, 2)."""

    @property
    @abc.abstractmethod
    def landmark_covs(self) -> np.ndarray:
        """Landmark covariances, shape (n, 2, 2)."""

    @property
    @abc.abstractmethod
    def state_size(self) -> int:
        """Length of the state vector (for particle filters: per particle)."""

    @property
    def n_landmarks(self) -> int:
        return int(self.landmark_ids.shape[0])
