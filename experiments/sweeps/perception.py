"""The perception cells of the sweeps: unknown ids, and landmarks from the lidar.

A cell of the ``perception`` preset (:mod:`experiments.sweeps.presets`) has a landmark source
and an association mode:

``oracle`` + known ids
    the ordinary replay (:func:`experiments.sweeps.tasks.replay_task`);
``oracle`` + unknown ids
    the same noisy log (same seed, same numbers), the filter with ``known_association=False``
    (gated nearest neighbour on the NIS, Bailey's gates);
``lidar`` + unknown ids
    the same odometry and compass noise, the detections from the tree extractor on the noisy
    recorded scans (:func:`lmkf.perception.logs.lidar_log`), the filter assuming the detection
    noise measured for the extractor (:func:`lmkf.perception.lidar_detection_sigmas`).

Every run is wrapped in :class:`lmkf.perception.audit.AuditedEstimator`; its row adds
``misassociation_rate``, ``false_fused`` (false detections fused into a mapped landmark) and
``map_to_true`` (landmarks in the map / true landmarks detected at least once). The clean
scans of a log are recorded once beside it (``<log dir>/scans/<log>.npz``) by driving the same route
again with the lidar on; the true poses are checked equal to the log's, so the runs stay
paired with the oracle ones.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

_SCANS: dict[str, tuple] = {}


def scans_path(log_path) -> Path:
    """``<log dir>/scans/<log name>.npz`` (a folder of its own: the log cache globs its .npz)."""
    p = Path(log_path)
    return p.parent / "scans" / p.name


def record_scans(log, scenario: str, speed_mps: float, wheelbase_m: float = 1.0):
    """(scan_steps, scans): drive the log's route again (waypoint follower on the true pose, the
    recording of :func:`experiments.sweeps.logs.record`) with the lidar on, keep the clean scan
    of every observation epoch, and check the true poses against the log's."""
    from agents.waypoint_follower import WaypointFollower
    from envs.car_sensors import CarSensorsEnv
    from experiments.sweeps.logs import RECORD_NOISE
    import models

    scn = models.load_scenario(scenario)
    driver = WaypointFollower(scn.waypoints, speed_mps)
    env = CarSensorsEnv(scenario, RECORD_NOISE, wheelbase_m=wheelbase_m, lidar=True, max_detections=256)
    _, info = env.reset(seed=0)
    obs_steps = set(np.asarray(log.obs_steps).tolist())
    steps, scans = [], []
    try:
        for k in range(log.n_steps):
            rd = env.clean_readings
            if not np.allclose(rd.pose, log.true_pose[k], atol=1e-9, rtol=0):
                raise RuntimeError(f"re-driving {scenario!r} at {speed_mps} m/s departs from the log at step {k}")
            if k in obs_steps:
                steps.append(k)
                scans.append(rd.scan.copy())
            if k + 1 >= log.n_steps:
                break
            a = driver.act(info["true_pose"], env.dt)
            _, _, _, _, info = env.step(np.asarray(a, dtype=float))
    finally:
        env.close()
    return np.array(steps, dtype=np.int64), np.array(scans, dtype=float)


def get_scans(log_path, log, scenario: str, speed_mps: float, wheelbase_m: float = 1.0):
    """The cached clean scans of a log (recorded beside it on first use)."""
    p = scans_path(log_path)
    if not p.exists():
        t0 = time.perf_counter()
        steps, scans = record_scans(log, scenario, speed_mps, wheelbase_m)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = os.fspath(p) + ".tmp.npz"
        np.savez_compressed(tmp, scan_steps=steps, scans=scans, record_seconds=time.perf_counter() - t0)
        os.replace(tmp, p)
    return load_scans(p)


def load_scans(path):
    key = os.fspath(path)
    if key not in _SCANS:
        with np.load(key) as f:
            _SCANS[key] = (f["scan_steps"], f["scans"])
    return _SCANS[key]


def perception_task(log, task, log_ref) -> dict:
    """One run of a perception cell (see the module docstring): a row of metrics."""
    from experiments.sweeps.tasks import run_spec
    from lmkf.perception import lidar_detection_sigmas
    from lmkf.perception.audit import AuditedEstimator
    from lmkf.perception.logs import lidar_log
    from lmkf.replay import build_estimator, replay

    base, overrides = run_spec(task)
    t0 = time.perf_counter()
    noisy = log.with_noise(task.noise, int(task.seed))
    overrides = dict(overrides, known_association=bool(task.known_association))
    if task.landmarks == "lidar":
        steps, scans = load_scans(scans_path(log_ref))
        noisy = lidar_log(noisy, steps, scans, task.noise, int(task.seed))
        overrides.update(lidar_detection_sigmas(task.noise))
    est = AuditedEstimator(build_estimator(base, noisy, task.noise, overrides))
    result = replay(noisy, est)
    runtime = time.perf_counter() - t0
    metrics = dict(result.summary())
    metrics["max_error_m"] = metrics.get("mae_position_m")
    seen = np.unique(noisy.det_id[noisy.det_id >= 0]).shape[0]
    metrics.update(misassociation_rate=est.misassociation_rate, false_fused=float(est.audit["false_fused"]),
                   attributed=float(est.audit["attributed"]), true_seen=float(seen),
                   map_to_true=float(result.metrics["landmarks"]) / seen if seen else float("nan"),
                   detections=float(noisy.det_id.shape[0]),
                   false_detections=float(np.sum(noisy.det_id < 0)))
    return dict(metrics=metrics, runtime_s=runtime)
