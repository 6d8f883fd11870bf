"""Input checks for detections and controls: bad input is dropped and counted, or rejected
with an error that names the field."""

from __future__ import annotations

import math

import numpy as np

from lmkf.estimator import Control, Detections


def check_control(control: Control, dt: float) -> None:
    """Raise ValueError naming the field when a control or dt is not finite (or dt <= 0)."""
    for name in ("speed_mps", "steering_rad"):
        value = getattr(control, name)
        if not math.isfinite(value):
            raise ValueError(f"Control.{name} must be finite, got {value!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")


def clean_detections(detections: Detections):
    """Return (ranges, bearings, ids, n_dropped) with invalid detections removed.

    A detection is invalid when its range is NaN/inf or negative, or its bearing is NaN/inf
    or outside [-pi, pi]. Ids default to -1 (unknown) when absent. Shapes must agree, else
    ValueError.
    """
    r = np.asarray(detections.ranges, dtype=float).reshape(-1)
    b = np.asarray(detections.bearings, dtype=float).reshape(-1)
    if detections.ids is None:
        ids = np.full(r.shape[0], -1, dtype=np.int64)
    else:
        ids = np.asarray(detections.ids).reshape(-1).astype(np.int64)
    if not (r.shape == b.shape == ids.shape):
        raise ValueError(f"Detections fields must have equal lengths, got ranges {r.shape[0]}, "
                         f"bearings {b.shape[0]}, ids {ids.shape[0]}")
    ok = np.isfinite(r) & (r >= 0) & np.isfinite(b) & (np.abs(b) <= np.pi)
    n_bad = int((~ok).sum())
    return r[ok], b[ok], ids[ok], n_bad
