"""Synthetic planar scans of circles and line segments (pure numpy), for tests and studies of
the extractor without the simulator.

A ray from the sensor at the origin along the unit vector e(alpha) hits a circle of centre c
and radius R at t = e.c - sqrt((e.c)^2 - |c|^2 + R^2) (the nearer root, when real and > 0),
and a segment p + s (q - p), s in [0, 1], where t e = p + s (q - p) (Cramer's rule).
"""

from __future__ import annotations

import math

import numpy as np


def beam_angles(n_beams: int = 361, fov_rad: float = math.pi) -> np.ndarray:
    """Bearings of the beams, -fov/2 .. fov/2 (the layout of ``envs.sensors.Lidar``)."""
    return np.linspace(-0.5 * fov_rad, 0.5 * fov_rad, int(n_beams))


def synthetic_scan(circles=(), segments=(), *, n_beams: int = 361, fov_rad: float = math.pi,
                   max_range_m: float = 30.0) -> np.ndarray:
    """Noise-free ranges of a scan from the origin, heading +x.

    Parameters
    ----------
    circles : rows (x, y, radius) in the sensor frame (m).
    segments : rows (x0, y0, x1, y1): walls (m).
    Beams without a hit within ``max_range_m`` read ``max_range_m``.
    """
    ang = beam_angles(n_beams, fov_rad)
    ex, ey = np.cos(ang), np.sin(ang)
    best = np.full(ang.shape, np.inf)
    C = np.asarray(circles, dtype=float).reshape(-1, 3)
    if C.shape[0]:
        ec = ex[:, None] * C[None, :, 0] + ey[:, None] * C[None, :, 1]
        disc = ec ** 2 - (C[:, 0] ** 2 + C[:, 1] ** 2 - C[:, 2] ** 2)[None, :]
        with np.errstate(invalid="ignore"):
            t = ec - np.sqrt(disc)
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    W = np.asarray(segments, dtype=float).reshape(-1, 4)
    if W.shape[0]:
        px, py = W[:, 0][None], W[:, 1][None]
        dx, dy = (W[:, 2] - W[:, 0])[None], (W[:, 3] - W[:, 1])[None]
        # t e - s d = p  ->  [ex, -dx; ey, -dy] [t; s] = [px; py]
        det = -ex[:, None] * dy + dx * ey[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-px * dy + dx * py) / det
            s = (ex[:, None] * py - ey[:, None] * px) / det
        t = np.where((np.abs(det) > 1e-12) & (s >= 0) & (s <= 1) & (t > 0), t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    return np.where(best <= max_range_m, best, max_range_m)


def polar_centre(x: float, y: float) -> tuple[float, float]:
    """(range, bearing) of a point in the sensor frame."""
    return math.hypot(x, y), math.atan2(y, x)
