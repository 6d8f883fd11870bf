"""Scenarios built like the paper's two paths: a rounded route with stratified landmarks.

Construction: a polyline of corner points is rounded with circular arcs (radius 10 m, so the
bicycle angle needed is atan(D / R) = 5.7 deg for D = 1 m, 15.8 deg for D = 2.83 m, well inside
the 30 deg limit and reachable at 20 deg/s at 3 m/s) and sampled into waypoints (every 2 m on
straights, every ~1.5 m on arcs; :func:`models.routes.rounded_route`). Landmarks are placed by
stratified sampling along the route: one per slice of arc length, on a random side, 4 m + radius
to 14 m from the route, never closer than 4 m + radius to any part of the route and 5 m to
another landmark (:func:`place_landmarks`).

:func:`paper_scenario` builds the stored ``closed_loop`` and ``open_loop``
(``python -m lmkf_gym.models.make_scenarios``); :func:`random_scenario` new ones like them.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.models.clutter import place_clutter
from lmkf_gym.models.routes import densify, distance_to_polyline, rounded_route
from lmkf_gym.models.scenarios import SCENARIO_NAMES, Scenario


def place_landmarks(waypoints, n: int, rng: np.random.Generator, *, clearance_m: float = 4.0,
                    max_offset_m: float = 14.0, min_spacing_m: float = 5.0,
                    radius_range_m=(0.15, 0.4), bounds=None, max_tries: int = 400):
    """Stratified landmark placement along a route (see the module docstring).

    Returns (landmarks (n, 2), radii (n,)). ``bounds`` = (xmin, ymin, xmax, ymax) confines them.
    """
    dense = densify(waypoints, 0.5)
    seg = np.hypot(*np.diff(dense, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    total = s[-1]
    heading = np.arctan2(*np.diff(dense, axis=0).T[::-1])
    heading = np.r_[heading, heading[-1]]
    lms, radii = [], []
    for j in range(n):
        for _ in range(max_tries):
            sj = (j + rng.random()) * total / n
            k = min(int(np.searchsorted(s, sj)), len(dense) - 1)
            r = rng.uniform(*radius_range_m)
            side = rng.choice((-1.0, 1.0))
            off = rng.uniform(clearance_m + r, max_offset_m)
            nrm = np.array([-math.sin(heading[k]), math.cos(heading[k])])
            p = dense[k] + side * off * nrm
            if bounds is not None and not (bounds[0] <= p[0] <= bounds[2] and bounds[1] <= p[1] <= bounds[3]):
                continue
            if distance_to_polyline(p[None], dense)[0] < clearance_m + r:
                continue
            if lms and np.min(np.hypot(*(np.array(lms) - p).T)) < min_spacing_m:
                continue
            lms.append(p)
            radii.append(r)
            break
        else:
            raise RuntimeError(f"could not place landmark {j} of {n}; relax the constraints")
    return np.array(lms), np.array(radii)


def visibility_fraction(waypoints, landmarks, *, max_range_m: float = 25.0, fov_rad: float = math.pi,
                        min_count: int = 2, step: float = 1.0) -> float:
    """Fraction of route points (every ``step`` m, heading along the route) that have at least
    ``min_count`` landmarks within ``max_range_m`` inside the forward field of view."""
    dense = densify(waypoints, step)
    hd = np.arctan2(*np.diff(dense, axis=0).T[::-1])
    pts = dense[:-1]
    d = np.asarray(landmarks)[None, :, :] - pts[:, None, :]
    r = np.hypot(d[..., 0], d[..., 1])
    b = np.mod(np.arctan2(d[..., 1], d[..., 0]) - hd[:, None] + np.pi, 2 * np.pi) - np.pi
    count = np.sum((r <= max_range_m) & (np.abs(b) <= fov_rad / 2), axis=1)
    return float(np.mean(count >= min_count))


def _clover_corners(side: float):
    s = side
    return [(0, 0), (s, 0), (s, s), (0, s), (0, 0), (0, -s), (s, -s), (s, 0), (0, 0),
            (-s, 0), (-s, -s), (0, -s), (0, 0), (0, s), (-s, s), (-s, 0), (0, 0)]


def _meander_corners(last: float):
    return [(0, 0), (130, 0), (130, 90), (40, 90), (40, 180), (40 + last, 180)]


def _solve_length(make_corners, target: float, lo: float, hi: float) -> float:
    """Bisection on the corner-polyline parameter so that the rounded route has ``target`` length."""
    def length(x):
        wp = rounded_route(make_corners(x))
        return float(np.sum(np.hypot(*np.diff(wp, axis=0).T)))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if length(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def paper_scenario(name: str, seed: int) -> Scenario:
    """Build one of the paper's scenarios from scratch (what ``make_scenarios`` stores)."""
    rng = np.random.default_rng(seed)
    if name == "closed_loop":
        side = _solve_length(_clover_corners, 1350.0, 60.0, 95.0)
        wp = rounded_route(_clover_corners(side))
        lm, rad = place_landmarks(wp, 139, rng, bounds=(-100, -100, 100, 100))
        desc = ("Four closed loops (a clover of rounded squares of side %.1f m through the origin), "
                "1350 m, 139 landmarks in a 200 m x 200 m area; the paper's closed-loop path" % side)
        start = np.array([0.0, 0.0, 0.0])
    elif name == "open_loop":
        last = _solve_length(_meander_corners, 577.0, 60.0, 200.0)
        wp = rounded_route(_meander_corners(last))
        lm, rad = place_landmarks(wp, 63, rng)
        desc = "A meander with no loops, 577 m, 63 landmarks; the paper's open-loop path"
        start = np.array([0.0, 0.0, 0.0])
    else:
        raise ValueError(f"unknown scenario {name!r}; valid names: {list(SCENARIO_NAMES)}")
    return Scenario(name=name, waypoints=wp, landmarks=lm, landmark_radii=rad, start_pose=start,
                    description=desc, seed=seed)


def random_scenario(seed: int, *, kind: str = "loop", n_corners: int = 6, size_m: float = 150.0,
                    n_landmarks: int | None = None, landmarks_per_100m: float = 10.0,
                    name: str | None = None, radius_range_m=(0.15, 0.4),
                    clutter_per_100m: float = 0.0) -> Scenario:
    """A new random scenario with the same construction as the stored ones.

    Parameters
    ----------
    seed : seed of the generator (same seed, same scenario).
    kind : ``"loop"`` (a closed route around a random star-shaped polygon, start and end at
        the middle of its first edge) or ``"open"`` (a random non-self-intersecting meander).
    n_corners : number of corners of the polygon / meander.
    size_m : typical extent of the route (m).
    n_landmarks : number of landmarks (default ``landmarks_per_100m`` per 100 m of route).
    radius_range_m : (min, max) of the trunk radii, drawn uniformly (m).
    clutter_per_100m : non-tree objects per 100 m of route (boxes, walls, bushes:
        :func:`models.clutter.place_clutter`), drawn after everything else, so the route and
        trees of a seed are the same with or without clutter.
    """
    if kind not in ("loop", "open"):
        raise ValueError(f"kind must be one of ['loop', 'open'], got {kind!r}")
    if int(n_corners) < 3:
        raise ValueError(f"n_corners must be >= 3, got {n_corners!r}")
    if not (math.isfinite(size_m) and size_m >= 40):
        raise ValueError(f"size_m must be >= 40, got {size_m!r}")
    lo_r, hi_r = (float(v) for v in radius_range_m)
    if not (math.isfinite(lo_r) and math.isfinite(hi_r) and 0 < lo_r <= hi_r <= 1.5):
        raise ValueError(f"radius_range_m must be (min, max) with 0 < min <= max <= 1.5 m, got {radius_range_m!r}")
    if not (math.isfinite(clutter_per_100m) and clutter_per_100m >= 0):
        raise ValueError(f"clutter_per_100m must be a finite number >= 0, got {clutter_per_100m!r}")
    rng = np.random.default_rng(seed)
    for _attempt in range(200):
        try:
            if kind == "loop":
                ang = np.sort(rng.uniform(0, 2 * np.pi, n_corners))
                if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.5 * 2 * np.pi / n_corners:
                    continue
                rad = rng.uniform(0.6, 1.0, n_corners) * size_m / 2
                poly = np.c_[rad * np.cos(ang), rad * np.sin(ang)]
                mid = 0.5 * (poly[0] + poly[1])
                corners = np.vstack([mid, poly[1:], poly[0], mid])
                # close smoothly: the last corner (poly[0]) is rounded, the start is on an edge
            else:
                pts = [np.zeros(2)]
                hd = 0.0
                for _ in range(n_corners):
                    hd += rng.uniform(-1.8, 1.8) if len(pts) > 1 else 0.0
                    length = rng.uniform(0.3, 0.7) * size_m
                    pts.append(pts[-1] + length * np.array([math.cos(hd), math.sin(hd)]))
                corners = np.array(pts)
            wp = rounded_route(corners)
            if kind == "open":
                dense = densify(wp, 2.0)
                # no loops: points far along the route stay away from each other
                far = np.abs(np.arange(len(dense))[:, None] - np.arange(len(dense))[None]) > 40
                dd = np.hypot(*(dense[:, None] - dense[None]).transpose(2, 0, 1))
                if np.any(dd[far] < 30.0):
                    continue
            start_dir = wp[1] - wp[0]
            start = np.array([wp[0, 0], wp[0, 1], math.atan2(start_dir[1], start_dir[0])])
            length = float(np.sum(np.hypot(*np.diff(wp, axis=0).T)))
            n = int(n_landmarks) if n_landmarks is not None else max(2, int(round(length * landmarks_per_100m / 100)))
            lm, radii = place_landmarks(wp, n, rng, radius_range_m=tuple(radius_range_m))
            n_clutter = int(round(length * clutter_per_100m / 100))
            clutter = place_clutter(wp, lm, radii, n_clutter, rng) if n_clutter else None
        except (ValueError, RuntimeError):
            continue
        desc = f"random {kind} scenario, seed {seed}" + (f", {n_clutter} clutter objects" if n_clutter else "")
        return Scenario(name=name or f"random_{kind}_{seed}", waypoints=wp, landmarks=lm,
                        landmark_radii=radii, start_pose=start, seed=int(seed),
                        description=desc, clutter=clutter)
    raise RuntimeError(f"random_scenario(seed={seed}) found no valid route in 200 attempts")
