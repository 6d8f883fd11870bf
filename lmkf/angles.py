"""Angle arithmetic shared by every estimator: one implementation of wrapping."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """Wrap an angle (scalar or array, radians) into [-pi, pi).

    ``wrap(a) = (a + pi) mod 2 pi - pi``. Scalars come back as Python floats.
    """
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def wrap_scalar(a: float) -> float:
    """:func:`wrap_angle` of one Python float, without numpy's per-call cost (hot loops)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
