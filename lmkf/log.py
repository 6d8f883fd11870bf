"""Sensor logs: one physics run recorded once, noise drawn at replay time from a seed.

A :class:`SensorLog` holds the ground truth and the *noise-free* sensor values of one run,
step by step. :func:`envs.sensor_noise.with_noise` draws a noise sequence from a seed, so many noise
seeds and every estimator reuse one physics run (``envs.record_log`` writes logs from the
MuJoCo simulator; ``lmkf.datasets.victoria_park`` builds one from the real dataset).

Step semantics (step k, time ``t[k]``):

* ``true_pose[k]`` is the pose [x, y, theta] of the reference point at ``t[k]``;
* detections of step k (if k is an observation epoch) are taken at ``t[k]``;
* ``heading[k]`` is the compass reading at ``t[k]``; ``speed[k]`` and ``steering[k]`` are the
  odometry of the interval [t[k], t[k] + dt[k]] (mean speed and steering, as wheel encoders
  measure them), which the estimator applies with ``heading[k]`` to go from step k to k + 1.

File format (``.npz``, written by :meth:`save`, read by :meth:`load`):

=================  ===========  ==============================================================
key                shape        meaning
=================  ===========  ==============================================================
format_version     ()           integer, currently 1 (floats, strings, bools refused)
t                  (K,)         time of each step (s)
dt                 (K,)         control period of each step (s)
true_pose          (K, 3)       reference-point pose (m, m, rad); NaN rows where unknown (real data)
speed              (K,)         noise-free odometry speed of the reference point over step k (m/s, within +-100)
steering           (K,)         noise-free mean steering angle G over step k (rad, within +-pi/2)
heading            (K,)         noise-free compass heading (rad); NaN where there is none (no inf)
obs_steps          (E,)         indices of the observation epochs, increasing
det_step           (M,)         step of each detection (one of obs_steps)
det_range          (M,)         noise-free range to the landmark centre (m, 0 to 1e6)
det_bearing        (M,)         noise-free bearing (rad, 0 = forward, positive left)
det_id             (M,)         true landmark id, -1 where unknown (whole numbers >= -1)
landmarks          (L, 2)       true landmark positions, row = id (may be empty)
ref_step           (N,)         steps with an external position reference (e.g. GPS), may be empty
ref_xy             (N, 2)       that reference position (m)
meta               ()           JSON object (a string): scenario, wheelbase_m, sensor_offset_m, noise
                                already in the data ("recorded_noise"), sensing limits, ...
=================  ===========  ==============================================================

Implausible values are refused like malformed ones (:class:`LogFormatError` naming the field;
the bounds are :mod:`lmkf.validation`'s): ``meta.wheelbase_m`` must be a number in (0, 100] m
and ``meta.sensor_offset_m`` two numbers within +-100 m (either key may be absent: 1 m and
(0, 0)); a wheelbase of 1e308 used to turn the EKF's RMSE from 0.18 m into 27.6 m.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from lmkf_gym.lmkf.validation import (MAX_RANGE_LIMIT_M, MAX_SENSOR_OFFSET_M, MAX_SPEED_MPS, MAX_STEERING_RAD,
                                      MAX_WHEELBASE_M, real_number, real_vector)

FORMAT_VERSION = 1

_ARRAYS = ("t", "dt", "true_pose", "speed", "steering", "heading", "obs_steps", "det_step",
           "det_range", "det_bearing", "det_id", "landmarks", "ref_step", "ref_xy")


class LogFormatError(ValueError):
    """A sensor log file is malformed; the message names the file and what is wrong."""


class LogNotFoundError(LogFormatError, FileNotFoundError):
    """A sensor log file does not exist (a FileNotFoundError and a ValueError)."""


@dataclass(frozen=True)
class SensorLog:
    """Truth and sensor values of one run (see the module docstring for every field)."""

    t: np.ndarray
    dt: np.ndarray
    true_pose: np.ndarray
    speed: np.ndarray
    steering: np.ndarray
    heading: np.ndarray
    obs_steps: np.ndarray
    det_step: np.ndarray
    det_range: np.ndarray
    det_bearing: np.ndarray
    det_id: np.ndarray
    landmarks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ref_step: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ref_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        ints = ("obs_steps", "det_step", "det_id", "ref_step")
        for name in _ARRAYS:
            value = np.asarray(getattr(self, name))
            problem = _integer_problem(name, value) if name in ints else _real_problem(name, value)
            if problem:
                raise LogFormatError(f"invalid SensorLog: {problem}")
            object.__setattr__(self, name, value.astype(np.int64 if name in ints else float, copy=False))
        if not isinstance(self.meta, dict):
            raise LogFormatError(f"invalid SensorLog: meta must be a dict (a JSON object), got "
                                 f"{type(self.meta).__name__}")
        object.__setattr__(self, "meta", dict(self.meta))
        problem = self._problem()
        if problem:
            raise LogFormatError(f"invalid SensorLog: {problem}")
        # Start index of each epoch's detections (det_* sorted by step).
        starts = np.searchsorted(self.det_step, self.obs_steps, side="left")
        ends = np.searchsorted(self.det_step, self.obs_steps, side="right")
        object.__setattr__(self, "_epoch_slices", np.stack([starts, ends], axis=1))

    # -- validation -------------------------------------------------------------------
    def _problem(self) -> str | None:
        problem = self._meta_problem()
        if problem:
            return problem
        if self.t.ndim != 1:
            return f"t has shape {self.t.shape}, expected (K,)"
        K = self.t.shape[0]
        for name in ("dt", "speed", "steering", "heading"):
            if getattr(self, name).shape != (K,):
                return f"{name} has shape {getattr(self, name).shape}, expected ({K},)"
        if self.true_pose.shape != (K, 3):
            return f"true_pose has shape {self.true_pose.shape}, expected ({K}, 3)"
        if K == 0:
            return "the log has no steps"
        for name in ("t", "dt", "speed", "steering"):
            if not np.all(np.isfinite(getattr(self, name))):
                return f"{name} contains NaN or inf"
        for name in ("heading", "true_pose"):       # NaN = unknown is allowed, inf is not
            if np.any(np.isinf(getattr(self, name))):
                return f"{name} contains inf (NaN marks an unknown value; inf is invalid)"
        if np.any(self.dt <= 0):
            return "dt must be > 0 at every step"
        if np.any(np.abs(self.speed) > MAX_SPEED_MPS):
            return (f"speed must lie within +-{MAX_SPEED_MPS:g} m/s (an implausible vehicle speed), got "
                    f"{float(self.speed[np.argmax(np.abs(self.speed))])!r}")
        if np.any(np.abs(self.steering) > MAX_STEERING_RAD):
            return (f"steering must lie within +-pi/2 rad (a steering angle G), got "
                    f"{float(self.steering[np.argmax(np.abs(self.steering))])!r}")
        if np.any(np.diff(self.t) <= 0):
            return "t must increase strictly"
        M = self.det_step.shape[0]
        for name in ("det_step", "det_range", "det_bearing", "det_id"):
            if getattr(self, name).shape != (M,):
                return f"{name} has shape {getattr(self, name).shape}, expected ({M},)"
        if M and (not np.all(np.isfinite(self.det_range)) or not np.all(np.isfinite(self.det_bearing))):
            return "det_range or det_bearing contains NaN or inf"
        if M and np.any(self.det_range < 0):
            return "det_range must be >= 0"
        if M and np.any(self.det_range > MAX_RANGE_LIMIT_M):
            return (f"det_range must be at most {MAX_RANGE_LIMIT_M:g} m (an implausible range), got "
                    f"{float(self.det_range.max())!r}")
        if M and np.any(self.det_id < -1):
            return f"det_id must be -1 (unknown) or a landmark id >= 0, got {int(self.det_id.min())}"
        if self.obs_steps.ndim != 1 or np.any(np.diff(self.obs_steps) <= 0):
            return "obs_steps must be a strictly increasing 1-D array"
        if self.obs_steps.size and (self.obs_steps[0] < 0 or self.obs_steps[-1] >= K):
            return f"obs_steps must lie in [0, {K})"
        if M and np.any(np.diff(self.det_step) < 0):
            return "det_step must be sorted"
        if M and not np.all(np.isin(self.det_step, self.obs_steps)):
            return "every det_step must be one of obs_steps"
        if self.landmarks.ndim != 2 or self.landmarks.shape[1] != 2:
            return f"landmarks has shape {self.landmarks.shape}, expected (L, 2)"
        if not np.all(np.isfinite(self.landmarks)):
            return "landmarks contains NaN or inf"
        if M and self.det_id.max(initial=-1) >= self.landmarks.shape[0] and self.landmarks.shape[0]:
            return "det_id refers to a landmark that is not in landmarks"
        if self.ref_step.ndim != 1 or self.ref_xy.shape != (self.ref_step.shape[0], 2):
            return f"ref_xy has shape {self.ref_xy.shape}, expected ({self.ref_step.shape[0]}, 2)"
        if self.ref_step.size and (self.ref_step.min() < 0 or self.ref_step.max() >= K):
            return f"ref_step must lie in [0, {K})"
        if not np.all(np.isfinite(self.ref_xy)):
            return "ref_xy contains NaN or inf"
        return None

    def _meta_problem(self) -> str | None:
        """The vehicle geometry in ``meta`` (optional keys): ``wheelbase_m`` a real number in
        (0, MAX_WHEELBASE_M], ``sensor_offset_m`` two real numbers within +-MAX_SENSOR_OFFSET_M
        (:mod:`lmkf.validation`); a value out of range, null, a string or a bool is refused."""
        try:
            if "wheelbase_m" in self.meta:
                D = real_number("meta", "wheelbase_m", self.meta["wheelbase_m"])
                if not 0.0 < D <= MAX_WHEELBASE_M:
                    return f"meta.wheelbase_m must be in (0, {MAX_WHEELBASE_M:g}] m, got {D!r}"
            if "sensor_offset_m" in self.meta:
                o = real_vector("meta", "sensor_offset_m", self.meta["sensor_offset_m"], 2)
                if max(abs(o[0]), abs(o[1])) > MAX_SENSOR_OFFSET_M:
                    return (f"meta.sensor_offset_m must lie within +-{MAX_SENSOR_OFFSET_M:g} m per axis, "
                            f"got {list(o)!r}")
        except ValueError as exc:
            return str(exc)
        return None

    # -- views ------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0] + self.dt[-1])

    @property
    def wheelbase_m(self) -> float:
        return float(self.meta.get("wheelbase_m", 1.0))

    @property
    def sensor_offset_m(self) -> tuple[float, float]:
        return tuple(self.meta.get("sensor_offset_m", (0.0, 0.0)))

    def epoch(self, j: int):
        """(step, ranges, bearings, ids) of the j-th observation epoch (views, do not modify)."""
        a, b = self._epoch_slices[j]
        return (int(self.obs_steps[j]), self.det_range[a:b], self.det_bearing[a:b], self.det_id[a:b])

    def truncated(self, n_steps: int) -> "SensorLog":
        """The first ``n_steps`` steps of the log (for short tests and previews)."""
        if isinstance(n_steps, (bool, np.bool_)) or not isinstance(n_steps, (int, np.integer)):
            raise ValueError(f"n_steps must be an integer in [1, {self.n_steps}], got {n_steps!r}")
        n = int(n_steps)
        if not 0 < n <= self.n_steps:
            raise ValueError(f"n_steps must be in [1, {self.n_steps}], got {n_steps!r}")
        d = self.det_step < n
        r = self.ref_step < n
        return dataclasses.replace(
            self, t=self.t[:n], dt=self.dt[:n], true_pose=self.true_pose[:n], speed=self.speed[:n],
            steering=self.steering[:n], heading=self.heading[:n],
            obs_steps=self.obs_steps[self.obs_steps < n], det_step=self.det_step[d],
            det_range=self.det_range[d], det_bearing=self.det_bearing[d], det_id=self.det_id[d],
            ref_step=self.ref_step[r], ref_xy=self.ref_xy[r])

    # -- observation epochs -----------------------------------------------------------
    def subsampled_epochs(self, period_s: float) -> np.ndarray:
        """Indices into obs_steps that keep one epoch every ``period_s`` seconds."""
        E = self.obs_steps.shape[0]
        if E < 2:
            return np.arange(E)
        recorded = float(self.meta.get("observation_period_s", np.median(np.diff(self.t[self.obs_steps]))))
        ratio = period_s / recorded
        if ratio < 1 - 1e-6 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"observation_period_s {period_s} must be a whole multiple of the log's "
                             f"recorded period {recorded}")
        return np.arange(0, E, int(round(ratio)))

    # -- files ------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the log as ``.npz`` (see the module docstring for the keys)."""
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        tmp = f"{os.fspath(path)}.{os.getpid()}.tmp.npz"   # per process: concurrent writers of one log
        np.savez_compressed(tmp, format_version=np.int64(FORMAT_VERSION),
                            meta=np.array(json.dumps(self.meta)), **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> "SensorLog":
        """Read a log written by :meth:`save`; a malformed file -> LogFormatError naming it."""
        path = os.fspath(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
        except FileNotFoundError as exc:
            raise LogNotFoundError(f"{path}: no such sensor log file (record one with "
                                   "envs.record_log, or check the path)") from exc
        except Exception as exc:  # zip/npy errors
            raise LogFormatError(f"{path}: not a readable .npz sensor log ({exc})") from exc
        missing = [k for k in ("format_version", "meta", *_ARRAYS) if k not in data]
        if missing:
            raise LogFormatError(f"{path}: missing keys {missing}")
        version = data["format_version"]
        if version.shape != () or version.dtype.kind not in "iu" or int(version) != FORMAT_VERSION:
            shown = version.tolist() if version.size < 5 else f"an array of shape {version.shape}"
            raise LogFormatError(f"{path}: format_version must be the integer {FORMAT_VERSION}, got "
                                 f"{shown!r} ({version.dtype})")
        raw_meta = data["meta"]
        if raw_meta.shape != () or raw_meta.dtype.kind != "U":
            raise LogFormatError(f"{path}: meta must be a JSON string, got an array of dtype "
                                 f"{raw_meta.dtype} and shape {raw_meta.shape}")
        try:
            meta = json.loads(str(raw_meta))
        except json.JSONDecodeError as exc:
            raise LogFormatError(f"{path}: meta is not valid JSON ({exc})") from exc
        except RecursionError:  # json's decoder recurses once per nesting level
            raise LogFormatError(f"{path}: meta is nested too deeply to be a log's metadata") from None
        if not isinstance(meta, dict):
            raise LogFormatError(f"{path}: meta must be a JSON object, got {type(meta).__name__} "
                                 f"({str(raw_meta)[:40]!r})")
        try:
            return cls(**{k: data[k] for k in _ARRAYS}, meta=meta)
        except LogFormatError as exc:
            raise LogFormatError(f"{path}: {exc}") from exc


def _real_problem(name: str, a: np.ndarray) -> str | None:
    if a.dtype.kind not in "iuf" and not (a.size == 0 and a.dtype.kind not in "c"):
        return f"{name} must hold real numbers, got dtype {a.dtype}"
    return None


def _integer_problem(name: str, a: np.ndarray) -> str | None:
    """Integer fields: integer dtype, or floats that are all whole numbers (no NaN)."""
    if a.dtype.kind in "iu" or a.size == 0:
        return None
    if a.dtype.kind != "f":
        return f"{name} must hold integers, got dtype {a.dtype}"
    whole = np.isfinite(a) & (a == np.round(a))
    if not np.all(whole):
        return f"{name} must hold whole numbers, got {a[~whole].reshape(-1)[0]!r}"
    return None
