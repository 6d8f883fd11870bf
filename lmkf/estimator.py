"""The one interface every SLAM estimator implements, and the data it consumes.

Order of calls per control step k (Algorithm 1 of the paper: the step's data, then the
prediction; :class:`lmkf.feeding.Feeder` is the one implementation every caller uses)::

    estimator.compass(compass_k)            # a heading measurement (compass_is_measurement)
    if k is an observation epoch:
        estimator.update(Detections(ranges, bearings, ids, heading_rad=compass_k))
    record estimator.pose, ...              # the estimate of step k: all of step k's data
    estimator.predict(Control(speed_k, steering_k, compass_k), dt_k)

The compass reading of step k is passed to every call (the same value), since LMKF uses
theta_k both to convert the epoch's observations (eq. 14) and in the motion model (eq. 5).
Estimators that do not use a compass ignore it; :meth:`Estimator.compass` does nothing except
for a filter that fuses the compass as a measurement of its heading state (``ekf_compass``).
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


#: the capability attributes of :class:`Estimator`
CAPABILITIES = ("has_heading_state", "uses_compass", "compass_is_measurement", "map_fixed_in_predict",
                "uses_rng", "builds_map", "opt_in", "has_estimate_row", "is_smoother")


class StateOverflowError(ValueError):
    """A finite input that would overflow the filter's state (e.g. a motion v dt ~ 1e154 m):
    refused, with the state left as it was (never a silent inf/NaN carried on)."""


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
    """Base class of the SLAM estimators in :data:`lmkf.ESTIMATORS`; implement it to plug in your own.

    The interface, as filterpy exposes ``x``, ``P``, ``y``, ``S``:

    ==========================  ==============================================================
    :meth:`predict`             propagate over one control period with the measured inputs
    :meth:`update`              fuse one epoch of range-bearing detections
    :attr:`pose`                pose mean [x, y, theta]
    :attr:`pose_cov`            its covariance, 3x3 (or 2x2 over x, y when
                                ``has_heading_state`` is False)
    :attr:`landmark_ids`,       the map: ids (n,), means (n, 2), covariances (n, 2, 2)
    :attr:`landmark_means`,
    :attr:`landmark_covs`
    :attr:`innovation`,         after an update: the stacked innovations of the detections
    :attr:`innovation_cov`      matched to mapped landmarks (2 per detection) and their joint
                                covariance S; empty when the last epoch matched none
    ``stats``                   :class:`EstimatorStats` counters
    ==========================  ==============================================================

    All returned arrays are fresh copies the caller may keep.

    Capabilities are class attributes (the SLAM wrapper, :func:`lmkf.replay`, the sweeps,
    ``compare`` and ``victoria-park`` read them; no caller decides by the estimator's name):

    * ``has_heading_state``: theta is part of the state, so ``pose_cov`` is 3x3; False: the
      heading is an input (LMKF: the compass) and ``pose_cov`` is 2x2 over (x, y).
    * ``uses_compass``: reads ``Control.heading_rad`` / ``Detections.heading_rad``.
    * ``compass_is_measurement``: fuses the compass as a noisy measurement of a heading state
      (``ekf_compass``) rather than as a known input; such a filter is given the heading only
      where it was measured (``victoria-park``: at the scans).
    * ``map_fixed_in_predict``: :meth:`predict` leaves the map (means and covariances)
      unchanged, so a caller may read the map only after updates. False (the safe default for
      a new estimator) makes the SLAM wrapper read it every step.
    * ``uses_rng``: draws random numbers of its own; its config then has an integer ``seed``
      field, which :func:`lmkf.registry.build` and the SLAM wrapper set from the run's seed.
    * ``builds_map``: estimates landmarks (False for dead reckoning).
    * ``opt_in``: run only when asked for by name, not in the default "all estimators" set
      (:func:`lmkf.registry.slam_estimators`): the costly smoothing reference ``isam2``.
    * ``has_estimate_row``: has ``estimate_row()`` -> (x, y, theta, P_xx, P_xy, P_yy) as Python
      floats, equal to :attr:`pose` and :attr:`position_cov`: the allocation-free path
      :func:`lmkf.replay` and the SLAM observer record with.
    * ``is_smoother``: has ``batch_solve()`` -> (poses, landmark ids, landmark means), the batch
      optimum of everything seen so far, reported beside the online estimate (``isam2``).
    """

    name: str = "estimator"
    #: the name in tables and figures
    label: str = "estimator"
    #: the FilterConfig subclass this estimator is built from (see :func:`lmkf.registry.build`)
    config_class: type = None  # type: ignore[assignment]

    has_heading_state: bool = True
    uses_compass: bool = False
    compass_is_measurement: bool = False
    map_fixed_in_predict: bool = False
    uses_rng: bool = False
    builds_map: bool = True
    opt_in: bool = False
    has_estimate_row: bool = False
    is_smoother: bool = False

    @classmethod
    def capabilities(cls) -> dict:
        """The capability attributes of this class, by name."""
        return {k: bool(getattr(cls, k)) for k in CAPABILITIES}

    @property
    def pose_dim(self) -> int:
        """Size of :attr:`pose_cov`: 3 with a heading state, else 2."""
        return 3 if self.has_heading_state else 2

    @property
    def innovation(self) -> np.ndarray:
        """Stacked innovations nu = z - h(x^-) of the last update's detections that were fused
        into mapped landmarks, 2 per detection in the order fused ([range, bearing] for the
        range-bearing filters, the Cartesian offset zeta for LMKF); empty when none was."""
        parts = getattr(self, "_innovations", None)
        if not parts:
            return np.zeros(0)
        return np.concatenate([np.asarray(nu, dtype=float).reshape(-1) for nu, _ in parts])

    @property
    def innovation_cov(self) -> np.ndarray:
        """Covariance S of :attr:`innovation`: block diagonal, one S_j = H P^- H^T + R per
        detection, each conditioned on the detections fused before it (sequential updates);
        the epoch's joint S for a batch update (``ickf``). Estimators without innovations of
        their own (``dead_reckoning``; ``isam2``, a smoother) report none."""
        parts = getattr(self, "_innovations", None)
        if not parts:
            return np.zeros((0, 0))
        # deferred: loads scipy, kept out of the command's parser
        from scipy.linalg import block_diag
        return block_diag(*[np.asarray(S, dtype=float) for _, S in parts])

    def _begin_innovations(self) -> None:
        """Start the innovation record of an update (implementations call it first)."""
        self._innovations = []

    def _record_innovation(self, nu, S) -> None:
        """Record one fused detection's innovation and its covariance, as given (tuples of floats
        or fresh arrays the caller does not modify); converted only when read, so the update's
        hot loop pays one list append."""
        self._innovations.append((nu, S))

    def __init__(self):
        self.stats = EstimatorStats()

    @abc.abstractmethod
    def predict(self, control: Control, dt: float) -> None:
        """Propagate the state over one control period ``dt`` (s) with the measured inputs."""

    @abc.abstractmethod
    def update(self, detections: Detections) -> None:
        """Fuse one epoch of range-bearing detections (known or unknown association)."""

    def compass(self, heading_rad: float) -> None:
        """Fuse the compass reading of this step as a measurement, before its detections.

        Only an estimator with ``compass_is_measurement`` does anything here (it fuses each
        step's reading once, whichever of ``compass``, ``update`` or ``predict`` sees it
        first); the others take the heading as an input of ``update`` and ``predict``.
        """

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
