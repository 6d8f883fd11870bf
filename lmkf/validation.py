"""Input checks shared by configs, estimators, logs and replay.

Bad input is either dropped and counted (a detection that cannot be used: NaN/inf or
non-positive range, NaN/inf bearing or one outside [-pi, pi]) or rejected with a ValueError
that names the field and what is valid (a config value that is not a real number, an id other
than -1 or a landmark index, a complex control, a seed that is not a non-negative integer).

An *implausible* input is refused, not dropped: a detection farther than the filter's
``max_range_m`` (:class:`lmkf.config.FilterConfig`; default :data:`DEFAULT_MAX_RANGE_M`) raises
a ValueError naming ``det_range`` before the estimator changes anything (a range of 1e200 used
to overflow every filter's covariance: issue 22 sec. 4). The same bounds guard the log's
metadata and controls (:data:`MAX_WHEELBASE_M`, :data:`MAX_SENSOR_OFFSET_M`,
:data:`MAX_STEERING_RAD`, :func:`lmkf.log.SensorLog`).

A zero range is dropped like a negative one: a range-bearing sensor cannot see a landmark
at its own position, and such a detection carries no bearing information (the landmark
initialisation r [cos, sin](theta + phi) puts it on the vehicle whatever phi is).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from lmkf_gym.lmkf.association import repeated_ids
from lmkf_gym.lmkf.estimator import Control, Detections


def real_number(owner: str, name: str, value) -> float:
    """``value`` as a finite Python float, or ValueError naming ``owner.name``.

    Accepts Python and numpy real numbers (``np.float32(0.1)``, ``np.int64(2)``) and 0-d real
    arrays; refuses bools, strings, complex numbers, None and NaN/inf.
    """
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}.{name} must be a real number (an int or float, not a bool "
                         f"or string), got {value!r} of type {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return value


def real_vector(owner: str, name: str, value, size: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``size`` finite floats, or ValueError naming ``owner.name``."""
    if isinstance(value, (str, bytes)) or not np.iterable(value):
        raise ValueError(f"{owner}.{name} must be a sequence of {size} real numbers, got {value!r}")
    items = list(value)
    if len(items) != size:
        raise ValueError(f"{owner}.{name} must have {size} numbers, got {len(items)}: {value!r}")
    return tuple(real_number(owner, f"{name}[{i}]", v) for i, v in enumerate(items))


def check_seed(owner: str, seed) -> int:
    """``seed`` as a Python int >= 0 (what ``numpy.random.default_rng`` takes), else ValueError."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"{owner}: seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def _check_control_value(name: str, value) -> None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"Control.{name} must be a real number, got {value!r} of type "
                         f"{type(value).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"Control.{name} must be finite, got {value!r}")


def check_control(control: Control, dt: float) -> None:
    """Raise ValueError naming the field when a control or dt is not a finite real number
    (complex and bool refused, not cast) or dt <= 0."""
    v, g = control.speed_mps, control.steering_rad
    if type(v) is float and type(g) is float and type(dt) is float:   # the common case, fast
        if math.isfinite(v) and math.isfinite(g) and math.isfinite(dt) and dt > 0:
            return
    _check_control_value("speed_mps", v)
    _check_control_value("steering_rad", g)
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real) \
            or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")


_F8 = np.dtype(np.float64)
_I8 = np.dtype(np.int64)
_PI = math.pi
_INF = math.inf
#: epochs up to this many detections are checked in Python floats (clean_detections)
_SMALL_EPOCH = 32


def _real_array(name: str, value) -> np.ndarray:
    if type(value) is np.ndarray and value.dtype is _F8 and value.ndim == 1:
        return value                    # what astype(float, copy=False).reshape(-1) views
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        if a.size == 0:
            return np.zeros(0)
        raise ValueError(f"Detections.{name} must be real numbers, got dtype {a.dtype}")
    return a.astype(float, copy=False).reshape(-1)


def check_ids(name: str, ids) -> np.ndarray:
    """Landmark ids as int64: each -1 (unknown) or a landmark index >= 0, else ValueError.

    Integer-valued floats (1.0) are accepted; fractional, NaN/inf, bool or other ids are refused
    (they used to be truncated silently, and an id of -7 became a NaN landmark error).
    """
    if type(ids) is np.ndarray and ids.dtype is _I8 and ids.ndim == 1:   # the common case, fast
        if ids.shape[0] and ids.min() < -1:
            raise ValueError(f"{name} must be -1 (unknown) or a landmark id >= 0, got {int(ids.min())}")
        return ids
    a = np.asarray(ids).reshape(-1)
    if a.dtype.kind in "iu":
        out = a.astype(np.int64, copy=False)
    elif a.dtype.kind == "f" or a.size == 0:
        a = a.astype(float, copy=False)
        if not np.all(np.isfinite(a) & (a == np.round(a))):
            bad = a[~(np.isfinite(a) & (a == np.round(a)))][0]
            raise ValueError(f"{name} must be whole numbers (-1 = unknown, >= 0 = landmark id), got {float(bad)!r}")
        out = a.astype(np.int64)
    else:
        raise ValueError(f"{name} must be integers (-1 = unknown, >= 0 = landmark id), got dtype {a.dtype}")
    if out.size and out.min() < -1:
        raise ValueError(f"{name} must be -1 (unknown) or a landmark id >= 0, got {int(out.min())}")
    return out


def clean_detections(detections: Detections):
    """Return (ranges, bearings, ids, n_dropped) with unusable detections removed.

    A detection is dropped (and counted in ``n_dropped``) when its range is NaN/inf or <= 0
    (zero included: see the module docstring), or its bearing is NaN/inf or outside [-pi, pi].
    A repeat of a known id within the epoch is dropped too (the first detection is kept:
    :func:`lmkf.association.repeated_ids`). Ids default to -1 (unknown) when absent. Unequal
    lengths, non-real values or an invalid id (see :func:`check_ids`) raise ValueError.
    """
    r = _real_array("ranges", detections.ranges)
    b = _real_array("bearings", detections.bearings)
    if detections.ids is None:
        ids = np.full(r.shape[0], -1, dtype=np.int64)
    else:
        ids = check_ids("Detections.ids", detections.ids)
    if not (r.shape == b.shape == ids.shape):
        raise ValueError(f"Detections fields must have equal lengths, got ranges {r.shape[0]}, "
                         f"bearings {b.shape[0]}, ids {ids.shape[0]}")
    if r.shape[0] <= _SMALL_EPOCH:   # a few: the same tests as below, in Python floats
        if all(0.0 < x < _INF and abs(y) <= _PI for x, y in zip(r.tolist(), b.tolist())):
            known = [i for i in ids.tolist() if i >= 0]
            if len(set(known)) == len(known):   # no known id twice: nothing repeated_ids drops
                return r.copy(), b.copy(), ids.copy(), 0
    ok = (r > 0) & (r < np.inf) & (np.abs(b) <= np.pi)   # False for NaN, no warning
    ok[ok] = ~repeated_ids(ids[ok])   # one rule for a repeated id (lmkf.association)
    n_bad = int(r.shape[0] - np.count_nonzero(ok))
    return r[ok], b[ok], ids[ok], n_bad          # copies: callers may modify them


#: the longest move one control step may make (m): far beyond any vehicle (50 m/s for 100 s is
#: 5 km), far below what overflows a covariance ((v dt)^2 sigma^2 is inf for v dt ~ 1e154)
MAX_STEP_M = 1e6


def check_step_length(speed_mps: float, dt: float) -> None:
    """Raise ValueError when |v| dt exceeds :data:`MAX_STEP_M` (finite but absurd motion, which
    would turn a covariance into inf/NaN); the estimator is left unchanged."""
    step = abs(speed_mps) * dt
    if not step <= MAX_STEP_M:
        raise ValueError(f"Control.speed_mps * dt = {speed_mps!r} m/s * {dt!r} s = {step:.3g} m in one "
                         f"step; at most MAX_STEP_M = {MAX_STEP_M:g} m is accepted (the covariance "
                         f"would overflow)")


#: the default farthest detection an estimator accepts (m): 10 km, far beyond a range-bearing
#: sensor (the simulated one stops at 25 m, Victoria Park's laser at 80 m) and far below a range
#: whose square overflows a covariance (r^2 sigma_phi^2 is inf for r ~ 1e154)
DEFAULT_MAX_RANGE_M = 1e4

#: the largest ``max_range_m`` a config may set (m): ranges up to it keep r^2 sigma^2 finite
#: for any sigma up to 1e100 and the landmark initialisation within the filters' state limits
MAX_RANGE_LIMIT_M = 1e6

#: a plausible vehicle (a log's metadata and controls, :class:`lmkf.log.SensorLog`): wheelbase in (0, 100] m, sensor lever arm within 100 m
#: of the reference point per axis, steering angle G within [-pi/2, pi/2] (a wheel turned
#: beyond 90 deg is not a steering angle; the Ackermann car turns at most ~0.6 rad)
MAX_WHEELBASE_M = 100.0
MAX_SENSOR_OFFSET_M = 100.0
MAX_STEERING_RAD = math.pi / 2
#: a plausible speed in a log (m/s): 360 km/h, beyond any vehicle SLAM is run on here
MAX_SPEED_MPS = 100.0


def check_ranges(ranges: np.ndarray, max_range_m: float) -> None:
    """Raise ValueError naming ``det_range`` when a finite range exceeds ``max_range_m``
    (an implausible input, refused: module docstring). NaN/inf and non-positive ranges are not
    checked here: :func:`clean_detections` drops them."""
    if ranges.size and not float(ranges.max()) <= max_range_m:
        finite = ranges[np.isfinite(ranges)]
        if finite.size and float(finite.max()) > max_range_m:
            raise ValueError(f"Detections.ranges (det_range) must be at most max_range_m = {max_range_m:g} m, "
                             f"got {float(finite.max())!r}; the update is refused and the state left unchanged "
                             f"(raise FilterConfig.max_range_m, at most {MAX_RANGE_LIMIT_M:g} m, for a "
                             f"longer-range sensor)")


def begin_update(estimator, detections: Detections):
    """The start every estimator's ``update`` shares: refuse an implausible range
    (:func:`check_ranges` against ``estimator.config.max_range_m``, before anything changes),
    reset the innovation record, drop the unusable detections (:func:`clean_detections`,
    counted in ``stats.detections_dropped``) and count the update. Returns (ranges, bearings,
    ids) of the usable ones."""
    r, b, ids, n_bad = clean_detections(detections)
    check_ranges(r, estimator.config.max_range_m)
    estimator._begin_innovations()
    estimator.stats.detections_dropped += n_bad
    estimator.stats.updates += 1
    return r, b, ids
