"""Which true landmark a detection is (for evaluation only; estimators never see it)."""

from __future__ import annotations

import numpy as np


def match_to_truth(ranges, bearings, pose, landmarks, gate_m: float = 0.5) -> np.ndarray:
    """Id (row of ``landmarks``) of the true landmark nearest to each detection, -1 if none is
    within ``gate_m``.

    A detection (r, phi) taken at ``pose`` = [x, y, theta] is at p = (x, y) + r [cos(theta + phi),
    sin(theta + phi)]. Trunks are >= 5 m apart in the stored and random scenarios and the
    extractor's centre error is centimetres, so a 0.5 m gate tells a trunk from clutter; a
    detection of a merged or half-hidden trunk farther off counts as a false one. Two
    detections may match the same landmark (both are counted, the second as a duplicate by
    the caller if it wishes).
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    b = np.asarray(bearings, dtype=float).reshape(-1)
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    out = np.full(r.shape[0], -1, dtype=np.int64)
    if r.shape[0] == 0 or lm.shape[0] == 0:
        return out
    x, y, th = (float(v) for v in np.asarray(pose, dtype=float)[:3])
    px = x + r * np.cos(th + b)
    py = y + r * np.sin(th + b)
    d2 = (px[:, None] - lm[None, :, 0]) ** 2 + (py[:, None] - lm[None, :, 1]) ** 2
    best = np.argmin(d2, axis=1)
    ok = d2[np.arange(r.shape[0]), best] <= gate_m * gate_m
    out[ok] = best[ok]
    return out
