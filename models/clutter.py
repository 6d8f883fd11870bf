"""Non-tree clutter for the worlds: boxes, walls and bushes that the lidar sees but that are not
landmarks (false detections, occlusion), placed off the route.

A clutter object is one row ``[kind, x, y, yaw, a, b]`` (SI units, radians):

* kind 0, a **box** (a wall is a long thin box): half sizes ``a`` (along yaw) and ``b``,
  :data:`BOX_HEIGHT_M` tall;
* kind 1, a **bush**: an ellipsoid of horizontal semi-axes ``a`` (along yaw) and ``b`` and
  vertical semi-axis :data:`BUSH_HALF_HEIGHT_M`, its centre :data:`BUSH_CENTRE_Z_M` above the
  ground (its cross-section at the sensor height is an ellipse a few percent smaller).

They are world geoms in the tree geom group (rays cast by the landmark sensor and the lidar hit
them, so they hide trees and show in scans) and collide with the chassis like trees, so a car
that drives into one counts a collision. They are never landmarks.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.models.routes import densify, distance_to_polyline

BOX, BUSH = 0, 1
CLUTTER_KINDS = {BOX: "box", BUSH: "bush"}
BOX_HEIGHT_M = 1.2
BUSH_HALF_HEIGHT_M = 0.8
BUSH_CENTRE_Z_M = 0.5
#: per kind: the MuJoCo geom type, the height of its centre and its vertical half size (m)
CLUTTER_SHAPES = {BOX: ("box", BOX_HEIGHT_M / 2, BOX_HEIGHT_M / 2),
                  BUSH: ("ellipsoid", BUSH_CENTRE_Z_M, BUSH_HALF_HEIGHT_M)}
#: per kind: the geom colour (RGBA)
CLUTTER_RGBA = {BOX: (0.55, 0.55, 0.6, 1.0), BUSH: (0.3, 0.45, 0.2, 1.0)}


def clutter_problem(clutter) -> str | None:
    """A description of what is wrong with a clutter array, or None (see the module docstring)."""
    c = np.asarray(clutter, dtype=float)
    if c.ndim != 2 or c.shape[1] != 6:
        return f"clutter must be an (K, 6) array of [kind, x, y, yaw, a, b] rows, got shape {c.shape}"
    if not np.all(np.isfinite(c)):
        return "clutter contains NaN or inf"
    if not np.all(np.isin(c[:, 0], list(CLUTTER_KINDS))):
        return f"clutter kinds must be one of {CLUTTER_KINDS}, got {sorted(set(c[:, 0].tolist()))}"
    if np.any(c[:, 4:] <= 0):
        return "clutter sizes (a, b) must all be > 0"
    return None


def place_clutter(waypoints, landmarks, radii, n: int, rng: np.random.Generator, *,
                  clearance_m: float = 2.5, max_offset_m: float = 16.0, tree_gap_m: float = 1.0,
                  max_tries: int = 400) -> np.ndarray:
    """``n`` clutter rows beside a route: 40 % boxes (half sizes 0.2-1 m), 20 % walls (half
    length 2-6 m, 0.1 m thick), 40 % bushes (semi-axes 0.25-1.2 m, aspect up to 2), each with
    its bounding circle at least ``clearance_m`` from the route, at most ``max_offset_m`` from
    it, and ``tree_gap_m`` from every trunk and other clutter. Draws from ``rng`` only."""

    dense = densify(waypoints, 0.5)
    seg = np.hypot(*np.diff(dense, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    rad = np.asarray(radii, dtype=float).reshape(-1)
    out, circles = [], []
    for j in range(int(n)):
        for _ in range(max_tries):
            u = rng.random()
            if u < 0.4:
                kind, a, b = BOX, rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0)
            elif u < 0.6:
                kind, a, b = BOX, rng.uniform(2.0, 6.0), 0.1
            else:
                a = rng.uniform(0.25, 1.2)
                kind, b = BUSH, a * rng.uniform(0.5, 1.0)
            yaw = rng.uniform(-math.pi, math.pi)
            bound = math.hypot(a, b) if kind == BOX else max(a, b)
            k = min(int(np.searchsorted(s, (j + rng.random()) * s[-1] / n)), len(dense) - 1)
            off = rng.uniform(clearance_m + bound, max(max_offset_m, clearance_m + bound + 1.0))
            ang = rng.uniform(-math.pi, math.pi)
            p = dense[k] + off * np.array([math.cos(ang), math.sin(ang)])
            if distance_to_polyline(p[None], dense)[0] < clearance_m + bound:
                continue
            if lm.shape[0] and np.min(np.hypot(*(lm - p).T) - rad) < bound + tree_gap_m:
                continue
            if circles and min(math.hypot(p[0] - q[0], p[1] - q[1]) - r for q, r in circles) < bound + tree_gap_m:
                continue
            out.append([kind, p[0], p[1], yaw, a, b])
            circles.append((p, bound))
            break
        else:
            raise RuntimeError(f"could not place clutter object {j} of {n}; relax the constraints")
    return np.array(out, dtype=float).reshape(-1, 6)
