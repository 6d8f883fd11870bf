"""An association audit around any estimator: how often a detection ends up in the wrong
landmark, measured against the truth (evaluation only; pure numpy).

:class:`AuditedEstimator` forwards every call to the estimator it wraps; after each update it
places every detection at the *estimated* pose (x, y, theta + bearing, range) and takes the
nearest landmark of the estimated map within ``gate_m`` as the one the detection was fused
into (the estimators associate on the NIS, whose nearest is the Euclidean nearest unless the
covariances differ much, so this is an audit of outcomes, not a log of decisions). A landmark
takes the true id of the first detection attributed to it; a later detection with a true id
attributed to a landmark of another id is a **mis-association**, as is a false detection
(true id -1) attributed to a landmark that has a true id. Counts are in :attr:`audit`; with
known ids the rate measures the audit's own error floor.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.lmkf.estimator import CAPABILITIES, Estimator


class AuditedEstimator(Estimator):
    """Wraps ``inner``; ``audit`` holds the counts (see the module docstring)."""

    def __init__(self, inner: Estimator, gate_m: float = 2.0):
        self.inner = inner
        self.gate_m = float(gate_m)
        self._identity: dict[int, int] = {}
        self.audit = dict(attributed=0, correct=0, misassociated=0, false_fused=0, unattributed=0)
        self.name = getattr(inner, "name", type(inner).__name__)
        for cap in CAPABILITIES:   # the wrapped estimator's, not the defaults of Estimator
            setattr(self, cap, getattr(inner, cap))

    def __getattr__(self, name):  # config, stats, estimate_row, batch_solve, ...
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def compass(self, heading_rad):
        self.inner.compass(heading_rad)

    def predict(self, control, dt):
        self.inner.predict(control, dt)

    def update(self, detections):
        self.inner.update(detections)
        ids = detections.ids
        if ids is None or len(detections) == 0:
            return
        means = self.inner.landmark_means
        if means.shape[0] == 0:
            return
        pose = self.inner.pose
        th = float(pose[2])
        if np.shape(self.inner.pose_cov) != (3, 3) and math.isfinite(detections.heading_rad):
            th = float(detections.heading_rad)  # no heading state (LMKF): the compass it used
        r = np.asarray(detections.ranges, dtype=float)
        b = np.asarray(detections.bearings, dtype=float)
        px = pose[0] + r * np.cos(th + b)
        py = pose[1] + r * np.sin(th + b)
        d2 = (px[:, None] - means[None, :, 0]) ** 2 + (py[:, None] - means[None, :, 1]) ** 2
        j = np.argmin(d2, axis=1)
        near = d2[np.arange(r.shape[0]), j] <= self.gate_m ** 2
        a = self.audit
        for t, jj, ok in zip(np.asarray(ids).tolist(), j.tolist(), near.tolist()):
            if not ok:
                a["unattributed"] += 1
                continue
            ident = self._identity.get(jj)
            if ident is None:
                if t >= 0:
                    self._identity[jj] = t
                continue
            a["attributed"] += 1
            if t < 0:
                a["false_fused"] += 1
            elif t == ident:
                a["correct"] += 1
            else:
                a["misassociated"] += 1

    @property
    def misassociation_rate(self) -> float:
        a = self.audit
        return (a["misassociated"] + a["false_fused"]) / a["attributed"] if a["attributed"] else float("nan")

    @property
    def pose(self):
        return self.inner.pose

    @property
    def pose_cov(self):
        return self.inner.pose_cov

    @property
    def position_cov(self):
        return self.inner.position_cov

    @property
    def landmark_ids(self):
        return self.inner.landmark_ids

    @property
    def landmark_means(self):
        return self.inner.landmark_means

    @property
    def landmark_covs(self):
        return self.inner.landmark_covs

    @property
    def state_size(self):
        return self.inner.state_size
