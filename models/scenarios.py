"""Scenarios: a route (waypoints), landmarks ("trees") with trunk radii, and a start pose.

The paper's two test paths (Bahreinian et al., Section 3) are stored as data files in
``models/scenarios/`` and loaded by :func:`load_scenario`:

* ``closed_loop``: four closed loops (a clover of rounded squares through the start at the
  origin) inside a 200 m x 200 m area, 1350 m long, 139 landmarks;
* ``open_loop``: a meander with no loops, 577 m long, 63 landmarks.

The files were written by ``python -m models.make_scenarios`` (seeded, reproducible).
:func:`random_scenario` makes new ones with the same construction.

Construction: a polyline of corner points is rounded with circular arcs (radius 10 m, so the
bicycle angle needed is atan(D / R) = 5.7 deg for D = 1 m, 15.8 deg for D = 2.83 m, well inside
the 30 deg limit and reachable at 20 deg/s at 3 m/s) and sampled into waypoints (every 2 m on
straights, every ~1.5 m on arcs). Landmarks are placed by stratified sampling along the route:
one per slice of arc length, on a random side, 4 m + radius to 14 m from the route, never
closer than 4 m + radius to any part of the route and 5 m to another landmark.

JSON file format::

    {"name": str, "description": str, "seed": int,  # >= 0, or -1 (unknown)
     "start_pose": [x, y, theta],            # of the reference point (front-axle centre)
     "waypoints": [[x, y], ...],             # waypoints[0] is the start position; >= 1 m long
     "landmarks": [[x, y], ...],             # row index = landmark id
     "landmark_radii": [r, ...],             # trunk radius of each landmark (m)
     "clutter": [[kind, x, y, yaw, a, b], ...]}  # optional: boxes, walls, bushes (models.clutter)

A scenario file is data from others: nothing in it is run or written into MJCF text
(:func:`models.world.world_spec` sets every value through ``mujoco.MjSpec``). ``name`` takes
1-100 characters of :data:`NAME_CHARS` (letters, digits and ``_ - . + ( ) [ ]``). Sizes are
capped (:data:`MAX_LANDMARKS`, :data:`MAX_WAYPOINTS`, :data:`MAX_CLUTTER`, a file of at most
:data:`MAX_FILE_BYTES`): the largest procedural world has ~1,900 trees and 630 clutter objects;
a model of 10,000 trees took 1.1 s to build here (2e5 trees took 53 s and 1.8 GB).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from lmkf_gym.models.clutter import clutter_problem, place_clutter
from lmkf_gym.models.routes import CORNER_RADIUS_M, densify, distance_to_polyline, rounded_route

SCENARIO_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scenarios")

#: names of the stored scenarios
SCENARIO_NAMES = ("closed_loop", "open_loop")

#: shortest route a scenario may have (the waypoint-switch radius, Bailey's AT_WAYPOINT)
MIN_ROUTE_LENGTH_M = 1.0


#: the characters a scenario name may have (it names files, log entries and the MuJoCo model)
NAME_CHARS = "A-Za-z0-9_.+()[]-"
_NAME_RE = re.compile(r"[A-Za-z0-9_.+()\[\]-]{1,100}")
#: size caps of a scenario (see the module docstring)
MAX_LANDMARKS = 10_000
MAX_WAYPOINTS = 100_000
MAX_CLUTTER = 10_000
MAX_FILE_BYTES = 16 * 1024 * 1024


def name_problem(name) -> str | None:
    """What is wrong with a scenario name, or None (1-100 characters of :data:`NAME_CHARS`)."""
    if not isinstance(name, str):
        return f"name must be a string, got {type(name).__name__}"
    if not _NAME_RE.fullmatch(name):
        return (f"name must be 1-100 characters of letters, digits and _ - . + ( ) [ ], "
                f"got {name[:120]!r}")
    return None


class ScenarioFormatError(ValueError):
    """A scenario file is malformed; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class Scenario:
    """A route with landmarks (SI units).

    Attributes
    ----------
    name : scenario name.
    waypoints : (N, 2) route points in driving order; ``waypoints[0]`` is the start position.
    landmarks : (L, 2) landmark (tree centre) positions; the row index is the landmark id.
    landmark_radii : (L,) trunk radii (m).
    start_pose : (3,) start pose [x, y, theta] of the reference point (front-axle centre).
    description : free text.
    seed : seed the generator used (or -1).
    clutter : (K, 6) non-tree objects ``[kind, x, y, yaw, a, b]`` (:mod:`models.clutter`);
        empty by default.
    """

    name: str
    waypoints: np.ndarray
    landmarks: np.ndarray
    landmark_radii: np.ndarray
    start_pose: np.ndarray
    description: str = ""
    seed: int = -1
    clutter: np.ndarray | None = None
    _length: float = field(init=False, repr=False)

    def __post_init__(self):
        problem = name_problem(self.name)
        if problem:
            raise ValueError(f"invalid Scenario: {problem}")
        wp = np.array(self.waypoints, dtype=float)
        lm = np.array(self.landmarks, dtype=float).reshape(-1, 2) if np.size(self.landmarks) else np.zeros((0, 2))
        rad = np.array(self.landmark_radii, dtype=float).reshape(-1)
        start = np.array(self.start_pose, dtype=float).reshape(-1)
        problem = _problem(wp, lm, rad, start)
        if problem:
            raise ValueError(f"invalid Scenario {self.name!r}: {problem}")
        if isinstance(self.seed, (bool, np.bool_)) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < -1:
            raise ValueError(f"invalid Scenario {self.name!r}: seed must be an integer >= 0 "
                             f"(or -1: unknown), got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        clutter = np.zeros((0, 6)) if self.clutter is None or np.size(self.clutter) == 0 \
            else np.array(self.clutter, dtype=float)
        problem = clutter_problem(clutter) or (
            f"clutter has {clutter.shape[0]} objects, more than MAX_CLUTTER = {MAX_CLUTTER}"
            if clutter.shape[0] > MAX_CLUTTER else None)
        if problem:
            raise ValueError(f"invalid Scenario {self.name!r}: {problem}")
        for name, value in (("waypoints", wp), ("landmarks", lm), ("landmark_radii", rad),
                            ("start_pose", start), ("clutter", clutter)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_length", float(np.sum(np.hypot(*np.diff(wp, axis=0).T))))

    @property
    def path_length(self) -> float:
        """Length of the route: the polyline through the waypoints (m)."""
        return self._length

    @property
    def n_landmarks(self) -> int:
        return int(self.landmarks.shape[0])

    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the route and landmarks, widened by ``margin``."""
        pts = np.vstack([self.waypoints, self.landmarks]) if self.n_landmarks else self.waypoints
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def to_json(self) -> dict:
        r6 = lambda a: np.round(np.asarray(a, dtype=float), 6).tolist()  # noqa: E731
        out = {"name": self.name, "description": self.description, "seed": int(self.seed),
               "start_pose": r6(self.start_pose), "waypoints": r6(self.waypoints),
               "landmarks": r6(self.landmarks), "landmark_radii": r6(self.landmark_radii)}
        if self.clutter.shape[0]:
            out["clutter"] = r6(self.clutter)
        return out

    def save(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.to_json(), f, indent=None, separators=(",", ":"))
            f.write("\n")


def _problem(wp, lm, rad, start) -> str | None:
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
        return f"waypoints must be an (N, 2) array with N >= 2, got shape {wp.shape}"
    for name, a, cap in (("waypoints", wp, MAX_WAYPOINTS), ("landmarks", lm, MAX_LANDMARKS)):
        if a.shape[0] > cap:
            return f"{name} has {a.shape[0]} rows, more than MAX_{name.upper()} = {cap}"
    if lm.ndim != 2 or lm.shape[1] != 2:
        return f"landmarks must be an (L, 2) array, got shape {lm.shape}"
    if rad.shape != (lm.shape[0],):
        return f"landmark_radii has {rad.shape[0]} entries for {lm.shape[0]} landmarks"
    if start.shape != (3,):
        return f"start_pose must have 3 numbers [x, y, theta], got {start.shape[0]}"
    for name, a in (("waypoints", wp), ("landmarks", lm), ("landmark_radii", rad), ("start_pose", start)):
        if not np.all(np.isfinite(a)):
            return f"{name} contains NaN or inf"
    if np.any(rad <= 0):
        return "landmark_radii must all be > 0"
    length = float(np.sum(np.hypot(*np.diff(wp, axis=0).T)))
    if length < MIN_ROUTE_LENGTH_M:
        return (f"the route (waypoints) is {length:.3g} m long; it must be at least "
                f"{MIN_ROUTE_LENGTH_M} m (a degenerate route: the car would start at its goal)")
    return None


def _non_numbers(value) -> list:
    """The first leaf (in a list, else empty) of a nested JSON list that is not a number (a
    string, a bool, null, an object); numpy would coerce "1" and true to 1.0 silently."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, list):
            stack.extend(reversed(v))
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            return [v]
    return []


def _seed_of(path: str, data: dict) -> int:
    seed = data.get("seed", -1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < -1:
        raise ScenarioFormatError(f"{path}: seed must be an integer >= 0 (or -1: unknown), got {seed!r}")
    return seed


# -- loading -------------------------------------------------------------------------------
def scenario_path(name: str) -> str:
    return os.path.join(SCENARIO_DIR, f"{name}.json")


def load_scenario(name) -> Scenario:
    """Load a stored scenario by name (``closed_loop``, ``open_loop``) or a JSON file by path.

    Raises
    ------
    ValueError
        for an unknown name (the message lists the valid names).
    ScenarioFormatError
        (a ValueError) for a malformed file; the message names the file and the problem.
    """
    if isinstance(name, Scenario):
        return name
    if not isinstance(name, (str, os.PathLike)):
        raise ValueError(f"scenario must be one of {list(SCENARIO_NAMES)} or a path to a .json file, "
                         f"got {name!r}")
    name = os.fspath(name)
    if name in SCENARIO_NAMES:
        path = scenario_path(name)
    elif name.endswith(".json") and os.path.exists(name):
        path = name
    elif name.endswith(".json"):
        raise ScenarioFormatError(f"scenario file {name} does not exist (stored scenarios: "
                                  f"{list(SCENARIO_NAMES)})")
    else:
        raise ValueError(f"unknown scenario {name!r}; valid names: {list(SCENARIO_NAMES)} "
                         "(or a path to a scenario .json file)")
    return load_scenario_file(path)


def load_scenario_file(path) -> Scenario:
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ScenarioFormatError(f"{path}: larger than MAX_FILE_BYTES = {MAX_FILE_BYTES} bytes")
        data = json.loads(raw.decode("utf-8"))
    except json.JSONDecodeError as exc:
        raise ScenarioFormatError(f"{path}: not valid JSON ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioFormatError(f"{path}: not a text file ({exc})") from exc
    except RecursionError:  # json's decoder recurses once per nesting level
        raise ScenarioFormatError(f"{path}: nested too deeply to be a scenario") from None
    if not isinstance(data, dict):
        raise ScenarioFormatError(f"{path}: expected a JSON object, got {type(data).__name__}")
    missing = [k for k in ("waypoints", "landmarks", "landmark_radii", "start_pose") if k not in data]
    if missing:
        raise ScenarioFormatError(f"{path}: missing keys {missing}")
    for key in ("waypoints", "landmarks", "landmark_radii", "start_pose", "clutter"):
        for bad in _non_numbers(data.get(key) or []):
            raise ScenarioFormatError(f"{path}: {key} must hold JSON numbers only, got {bad!r} of type "
                                      f"{type(bad).__name__} (strings and booleans are not coerced)")
    try:
        arrays = {k: np.array(data[k], dtype=float) for k in
                  ("waypoints", "landmarks", "landmark_radii", "start_pose")}
    except (TypeError, ValueError) as exc:
        raise ScenarioFormatError(f"{path}: a field is not a numeric array ({exc})") from exc
    if arrays["landmarks"].size == 0:
        arrays["landmarks"] = arrays["landmarks"].reshape(0, 2)
    problem = _problem(arrays["waypoints"], arrays["landmarks"], arrays["landmark_radii"].reshape(-1),
                       arrays["start_pose"].reshape(-1))
    if problem:
        raise ScenarioFormatError(f"{path}: {problem}")
    name = data.get("name", os.path.splitext(os.path.basename(path))[0])
    problem = name_problem(name)
    if problem:
        raise ScenarioFormatError(f"{path}: {problem}")
    if not isinstance(data.get("description", ""), str):
        raise ScenarioFormatError(f"{path}: description must be a string, got {data['description']!r}")
    clutter = None
    if data.get("clutter") is not None:
        try:
            clutter = np.array(data["clutter"], dtype=float).reshape(-1, 6) if len(data["clutter"]) else None
        except (TypeError, ValueError) as exc:
            raise ScenarioFormatError(f"{path}: clutter must be a list of [kind, x, y, yaw, a, b] rows ({exc})") from exc
        problem = clutter_problem(clutter) if clutter is not None else None
        if problem is None and clutter is not None and clutter.shape[0] > MAX_CLUTTER:
            problem = f"clutter has {clutter.shape[0]} objects, more than MAX_CLUTTER = {MAX_CLUTTER}"
        if problem:
            raise ScenarioFormatError(f"{path}: {problem}")
    return Scenario(name=name, description=data.get("description", ""), seed=_seed_of(path, data),
                    clutter=clutter, **arrays)


# -- construction --------------------------------------------------------------------------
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


# -- procedural worlds by difficulty ------------------------------------------------------------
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
