"""The 2-d Kalman measurement update in whitened form, shared by the sequential filters.

For one 2-d measurement with innovation nu, innovation covariance S and W^T = (P H^T)^T
(2 x n), with the 2x2 Cholesky factor S = L L^T::

    L = [[l00, 0], [l10, l11]],  l00 = sqrt(s00),  l10 = s01 / l00,  l11 = sqrt(det S / s00)
    V^T = L^-1 W^T,  g = L^-1 nu
    x <- x + V g,   P <- P - V V^T         (= x + K nu, P - K S K^T with K = W S^-1)

``lmkf``, ``lmkf_corr``, ``ekf``/``ekf_compass`` and ``ckf`` do exactly this per detection;
each then applies P -= V V^T its own way (a BLAS rank-2 update on its storage).
"""

from __future__ import annotations

import math


def whiten(s00: float, s01: float, s11: float, det: float, nu0: float, nu1: float, Wt):
    """Scale the rows of ``Wt`` (2 x n, in place) to V^T = L^-1 W^T and return g = L^-1 nu.

    ``det`` = s00 s11 - s01^2 > 0 and s00 > 0 (the caller checks: S must be positive definite).
    Also returns (l00, l10, l11) for callers that whiten more vectors with the same L.
    """
    l00 = math.sqrt(s00)
    l10 = s01 / l00
    l11 = math.sqrt(det / s00)
    g0 = nu0 / l00
    g1 = (nu1 - l10 * g0) / l11
    Wt[0] *= 1.0 / l00
    Wt[1] -= l10 * Wt[0]
    Wt[1] *= 1.0 / l11
    return g0, g1, (l00, l10, l11)
