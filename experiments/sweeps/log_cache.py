"""Physics logs of the sweeps: one recorded run per (source, scenario, speed, wheelbase), cached.

The paper's runs follow a fixed route: the true path does not depend on the estimator, so one
physics run per path and speed serves every estimator and every noise seed
(:func:`envs.sensor_noise.with_noise` draws the noise at replay). Logs are recorded once,
noise-free, by the waypoint follower (``agents.WaypointFollower``) driving on ground truth, and
cached as ``.npz`` under ``out/logs/`` with a file name keyed by a hash of the source, scenario,
speed, wheelbase and the *code version* (the last git commit of the files that make the log),
so a committed change of the simulator re-records it (``--pin-logs`` keeps the newest cached
recording instead, so that all presets of one study share their logs).

Sources
-------
``mujoco``
    the MuJoCo car (``envs.record_log``): wheel-encoder speed, steering-joint angle, magnetometer
    heading, ray-cast detections (occlusion included).
``kinematic``
    Bailey's kinematic simulator (``envs.kinematic.simulate_log``, eq. 1 exactly, no occlusion)
    on the same scenario: the paper's own simulation setting.
``tiny``
    a 30 m x 20 m loop with 12 landmarks on the kinematic simulator, for fast tests.

The results store keys configurations by the *digest of the log's contents*
(:func:`log_digest`), not by the code version: a re-recorded log that comes out identical
keeps its results; one that differs gets new rows.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig

SOURCES = ("mujoco", "kinematic", "tiny")
ROOT = Path(__file__).resolve().parents[2]  # the checkout (this file is experiments/sweeps/log_cache.py)

# files whose contents define each source's logs (the code version)
_CODE = {
    "mujoco": ("envs", "models", "agents/waypoint_follower.py", "lmkf/log.py", "lmkf/noise.py"),
    "kinematic": ("models", "agents/waypoint_follower.py", "envs/kinematic.py", "envs/sensor_noise.py",
                  "lmkf/vehicle.py", "lmkf/log.py", "lmkf/noise.py"),
    "tiny": ("agents/waypoint_follower.py", "envs/kinematic.py", "envs/sensor_noise.py", "lmkf/vehicle.py",
             "lmkf/log.py", "lmkf/noise.py", "experiments/sweeps/log_cache.py"),
}

# the recorded geometry: noise-free, Table 1 sensing limits and timing
RECORD_NOISE = NoiseConfig.noiseless()

TINY_WAYPOINTS = np.array([[0, 0], [20, 0], [30, 10], [20, 20], [0, 20], [-10, 10], [0, 0]], float)
TINY_LANDMARKS = np.array([[5, -6], [15, -6], [28, -2], [38, 10], [28, 22], [15, 26], [5, 26],
                           [-8, 22], [-18, 10], [-8, -2], [10, 10], [20, 10]], float)


@dataclass(frozen=True)
class LogKey:
    """What defines a recorded log."""

    source: str
    scenario: str
    speed_mps: float
    wheelbase_m: float = 1.0

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"unknown log source {self.source!r}; valid choices: {', '.join(SOURCES)}")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"speed_mps must be > 0, got {self.speed_mps!r}")
        if not (math.isfinite(self.wheelbase_m) and self.wheelbase_m > 0):
            raise ValueError(f"wheelbase_m must be > 0, got {self.wheelbase_m!r}")


def code_version(source: str) -> str:
    """Version of the code that makes logs of ``source``: the last git commit touching its files
    (uncommitted edits do not count), or a hash of the files outside a git checkout."""
    paths = [rel for rel in _CODE[source] if (ROOT / rel).exists()]
    try:
        out = subprocess.run(["git", "log", "-1", "--format=%h", "--", *paths], cwd=ROOT, capture_output=True,
                             text=True, timeout=10)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    h = hashlib.sha256()
    for rel in paths:
        p = ROOT / rel
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".xml", ".json") and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def log_digest(log: SensorLog) -> str:
    """Digest (16 hex digits) of a log's contents: every array and the wheelbase."""
    h = hashlib.sha256()
    for name in ("t", "dt", "true_pose", "speed", "steering", "heading", "obs_steps", "det_step",
                 "det_range", "det_bearing", "det_id", "landmarks"):
        a = np.ascontiguousarray(getattr(log, name))
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    h.update(json.dumps([log.wheelbase_m, list(log.sensor_offset_m)]).encode())
    return h.hexdigest()[:16]


def scenario_id(scenario: str) -> str:
    """How a sweep names a path: a stored scenario by its name, a scenario .json file by its
    absolute path (so the workers load it from any directory; the configurations key it by its
    file name and contents, :func:`experiments.sweeps.tasks.config_hash`)."""
    return os.path.abspath(scenario) if str(scenario).endswith(".json") else scenario


def scenario_shown(scenario: str) -> str:
    """How reports and row exports write a path: a scenario .json file stored by its absolute
    path (:func:`scenario_id`) relative to the current directory when it lies below it (e.g.
    ``docs/results/scenarios/cluttered_1.json`` from the checkout's root), so an export does not
    carry the machine's directories; anything else as it is."""
    s = str(scenario)
    if s.endswith(".json") and os.path.isabs(s):
        rel = os.path.relpath(s)
        if not rel.startswith(os.pardir):
            return rel
    return s


def scenario_label(scenario: str) -> str:
    """The scenario in a log's file name: its name, or for a .json file its name without the
    suffix and a digest of its contents (a changed file is another recording, also under --pin-logs)."""
    if not str(scenario).endswith(".json"):
        return scenario
    digest = hashlib.sha256(Path(scenario).read_bytes()).hexdigest()[:10]
    return f"{Path(scenario).stem}-{digest}"


def _stem(key: LogKey) -> str:
    return f"{key.source}-{scenario_label(key.scenario)}-v{key.speed_mps:g}-D{key.wheelbase_m:g}"


def log_path(key: LogKey, log_dir, version: str | None = None) -> Path:
    version = code_version(key.source) if version is None else version
    # a stored scenario's label is its name: the same hashes as before JSON worlds
    ident = json.dumps([key.source, scenario_label(key.scenario), key.speed_mps, key.wheelbase_m, version])
    h = hashlib.sha256(ident.encode()).hexdigest()[:12]
    return Path(log_dir) / f"{_stem(key)}-{h}.npz"


def newest_cached(key: LogKey, log_dir) -> Path | None:
    """The most recently written cached log of ``key`` of any code version (None if none)."""
    files = sorted(Path(log_dir).glob(f"{_stem(key)}-*.npz"), key=lambda f: f.stat().st_mtime)
    return files[-1] if files else None


def cached_logs(key: LogKey, log_dir) -> list[Path]:
    """Every cached log of ``key`` in ``log_dir``, of any code version or recording (by file name).

    A study's log directory may hold several recordings of one path and speed (e.g. the
    committed ``docs/results/logs/``: the logs each committed row export was made on)."""
    return sorted(Path(log_dir).glob(f"{_stem(key)}-*.npz"))


def check_scenario(source: str, scenario: str) -> None:
    """ValueError if ``scenario`` is not available for ``source`` (before any work starts)."""
    if source == "tiny":
        return
    # deferred: loads mujoco, kept out of the command's parser
    import lmkf_gym.models as models
    if str(scenario).endswith(".json"):
        models.load_scenario(scenario)   # ScenarioFormatError (a ValueError) naming the file
    elif scenario not in models.SCENARIO_NAMES:
        raise ValueError(f"unknown scenario {scenario!r}; valid choices: {', '.join(models.SCENARIO_NAMES)}")


def record(key: LogKey) -> SensorLog:
    """Record the noise-free log of ``key`` (physics once); see the module docstring."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs.kinematic import simulate_log
    if key.source == "tiny":
        driver = WaypointFollower(TINY_WAYPOINTS, key.speed_mps)
        n_max = int(3 * 120.0 / key.speed_mps / RECORD_NOISE.control_period_s)
        return simulate_log(TINY_LANDMARKS, driver, n_max, noise=RECORD_NOISE, wheelbase_m=key.wheelbase_m,
                            name="tiny")
    # deferred: loads mujoco, kept out of the command's parser
    import lmkf_gym.models as models
    scn = models.load_scenario(key.scenario)
    driver = WaypointFollower(scn.waypoints, key.speed_mps)
    if key.source == "kinematic":
        n_max = int(2 * scn.path_length / key.speed_mps / RECORD_NOISE.control_period_s) + 100
        log = simulate_log(scn.landmarks, driver, n_max, start_pose=scn.start_pose, noise=RECORD_NOISE,
                           wheelbase_m=key.wheelbase_m, name=key.scenario)
    else:
        # deferred: loads gymnasium, mujoco, kept out of the command's parser
        import lmkf_gym.envs as envs
        log = envs.record_log(key.scenario, driver, speed_mps=key.speed_mps, noise=RECORD_NOISE,
                              wheelbase_m=key.wheelbase_m)
    if not getattr(driver, "done", True):
        raise RuntimeError(f"the waypoint follower did not finish the route of {key.scenario!r} at "
                           f"{key.speed_mps} m/s ({log.n_steps} steps recorded)")
    return log


def get_log(key: LogKey, log_dir, *, record_fn=record, pin: bool = False) -> tuple[Path, SensorLog, bool]:
    """The cached log of ``key`` (recorded and saved on first use): (path, log, recorded now).

    ``pin``: reuse the newest cached log of ``key`` even if the code changed since (a study
    keeps one recording for all its presets; ``meta["code_version"]`` says which code made it).
    ``log.meta["record_seconds"]`` is the wall time the recording took (physics and sensors).
    """
    if pin:
        old = newest_cached(key, log_dir)
        if old is not None:
            return old, SensorLog.load(old), False
    version = code_version(key.source)
    path = log_path(key, log_dir, version)
    if path.exists():
        return path, SensorLog.load(path), False
    t0 = time.perf_counter()
    log = record_fn(key)
    log.meta["record_seconds"] = time.perf_counter() - t0
    log.meta["log_key"] = [key.source, key.scenario, key.speed_mps, key.wheelbase_m]
    log.meta["code_version"] = version
    path.parent.mkdir(parents=True, exist_ok=True)
    log.save(path)
    return path, SensorLog.load(path), True  # what workers will read, bit for bit


_WORKER_CACHE: dict[str, SensorLog] = {}


def load_cached(path) -> SensorLog:
    """Load a log once per process (the sweep's workers call this for every task)."""
    p = os.fspath(path)
    log = _WORKER_CACHE.get(p)
    if log is None:
        log = _WORKER_CACHE[p] = SensorLog.load(p)
    return log
