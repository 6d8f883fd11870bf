"""lmkf.whitened_update.whiten equals the textbook gain form x + K nu, P - K S K^T."""

import numpy as np

from lmkf_gym.lmkf.whitened_update import whiten


def test_whiten_equals_the_gain_form():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((6, 6))
    P = A @ A.T + np.eye(6)
    H = rng.standard_normal((2, 6))
    S = H @ P @ H.T + np.diag([0.3, 0.1])
    nu = rng.standard_normal(2)
    Wt = (P @ H.T).T.copy()
    K = P @ H.T @ np.linalg.inv(S)
    det = S[0, 0] * S[1, 1] - S[0, 1] ** 2
    g0, g1, (l00, l10, l11) = whiten(S[0, 0], S[0, 1], S[1, 1], det, nu[0], nu[1], Wt)
    np.testing.assert_allclose(g0 * Wt[0] + g1 * Wt[1], K @ nu, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Wt.T @ Wt, K @ S @ K.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([[l00, 0], [l10, l11]], np.linalg.cholesky(S), rtol=1e-12)
