"""Sensor logs whose landmark detections come from recorded lidar scans (pure numpy).

A recorded run keeps its noise-free scans (one per observation epoch, ``scans[j]`` taken at
step ``scan_steps[j]``). For a seed, :func:`lidar_log` draws the scan noise of
:func:`envs.sensor_noise.noisy_scan`, runs the tree extractor on each scan and puts its detections
(range, bearing of the fitted centres) in place of the oracle's in a log whose odometry and
compass noise were drawn by :func:`envs.sensor_noise.with_noise` with the same seed: the
controls are then exactly those of the oracle runs of that seed (paired runs), only the
landmark detections differ. The scan noise comes from its own stream,
``numpy.random.default_rng([seed, SCAN_STREAM])``.

Each detection's ``det_id`` is the true trunk it comes from (within 0.5 m, else -1), for the
evaluation only: a filter run on such a log must use ``known_association=False``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import noisy_scan
from lmkf_gym.lmkf.perception.trees import TreeExtractor, TreeExtractorConfig
from lmkf_gym.lmkf.perception.truth import match_to_truth

#: second word of the scan-noise generator's seed
SCAN_STREAM = 13


def lidar_log(noisy_log, scan_steps, scans, noise: NoiseConfig, seed: int, *, extractor=None,
              truth_gate_m: float = 0.5):
    """``noisy_log`` (a :class:`lmkf.log.SensorLog` after ``with_noise(noise, seed)``) with its
    detections replaced by the extractor's on the noisy scans (see the module docstring).

    ``scan_steps`` (E,) and ``scans`` (E, B) are the recorded clean scans; every observation
    epoch of ``noisy_log`` must have one. Returns a new SensorLog.
    """
    scan_steps = np.asarray(scan_steps, dtype=np.int64)
    scans = np.asarray(scans, dtype=float)
    if scans.ndim != 2 or scans.shape[0] != scan_steps.shape[0]:
        raise ValueError(f"scans must be (E, beams) with one row per scan step, got {scans.shape} "
                         f"for {scan_steps.shape[0]} steps")
    index = {int(k): j for j, k in enumerate(scan_steps.tolist())}
    missing = [int(k) for k in noisy_log.obs_steps if int(k) not in index]
    if missing:
        raise ValueError(f"no recorded scan for observation steps {missing[:5]} of the log")
    if extractor is None:
        extractor = TreeExtractor(TreeExtractorConfig.from_noise(noise, n_beams=scans.shape[1]))
    rng = np.random.default_rng([int(seed), SCAN_STREAM])
    rows = [index[int(k)] for k in noisy_log.obs_steps]
    noisy = noisy_scan(scans[rows], noise, rng)
    steps, ranges, bearings, ids = [], [], [], []
    for k, s in zip(noisy_log.obs_steps.tolist(), noisy):
        det = extractor(s)
        steps.append(np.full(len(det), k, dtype=np.int64))
        ranges.append(det.ranges)
        bearings.append(det.bearings)
        ids.append(match_to_truth(det.ranges, det.bearings, noisy_log.true_pose[k], noisy_log.landmarks,
                                  truth_gate_m))
    cat = lambda xs, dtype: np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype=dtype)  # noqa: E731
    meta = dict(noisy_log.meta)
    meta["landmark_source"] = "lidar"
    return dataclasses.replace(noisy_log, det_step=cat(steps, np.int64), det_range=cat(ranges, float),
                               det_bearing=cat(bearings, float), det_id=cat(ids, np.int64), meta=meta)
