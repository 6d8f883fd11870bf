"""Data association shared by every filter: known ids, or gated nearest neighbour on the NIS.

Bailey's rule (``data_associate.m``): for a detection, among the landmarks whose normalised
innovation squared NIS = nu^T S^-1 nu is below ``gate_reject``, take the one with the smallest
normalised distance NIS + log det S; if none qualifies and the smallest NIS exceeds
``gate_augment``, the detection is a new landmark; otherwise (between the gates) it is dropped.

Filters compute the innovations and their covariances (each in its own way); this module
decides. The result codes are a map index >= 0, :data:`NEW` or :data:`DROP`.

One rule for repeated ids (:func:`repeated_ids`): a known id seen twice in one epoch is one
landmark detected twice, which a range-bearing sensor does not do in one scan; every estimator
keeps the first detection and drops the others (counted in ``stats.detections_dropped``), so
the compared filters get the same data. Unknown ids (-1) are never repeats.
"""

from __future__ import annotations

import numpy as np

NEW = -1
DROP = -2
_SMALL_EPOCH = 32   # detections per epoch up to which repeated_ids loops in Python


def repeated_ids(ids) -> np.ndarray:
    """Mask of the detections whose known id (>= 0) already occurred earlier in the epoch."""
    ids = np.asarray(ids).reshape(-1)
    if ids.shape[0] <= _SMALL_EPOCH:   # a set in Python: 5-10x faster than np.unique here
        seen, mask = set(), []
        for i in ids.tolist():
            repeat = i >= 0 and i in seen
            mask.append(repeat)
            if i >= 0:
                seen.add(i)
        return np.array(mask, dtype=bool)
    out = np.zeros(ids.shape[0], dtype=bool)
    known = np.flatnonzero(ids >= 0)
    if known.size > 1:
        _, first = np.unique(ids[known], return_index=True)
        out[known] = True
        out[known[first]] = False
    return out


def nis_and_logdet(innovations, covariances):
    """NIS and log det S for innovations (m, n, 2) with covariances (m, n, 2, 2).

    Closed-form 2x2 inverse, vectorised over all detection/landmark pairs.
    """
    nu = np.asarray(innovations, dtype=float)
    S = np.asarray(covariances, dtype=float)
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    # a huge or NaN S (a landmark at the sensor, sigmas of 10 at 1e4 m) overflows: NIS inf
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        det = a * d - b * c
        nis = (d * nu[..., 0] ** 2 - (b + c) * nu[..., 0] * nu[..., 1] + a * nu[..., 1] ** 2) / det
        logdet = np.log(det)
    bad = ~(det > 0) | ~np.isfinite(nis)
    nis = np.where(bad, np.inf, nis)
    logdet = np.where(bad, np.inf, logdet)
    return nis, logdet


def associate_nearest(nis, logdet, gate_reject=4.0, gate_augment=25.0):
    """Gated nearest-neighbour decisions for m detections against n landmarks.

    Parameters
    ----------
    nis, logdet : arrays (m, n).

    Returns
    -------
    decisions : int array (m,): the landmark index, NEW or DROP.
    """
    nis = np.asarray(nis, dtype=float)
    m = nis.shape[0]
    out = np.full(m, NEW, dtype=np.int64)
    if nis.ndim != 2 or nis.shape[1] == 0:
        return out
    nd = np.where(nis < gate_reject, nis + np.asarray(logdet, dtype=float), np.inf)
    best = np.argmin(nd, axis=1)
    matched = np.isfinite(nd[np.arange(m), best])
    out[matched] = best[matched]
    outer = nis.min(axis=1)
    out[~matched & (outer <= gate_augment)] = DROP
    return out


def associate_known(ids, id_to_index):
    """Known association: the map index of each id, or NEW for ids not yet mapped.

    ``id_to_index`` is a dict from true id to map index. Ids < 0 are not handled here
    (the caller sends them through :func:`associate_nearest`).
    """
    return np.array([id_to_index.get(i, NEW) for i in np.asarray(ids, dtype=np.int64).tolist()], dtype=np.int64)
