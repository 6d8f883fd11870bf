"""Route geometry: a polyline with rounded corners, points along it, distance to it.

Used by the scenario generators (:mod:`models.scenarios`) and the clutter placement
(:mod:`models.clutter`); numpy only.
"""

from __future__ import annotations

import math

import numpy as np

#: radius of the arcs that round a route's corners (bicycle angle atan(D / R) = 5.7 deg for D = 1 m)
CORNER_RADIUS_M = 10.0


def rounded_route(corners, radius: float = CORNER_RADIUS_M, straight_step: float = 2.0,
                  arc_step: float = 1.5) -> np.ndarray:
    """Waypoints along a polyline whose interior corners are replaced by circular arcs.

    Each corner P_i with incoming direction u1 and outgoing u2 (turn angle phi) is cut at the
    tangent points P_i - u1 t and P_i + u2 t, t = R tan(phi / 2), joined by an arc of radius R.
    Collinear corners pass straight through. Raises ValueError when an arc does not fit.
    """
    P = np.asarray(corners, dtype=float)
    pieces = [P[:1]]
    cursor = P[0]
    for i in range(1, len(P)):
        a, b = P[i - 1], P[i]
        end = b
        arc = None
        if i < len(P) - 1:
            c = P[i + 1]
            u1 = (b - a) / np.linalg.norm(b - a)
            u2 = (c - b) / np.linalg.norm(c - b)
            cross = u1[0] * u2[1] - u1[1] * u2[0]
            phi = math.atan2(cross, float(u1 @ u2))
            if abs(phi) > 1e-9:
                t = radius * math.tan(abs(phi) / 2)
                if t > 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b)) + 1e-9:
                    raise ValueError(f"corner {i} at {b.tolist()} is too sharp for radius {radius}")
                t1, t2 = b - u1 * t, b + u2 * t
                normal = np.array([-u1[1], u1[0]]) * math.copysign(1.0, phi)
                centre = t1 + normal * radius
                a0 = math.atan2(*(t1 - centre)[::-1])
                n = max(2, int(math.ceil(abs(phi) * radius / arc_step)))
                ang = a0 + phi * np.arange(1, n + 1) / n
                arc = centre + radius * np.c_[np.cos(ang), np.sin(ang)]
                arc[-1] = t2
                end = t1
        seg = end - cursor
        length = float(np.linalg.norm(seg))
        if length > 1e-9:
            n = max(1, int(math.ceil(length / straight_step)))
            pieces.append(cursor + seg * (np.arange(1, n + 1) / n)[:, None])
        if arc is not None:
            pieces.append(arc)
            cursor = arc[-1]
        else:
            cursor = end
    wp = np.vstack(pieces)
    keep = np.r_[True, np.hypot(*np.diff(wp, axis=0).T) > 1e-9]
    return wp[keep]


def densify(waypoints, step: float = 0.5) -> np.ndarray:
    """Points every ``step`` metres (or closer) along the polyline through ``waypoints``."""
    wp = np.asarray(waypoints, dtype=float)
    out = [wp[:1]]
    for a, b in zip(wp[:-1], wp[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def distance_to_polyline(points, waypoints) -> np.ndarray:
    """Shortest distance from each point (M, 2) to the polyline through ``waypoints`` (N, 2)."""
    p = np.asarray(points, dtype=float)[:, None, :]
    a = np.asarray(waypoints, dtype=float)[:-1][None]
    ab = np.asarray(waypoints, dtype=float)[1:][None] - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0, 1)
    d = p - (a + t[..., None] * ab)
    return np.sqrt(np.min(np.sum(d * d, axis=-1), axis=1))
