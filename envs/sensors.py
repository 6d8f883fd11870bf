"""Exteroceptive sensors of the car: ray-cast landmark detection and an N-beam lidar.

Both cast rays from the ``ranging`` site (at the reference point, so the lever arm is (0, 0))
against the trees only (geom group 3, ``flg_static=1`` since trees are world geoms), with ONE
``mj_multiRay`` call per observation epoch.

Landmark detection (noise-free)
    For every landmark whose centre is within ``max_range_m`` of the sensor and whose bearing
    lies inside the forward field of view (|bearing| <= fov / 2, 180 deg by default), one ray is
    cast horizontally toward the landmark centre. The landmark is reported only when that ray
    first hits its own trunk (otherwise it is occluded by another tree). Then

        range   = ray hit distance + trunk radius      (= distance to the centre, exactly)
        bearing = atan2(l_y - s_y, l_x - s_x) - theta   (0 = forward, positive to the left)

    with theta the vehicle heading (true yaw). Detections are sorted by range. The bearing's
    atan2 is the C library's (``math.atan2``), so a recorded log is the same bit for bit on
    every x86-64 CPU (numpy's vectorised ``arctan2`` takes another kernel on AVX-512 CPUs).

Lidar
    ``n_beams`` rays evenly spread over ``fov_rad`` centred on the heading (default 361 beams
    over 180 deg, 0.5 deg apart, as the Victoria Park laser); beam i points at bearing
    -fov/2 + i fov/(n-1). A beam without a return within ``max_range_m`` reads ``max_range_m``.
    :meth:`Lidar.scan` is noise-free; :meth:`Lidar.noisy` adds the laser's noise model of
    :class:`lmkf.noise.NoiseConfig` (per-beam range noise of a SICK LMS-class laser, range
    quantisation, beam dropouts; :func:`envs.sensor_noise.noisy_scan`) from the caller's generator.
    The rays see every geom of the tree group: trunks and any clutter of the world.

Landmarks from the lidar (``landmark_source="lidar"``)
    :class:`LidarTreeDetector`: the noisy scan goes through the tree extractor of
    :mod:`lmkf.perception.trees` (the same code that runs on a recorded scan); detections have
    unknown ids. For evaluation, each is matched to the nearest true trunk centre within 0.5 m
    (:func:`lmkf.perception.match_to_truth`; -1: a false detection).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import noisy_scan
from lmkf_gym.lmkf.perception import TreeExtractor, TreeExtractorConfig, match_to_truth


class LandmarkSensor:
    """Range-bearing landmark detector by ray casting (see the module docstring)."""

    def __init__(self, physics, max_range_m: float = 25.0, fov_rad: float = math.pi):
        self.physics = physics
        self.max_range_m = float(max_range_m)
        self.half_fov = 0.5 * float(fov_rad)
        self._cutoff = self.max_range_m + 1.0
        n = max(physics.tree_slots, 1)
        self._geomid = np.empty(n, dtype=np.int32)
        self._dist = np.empty(n, dtype=float)
        self._vec = np.zeros((n, 3), dtype=float)
        self.set_world()

    def set_world(self) -> None:
        """Read the physics' current world (after :meth:`envs.CarPhysics.set_world`)."""
        ph = self.physics
        self.landmarks = np.ascontiguousarray(ph.scenario.landmarks, dtype=float)
        self.radii = ph.tree_radii
        self.geoms = ph.tree_geoms

    def detect(self, theta: float | None = None):
        """Noise-free (ranges, bearings, ids) of the landmarks visible now (sorted by range)."""
        ph = self.physics
        origin = ph.data.site_xpos[ph.ranging_site].copy()
        if theta is None:
            theta = float(ph.reference_pose()[2])
        if self.landmarks.shape[0] == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
        dx = self.landmarks[:, 0] - origin[0]
        dy = self.landmarks[:, 1] - origin[1]
        r_c = np.hypot(dx, dy)
        near = np.flatnonzero((r_c <= self.max_range_m) & (r_c > 0))
        # the C library's atan2, not np.arctan2: numpy's AVX-512 kernel rounds differently (up to
        # 4 ulp), which made a log recorded on such a CPU differ from one recorded elsewhere
        b = np.zeros(r_c.shape)
        b[near] = [math.atan2(y, x) for y, x in zip(dy[near].tolist(), dx[near].tolist())]
        b = np.mod(b - theta + math.pi, 2.0 * math.pi) - math.pi
        cand = near[np.abs(b[near]) <= self.half_fov]
        n = cand.size
        if n == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
        vec = self._vec[:n]
        vec[:, 0] = dx[cand] / r_c[cand]
        vec[:, 1] = dy[cand] / r_c[cand]
        geomid, dist = self._geomid[:n], self._dist[:n]
        mujoco.mj_multiRay(ph.model, ph.data, origin, vec.reshape(-1), ph.geomgroup, 1, -1,
                           geomid, dist, None, n, self._cutoff)
        seen = geomid == self.geoms[cand]
        ids = cand[seen]
        ranges = dist[seen] + self.radii[ids]
        bearings = b[ids]
        order = np.argsort(ranges, kind="stable")
        return ranges[order], bearings[order], ids[order].astype(np.int64)


class Lidar:
    """N-beam planar laser scanner by ray casting (see the module docstring)."""

    def __init__(self, physics, n_beams: int = 361, fov_rad: float = math.pi, max_range_m: float = 25.0):
        if int(n_beams) < 2:
            raise ValueError(f"lidar_beams must be >= 2, got {n_beams!r}")
        if not (0 < fov_rad <= 2 * math.pi):
            raise ValueError(f"lidar_fov_rad must be in (0, 2 pi], got {fov_rad!r}")
        self.physics = physics
        self.n_beams = int(n_beams)
        self.angles = np.linspace(-0.5 * fov_rad, 0.5 * fov_rad, self.n_beams)
        self.max_range_m = float(max_range_m)
        self._geomid = np.empty(self.n_beams, dtype=np.int32)
        self._dist = np.empty(self.n_beams, dtype=float)
        self._vec = np.zeros((self.n_beams, 3), dtype=float)

    def scan(self, theta: float | None = None) -> np.ndarray:
        """Noise-free ranges (n_beams,), ``max_range_m`` where a beam has no return."""
        ph = self.physics
        origin = ph.data.site_xpos[ph.ranging_site].copy()
        if theta is None:
            theta = float(ph.reference_pose()[2])
        a = self.angles + theta
        self._vec[:, 0] = np.cos(a)
        self._vec[:, 1] = np.sin(a)
        mujoco.mj_multiRay(ph.model, ph.data, origin, self._vec.reshape(-1), ph.geomgroup, 1, -1,
                           self._geomid, self._dist, None, self.n_beams, self.max_range_m)
        out = self._dist.copy()
        out[(out < 0) | (out > self.max_range_m)] = self.max_range_m
        return out

    def noisy(self, clean: np.ndarray, noise: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
        """The scan the laser reports: :func:`envs.sensor_noise.noisy_scan` of a clean scan, with this
        lidar's ``max_range_m`` as the no-return value."""
        if noise.lidar_max_range_m != self.max_range_m:
            noise = noise.replace(lidar_max_range_m=self.max_range_m)
        return noisy_scan(clean, noise, rng)


class LidarTreeDetector:
    """Tree detections from a lidar scan (see the module docstring).

    ``detect(scan, pose, landmarks) -> (ranges, bearings, true_ids)``: the extractor's centre
    ranges and bearings sorted by range, and the matched true ids (evaluation only). The
    extractor is ``TreeExtractorConfig.from_noise(noise)`` for the lidar's beams, field of view
    and maximum range, overridden by ``extractor_config`` fields.
    """

    def __init__(self, lidar: Lidar, noise: NoiseConfig, truth_gate_m: float = 0.5, **extractor_config):
        fov = float(lidar.angles[-1] - lidar.angles[0])
        cfg = TreeExtractorConfig.from_noise(noise, n_beams=lidar.n_beams, fov_rad=fov,
                                             no_return_m=lidar.max_range_m, **extractor_config)
        self.extractor = TreeExtractor(cfg)
        self.truth_gate_m = float(truth_gate_m)
        self.last = None  # the TreeDetections of the last scan

    def detect(self, scan, pose, landmarks):
        det = self.extractor(scan)
        self.last = det
        ids = match_to_truth(det.ranges, det.bearings, pose, landmarks, self.truth_gate_m)
        return det.ranges.copy(), det.bearings.copy(), ids
