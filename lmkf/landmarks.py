"""Landmark initialisation from one range-bearing detection, shared by every filter.

l = s + r [cos(theta + b), sin(theta + b)], s = p + R(theta) o (Bailey's ``augment``), with
Jacobians Gv = dl/d[x, y, theta] (2x3) and Gz = dl/d[r, b] (2x2) used for the cross-covariances.
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf.vehicle import sensor_position


def initialise_landmark(pose, r, b, offset=(0.0, 0.0)):
    """Landmark position from pose (3,) and detection (r, b); returns (l (2,), Gv (2,3), Gz (2,2))."""
    pose = np.asarray(pose, dtype=float)
    th = pose[2]
    a = th + b
    ca, sa = np.cos(a), np.sin(a)
    c, s = np.cos(th), np.sin(th)
    ox, oy = offset
    l = sensor_position(pose, offset) + r * np.array([ca, sa])
    Gv = np.array([[1.0, 0.0, -r * sa - s * ox - c * oy],
                   [0.0, 1.0, r * ca + c * ox - s * oy]])
    Gz = np.array([[ca, -r * sa],
                   [sa, r * ca]])
    return l, Gv, Gz


def landmark_position(pose, r, b, offset=(0.0, 0.0)):
    """Vectorised landmark positions (..., 2) from poses (..., 3) and detections."""
    pose = np.asarray(pose, dtype=float)
    a = pose[..., 2] + b
    return sensor_position(pose, offset) + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
