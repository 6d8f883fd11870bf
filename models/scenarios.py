"""Scenarios: a route (waypoints), landmarks ("trees") with trunk radii, and a start pose.

The paper's two test paths (Bahreinian et al., Section 3) are stored as data files in
``models/scenarios/`` and loaded by :func:`load_scenario`:

* ``closed_loop``: four closed loops (a clover of rounded squares through the start at the
  origin) inside a 200 m x 200 m area, 1350 m long, 139 landmarks;
* ``open_loop``: a meander with no loops, 577 m long, 63 landmarks.

The files were written by ``python -m lmkf_gym.models.make_scenarios`` (seeded, reproducible)
with :func:`models.scenario_construction.paper_scenario`; ``random_scenario`` there makes new
ones with the same construction, and :mod:`models.random_worlds` the navigation task's worlds by
difficulty. This module is the format: the :class:`Scenario`, its checks and its JSON files.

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
import os
import re
from dataclasses import dataclass, field

import numpy as np

from lmkf_gym.models.clutter import clutter_problem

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
