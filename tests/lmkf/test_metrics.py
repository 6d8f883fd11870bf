"""lmkf.metrics: RMSE, maximum error, landmark matching, NEES and its chi-square bounds."""

from __future__ import annotations

import numpy as np
import pytest

from lmkf_gym.lmkf import metrics as M


@pytest.mark.parametrize("n_runs, dim, expected", [(50, 2, (1.48, 2.59)), (50, 3, (2.36, 3.72)),
                                                   (30, 3, (2.19, 3.94))])
def test_nees_bounds_match_reference_values(n_runs, dim, expected):
    lo, hi = M.nees_bounds(n_runs, dim)
    assert (round(lo, 2), round(hi, 2)) == expected


def test_nees_bounds_reject_bad_arguments():
    with pytest.raises(ValueError):
        M.nees_bounds(0)
    with pytest.raises(ValueError):
        M.nees_bounds(10, confidence=1.5)


def test_rmse_per_step_and_time_average():
    e = np.array([[1.0, 2.0, np.nan], [3.0, 2.0, 4.0]])
    per = M.rmse_per_step(e)
    np.testing.assert_allclose(per, [np.sqrt(5.0), 2.0, 4.0])
    assert M.time_averaged_rmse(e) == pytest.approx((np.sqrt(5.0) + 2.0 + 4.0) / 3)
    assert M.rmse([3.0, 4.0, np.nan]) == pytest.approx(np.sqrt(12.5))
    assert M.max_abs_error([0.5, np.nan, 2.5, 1.0]) == 2.5
    assert np.isnan(M.rmse([np.nan]))


def test_position_errors_are_euclidean():
    est = np.array([[1.0, 1.0, 0.3], [0.0, 0.0, 0.0]])
    true = np.array([[4.0, 5.0, 0.0], [np.nan, np.nan, np.nan]])
    e = M.position_errors(est, true)
    assert e[0] == 5.0 and np.isnan(e[1])


def test_nees_equals_solve_and_handles_singular_covariances():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 2, 2))
    P = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(2)
    e = rng.normal(size=(20, 2))
    ref = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    np.testing.assert_allclose(M.nees(e, P), ref, rtol=1e-10)
    Z = np.zeros((2, 2, 2))
    out = M.nees(np.array([[0.0, 0.0], [0.1, 0.0]]), Z)
    assert np.isnan(out[0]) and out[1] == np.inf


def test_consistent_gaussian_errors_fall_inside_the_band():
    rng = np.random.default_rng(1)
    N, K = 50, 400
    L = np.array([[2.0, 0.0], [0.5, 0.3]])
    P = np.broadcast_to(L @ L.T, (N, K, 2, 2))
    e = rng.normal(size=(N, K, 2)) @ L.T
    c = M.nees_consistency(M.nees(e, P))
    assert c.inside and 0.9 < c.fraction_inside <= 1.0
    c2 = M.nees_consistency(M.nees(2.0 * e, P))   # errors twice as large: overconfident
    assert not c2.inside and c2.mean > c2.upper


def test_landmark_errors_by_id():
    truth = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    m = M.landmark_errors([0, 2, -1], [[0.3, 0.4], [0.0, 10.0], [50.0, 50.0]], truth)
    assert m.rmse_m == pytest.approx(np.sqrt(0.25 / 2))
    assert (m.matched, m.unmatched_true, m.spurious) == (2, 1, 1)
    m2 = M.landmark_errors([0, 2], [[0.3, 0.4], [0.0, 10.0]], truth, true_ids=[0, 2])
    assert m2.unmatched_true == 0


def test_landmark_errors_nearest_match_one_to_one_inside_the_gate():
    truth = np.array([[0.0, 0.0], [1.0, 0.0], [30.0, 0.0]])
    means = np.array([[0.1, 0.0], [60.0, 0.0]])   # one estimate near two trees, one far away
    m = M.landmark_errors([0, 1], means, truth, by_id=False, gate_m=5.0)
    assert m.matched == 1 and m.rmse_m == pytest.approx(0.1)
    assert m.unmatched_true == 2 and m.spurious == 1
