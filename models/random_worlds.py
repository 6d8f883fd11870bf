"""The navigation task's procedural worlds, by difficulty level (:func:`random_world`).

A random route of a drawn length, trees near it (at the level's gap) and far from it (a forest
band), optional clutter; :data:`DIFFICULTY_LEVELS` says what each level sets.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.models.clutter import place_clutter
from lmkf_gym.models.routes import CORNER_RADIUS_M, rounded_route
from lmkf_gym.models.scenarios import Scenario


#: The difficulty levels of :func:`random_world` (and of ``scenario="random"`` in the envs).
#: Distances of trees from the route are from the route's centre line to the trunk's centre
#: (``near_gap_m``) or to its surface (``far_clearance_m``); the car is 0.5 m wide, so a tree
#: centre 1.5 m from the route is hit by a car 0.85-1.1 m off the route (radii 0.15-0.4 m).
#: ``sigma_deg`` (sigma_theta = sigma_G) and ``speed_mps`` (the action's speed limit) are what
#: the envs take from the level; the world itself only uses the geometry.
DIFFICULTY_LEVELS = {
    0: dict(kind="open", route_length_m=(100.0, 150.0), n_corners=4, tree_density=10.0,
            near_fraction=0.0, near_gap_m=(1.5, 2.5), far_clearance_m=4.0, sigma_deg=2.0,
            speed_mps=2.0,
            summary="open route 100-150 m, 4 corners, 10 trees / 100 m, all >= 4 m from the route"),
    1: dict(kind="loop", route_length_m=(300.0, 400.0), n_corners=6, tree_density=30.0,
            near_fraction=2.0 / 3.0, near_gap_m=(1.5, 2.5), far_clearance_m=4.0, sigma_deg=2.0,
            speed_mps=2.0,
            summary="closed loop 300-400 m, 6 corners, 30 trees / 100 m: 2/3 with their centre "
                    "1.5-2.5 m from the route, the rest >= 4 m"),
    2: dict(kind="loop", route_length_m=(300.0, 400.0), n_corners=6, tree_density=30.0,
            near_fraction=2.0 / 3.0, near_gap_m=(1.5, 2.5), far_clearance_m=4.0, sigma_deg=5.0,
            speed_mps=3.0,
            summary="level 1's worlds with sigma_theta = sigma_G = 5 deg and 3 m/s"),
}

#: keys of ``world_kwargs`` (:func:`random_world`) and what they override in the level;
#: ``clutter_per_100m`` (default 0, every level) adds non-tree objects beside the route
WORLD_KWARGS = ("kind", "route_length_m", "n_corners", "tree_density", "near_fraction", "clutter_per_100m")
#: the most clutter objects per 100 m of route a procedural world takes (they keep 2.5 m from
#: the route and 1 m from trees and each other: :func:`models.clutter.place_clutter`)
MAX_CLUTTER_PER_100M = 20.0

#: trees are at most this far (centre) from the route; radii are drawn in TREE_RADIUS_RANGE_M
FAR_MAX_OFFSET_M = 14.0
TREE_RADIUS_RANGE_M = (0.15, 0.4)
TREE_SPACING_M = 4.0
#: straight route piece behind the start kept clear of trees (the car's body is behind its
#: reference point, the front axle)
START_TAIL_M = 3.0


def world_settings(difficulty: int = 0, world_kwargs: dict | None = None) -> dict:
    """The level's settings with ``world_kwargs`` applied and checked (a new dict).

    Raises ValueError naming the bad key or value and the valid choices.
    """
    if isinstance(difficulty, bool) or difficulty not in DIFFICULTY_LEVELS:
        raise ValueError(f"difficulty must be one of {sorted(DIFFICULTY_LEVELS)}, got {difficulty!r}")
    cfg = dict(DIFFICULTY_LEVELS[difficulty], clutter_per_100m=0.0)
    kw = dict(world_kwargs or {})
    unknown = sorted(set(kw) - set(WORLD_KWARGS))
    if unknown:
        raise ValueError(f"unknown world_kwargs {unknown}; valid keys: {list(WORLD_KWARGS)}")
    cfg.update(kw)
    if cfg["kind"] not in ("open", "loop"):
        raise ValueError(f"world_kwargs['kind'] must be one of ['open', 'loop'], got {cfg['kind']!r}")
    length = cfg["route_length_m"]
    lo, hi = (length, length) if isinstance(length, (int, float)) and not isinstance(length, bool) \
        else tuple(length) if isinstance(length, (tuple, list)) and len(length) == 2 else (None, None)
    if lo is None or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (lo, hi)) \
            or not 40.0 <= lo <= hi <= 3000.0:
        raise ValueError("world_kwargs['route_length_m'] must be a length or a (min, max) pair "
                         f"with 40 <= min <= max <= 3000 m, got {length!r}")
    cfg["route_length_m"] = (float(lo), float(hi))
    nc = cfg["n_corners"]
    if isinstance(nc, bool) or not isinstance(nc, (int, np.integer)) or not 3 <= nc <= 20:
        raise ValueError(f"world_kwargs['n_corners'] must be an integer in [3, 20], got {nc!r}")
    for key, top in (("tree_density", 60.0), ("near_fraction", 1.0), ("clutter_per_100m", MAX_CLUTTER_PER_100M)):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= top:
            raise ValueError(f"world_kwargs[{key!r}] must be a number in [0, {top}], got {v!r}")
    return cfg


def max_trees(difficulty: int = 0, world_kwargs: dict | None = None) -> int:
    """An upper bound of the number of trees of any world of these settings (a geom pool size)."""
    cfg = world_settings(difficulty, world_kwargs)
    return _tree_counts(cfg, 1.05 * cfg["route_length_m"][1])[2]


def max_clutter(difficulty: int = 0, world_kwargs: dict | None = None) -> int:
    """An upper bound of the number of clutter objects of any world of these settings (the size of
    each of the two clutter pools, boxes and bushes); 0 without clutter."""
    cfg = world_settings(difficulty, world_kwargs)
    return _clutter_count(cfg, 1.05 * cfg["route_length_m"][1])


def _clutter_count(cfg, length):
    return int(round(length * cfg["clutter_per_100m"] / 100.0))


def _tree_counts(cfg, length):
    n = int(round(length * cfg["tree_density"] / 100.0))
    near = int(round(n * cfg["near_fraction"]))
    return near, n - near, n


def _loop_corners(rng, n):
    for _ in range(100):
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) >= 0.5 * 2 * np.pi / n:
            break
    rad = rng.uniform(0.6, 1.0, n)
    poly = np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    mid = 0.5 * (poly[0] + poly[1])
    return np.vstack([mid, poly[1:], poly[0], mid])


def _open_corners(rng, n):
    pts, hd = [np.zeros(2)], 0.0
    for i in range(n + 1):
        if i:
            hd += rng.uniform(0.5, 1.3) * rng.choice((-1.0, 1.0))
        pts.append(pts[-1] + rng.uniform(0.6, 1.4) * np.array([math.cos(hd), math.sin(hd)]))
    return np.array(pts)


def _route_of_length(corners, target):
    """The rounded route of the corner polyline scaled to be ``target`` long.

    Rounding a corner of turn angle phi with radius R shortens the polyline by 2 R tan(phi / 2)
    - R phi, whatever the scale, so the scale follows in closed form."""
    P = np.asarray(corners, dtype=float)
    d = np.diff(P, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    u1, u2 = d[:-1] / seg[:-1, None], d[1:] / seg[1:, None]
    phi = np.abs(np.arctan2(u1[:, 0] * u2[:, 1] - u1[:, 1] * u2[:, 0], np.einsum("ij,ij->i", u1, u2)))
    R = CORNER_RADIUS_M
    shortening = float(np.sum(2 * R * np.tan(phi / 2) - R * phi))
    return rounded_route(P * ((target + shortening) / float(seg.sum())))


def _has_loops(wp) -> bool:
    """An open route passes within 30 m of itself more than 80 m of arc length later."""
    cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(wp, axis=0).T))]
    s = np.arange(0.0, cum[-1], 2.0)
    d = np.c_[np.interp(s, cum, wp[:, 0]), np.interp(s, cum, wp[:, 1])]
    far = np.abs(np.arange(len(d))[:, None] - np.arange(len(d))[None]) > 40
    dd = np.hypot(*(d[:, None] - d[None]).transpose(2, 0, 1))
    return bool(np.any(dd[far] < 30.0))


def _segment_distance(p, a, ab, ab2, block=512):
    """Exact distance from each point (C, 2) to the polyline of segments a + t ab, t in [0, 1]."""
    out = np.empty(len(p))
    for i in range(0, len(p), block):
        q = p[i:i + block, None, :] - a[None]
        t = np.clip((q[..., 0] * ab[:, 0] + q[..., 1] * ab[:, 1]) / ab2, 0.0, 1.0)
        dx = q[..., 0] - t * ab[:, 0]
        dy = q[..., 1] - t * ab[:, 1]
        out[i:i + block] = np.sqrt(np.min(dx * dx + dy * dy, axis=1))
    return out


def _place_band(poly, n, rng, lo_of_r, hi_of_r, tries=4):
    """Candidate trees stratified along the polyline ``poly``: slot j in arc length
    [j, j + 1) L / n, a random side, centre offset in [lo_of_r(r), hi_of_r(r)] from the local
    segment; ``tries`` candidates per slot, flagged ok when at least lo_of_r(r) from every part
    of the route (exact segment distance, computed for a slot's next candidate only while its
    earlier ones failed)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    cum = np.r_[0.0, np.cumsum(np.sqrt(ab2))]
    m = n * tries
    sj = (np.repeat(np.arange(n), tries) + rng.random(m)) * cum[-1] / n
    j = np.clip(np.searchsorted(cum, sj, side="right") - 1, 0, len(a) - 1)
    t = (sj - cum[j]) / np.sqrt(ab2[j])
    r = rng.uniform(*TREE_RADIUS_RANGE_M, m)
    side = rng.choice((-1.0, 1.0), m)
    lo, hi = lo_of_r(r), hi_of_r(r)
    off = lo + rng.random(m) * (hi - lo)
    u = ab[j] / np.sqrt(ab2[j])[:, None]
    p = (a[j] + t[:, None] * ab[j] + (side * off)[:, None] * np.c_[-u[:, 1], u[:, 0]]).reshape(n, tries, 2)
    lo = lo.reshape(n, tries)
    ok = np.zeros((n, tries), dtype=bool)
    todo = np.arange(n)
    for k in range(tries):
        if not len(todo):
            break
        ok[todo, k] = _segment_distance(p[todo, k], a, ab, ab2) >= lo[todo, k] - 1e-9
        todo = todo[~ok[todo, k]]
    ok[todo] = False
    return p, r.reshape(n, tries), ok


def random_world(seed: int, difficulty: int = 0, world_kwargs: dict | None = None,
                 name: str | None = None) -> Scenario:
    """A procedural world (route and forest) of a difficulty level, fully determined by ``seed``.

    Levels (:data:`DIFFICULTY_LEVELS`; ``world_kwargs`` override ``kind``, ``route_length_m``
    (a length or a (min, max) range), ``n_corners``, ``tree_density`` (trees per 100 m of route)
    and ``near_fraction`` (the share of them 1.5-2.5 m from the route), and add
    ``clutter_per_100m`` (default 0) non-tree objects, :func:`models.clutter.place_clutter`,
    drawn after the trees so that a seed's route and forest do not depend on it):

    ===== ======= ============ ======= ============================== =============== =========
    level route   length (m)   corners trees                          sigma_theta = G speed
    ===== ======= ============ ======= ============================== =============== =========
    0     open    100-150      4       10 / 100 m, surface >= 4 m     2 deg           2 m/s
    1     loop    300-400      6       30 / 100 m: 2/3 centre 1.5-2.5 2 deg           2 m/s
                                       m, 1/3 surface >= 4 m
    2     loop    300-400      6       as level 1                     5 deg           3 m/s
    ===== ======= ============ ======= ============================== =============== =========

    Construction: random corner points (an open meander that never comes back within 30 m of
    itself, or a star-shaped polygon closed at the middle of its first edge), scaled so that
    the route rounded with 10 m arcs (:func:`rounded_route`) has a length drawn uniformly in the
    range; then trees stratified along the route (one per slice of arc length, random side),
    each clear of every part of the route and of the :data:`START_TAIL_M` behind the start,
    and at least :data:`TREE_SPACING_M` from the others (a slot whose candidates all fail stays
    empty, so a world may have a few trees fewer than the density says). Valid by construction:
    no tree is closer to the route than its band allows, so the route is clear and the car at
    the start pose touches nothing.
    """
    cfg = world_settings(difficulty, world_kwargs)
    rng = np.random.default_rng(seed)
    for _attempt in range(50):
        target = rng.uniform(*cfg["route_length_m"])
        try:
            if cfg["kind"] == "loop":
                wp = _route_of_length(_loop_corners(rng, cfg["n_corners"]), target)
            else:
                wp = _route_of_length(_open_corners(rng, cfg["n_corners"]), target)
                if _has_loops(wp):
                    continue
        except ValueError:  # a corner too sharp for the arcs
            continue
        break
    else:  # the settings, not the seed: e.g. 40 m with level 0's 4 corners fails for 88 of 100 seeds
        raise ValueError(f"random_world(seed={seed}, difficulty={difficulty}): no {cfg['kind']} route of "
                         f"route_length_m {cfg['route_length_m']} with n_corners {cfg['n_corners']} in 50 draws "
                         "(the corners' 10 m arcs do not fit); give world_kwargs a longer route_length_m or "
                         "another n_corners")
    d0 = wp[1] - wp[0]
    theta0 = math.atan2(d0[1], d0[0])
    u = np.array([math.cos(theta0), math.sin(theta0)])
    poly = np.vstack([wp[0] - START_TAIL_M * u, wp])  # the route and the start tail
    length = float(np.sum(np.hypot(*np.diff(wp, axis=0).T)))
    n_near, n_far, _ = _tree_counts(cfg, length)
    g_lo, g_hi = cfg["near_gap_m"]
    clear = cfg["far_clearance_m"]
    bands = [_place_band(poly, n_near, rng, lambda r: np.full_like(r, g_lo),
                         lambda r: np.full_like(r, g_hi)),
             _place_band(poly, n_far, rng, lambda r: clear + r,
                         lambda r: np.full_like(r, FAR_MAX_OFFSET_M))]
    trees = np.empty((n_near + n_far, 2))
    radii = np.empty(n_near + n_far)
    count = 0
    s2, cell = TREE_SPACING_M ** 2, TREE_SPACING_M
    grid: dict = {}  # cell -> trees in it, so each spacing check looks at 9 cells only
    for cand, rad, ok in bands:
        pts, oks = cand.tolist(), ok.tolist()
        for j in range(cand.shape[0]):
            for t in range(cand.shape[1]):
                if not oks[j][t]:
                    continue
                x, y = pts[j][t]
                cx, cy = int(math.floor(x / cell)), int(math.floor(y / cell))
                if any((x - xo) ** 2 + (y - yo) ** 2 < s2
                       for gx in (cx - 1, cx, cx + 1) for gy in (cy - 1, cy, cy + 1)
                       for xo, yo in grid.get((gx, gy), ())):
                    continue
                grid.setdefault((cx, cy), []).append((x, y))
                trees[count], radii[count] = (x, y), rad[j, t]
                count += 1
                break
    start = np.array([wp[0, 0], wp[0, 1], theta0])
    n_clutter = _clutter_count(cfg, length)
    clutter = None
    if n_clutter:  # drawn after the trees: the route and forest of a seed are the same without it
        clutter = place_clutter(poly, trees[:count], radii[:count], n_clutter, rng)
    return Scenario(name=name or f"random_d{difficulty}_{seed}", waypoints=wp, landmarks=trees[:count],
                    landmark_radii=radii[:count], start_pose=start, seed=int(seed),
                    description=f"random world, difficulty {difficulty}, seed {seed}: "
                                f"{DIFFICULTY_LEVELS[difficulty]['summary']}"
                                + (f", {n_clutter} clutter objects" if n_clutter else ""),
                    clutter=clutter)
