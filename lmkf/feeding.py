"""The feeding loop: one control step's data into an estimator, in Algorithm 1's order.

Every caller that runs an estimator over sensor data (:func:`lmkf.replay` over a log, the env's
SLAM observer :class:`envs.slam_observer.SlamObserver` live) feeds it through a
:class:`Feeder`, so the order is written once. Per control step k::

    data(theta_k, z_k):   estimator.compass(theta_k)              # a heading measurement first
                          if z_k: estimator.update(Detections(z_k, heading_rad=theta_k))
    (record the estimate of step k: it holds every datum of step k)
    motion(v_k, G_k, theta_k, dt_k):
                          estimator.predict(Control(v_k, G_k, theta_k), dt_k)   # to step k + 1

``compass`` is called only for an estimator whose class declares ``compass_is_measurement``
(``ekf_compass``, ``isam2``); for the others the heading is an input of ``update`` and
``predict`` (LMKF's theta_k of eqs. 5 and 14) and :meth:`lmkf.Estimator.compass` does nothing.

A log holds the odometry of [t_k, t_k+1] at step k; the env's raw observation o_k+1 holds that
of the interval that just ended, so the env calls ``motion`` with o_k+1's odometry and o_k's
compass, then ``data`` with o_k+1's compass and detections: the same sequence of calls.
"""

from __future__ import annotations

from lmkf_gym.lmkf.estimator import Control, Detections, Estimator

_new = object.__new__


def _control(speed_mps: float, steering_rad: float, heading_rad: float) -> Control:
    """``Control(speed_mps, steering_rad, heading_rad)``, built as its frozen-dataclass
    ``__init__`` builds it (the three fields in the instance's ``__dict__``) without the three
    ``object.__setattr__`` calls: an equal object at a third of the cost (the feeding loop
    makes one per control step)."""
    c = _new(Control)
    d = c.__dict__
    d["speed_mps"] = speed_mps
    d["steering_rad"] = steering_rad
    d["heading_rad"] = heading_rad
    return c


class Feeder:
    """Feeds one estimator, step by step (module docstring)."""

    __slots__ = ("estimator", "_compass", "_update", "_predict")

    def __init__(self, estimator: Estimator):
        self.estimator = estimator
        # the instance's capability: a wrapper (lmkf.perception.audit) copies its inner estimator's
        self._compass = estimator.compass if estimator.compass_is_measurement else None
        self._update = estimator.update
        self._predict = estimator.predict

    def data(self, heading_rad: float, detections: Detections | None = None) -> None:
        """Step k's data: its compass reading, then its detections (None: not an epoch)."""
        if self._compass is not None:
            self._compass(heading_rad)
        if detections is not None:
            self._update(detections)

    def motion(self, speed_mps: float, steering_rad: float, heading_rad: float, dt: float) -> None:
        """Propagate from step k to k + 1 with step k's odometry and compass reading."""
        self._predict(_control(speed_mps, steering_rad, heading_rad), dt)


__all__ = ["Feeder"]
