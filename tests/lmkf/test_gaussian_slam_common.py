"""Checks shared by the four dense Gaussian SLAM filters (ekf, ekf_compass, ckf, ickf):
a 10,000-step replay that crosses +-pi, unknown association, equality with the implementation
the lazy prediction replaced, and valid covariances under extreme valid input (issue 12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import legacy_oracles
from gaussian_slam_helpers import is_symmetric_psd, loop_log, run, state_violation, wrap
from lmkf_gym.lmkf.estimator import Control, Detections, StateOverflowError
from lmkf_gym.lmkf.registry import make_estimator

GAUSSIAN = ["ekf", "ekf_compass", "ckf", "ickf"]


@pytest.mark.parametrize("name", GAUSSIAN)
def test_long_replay_keeps_covariance_symmetric_psd_and_wraps_heading(name):
    log = loop_log(n_landmarks=25, n_steps=10_001, seed=6, loops=100)
    assert log.n_steps == 10_001
    true_heading = log.true_pose[:, 2]
    assert np.any(true_heading > 3.0) and np.any(true_heading < -3.0)   # crosses +-pi
    est = make_estimator(name)
    errors = []

    def check(e, k):
        assert is_symmetric_psd(e.covariance), k
        pose = e.pose
        assert -math.pi <= pose[2] < math.pi
        errors.append((np.hypot(*(pose[:2] - log.true_pose[k, :2])), abs(wrap(pose[2] - true_heading[k]))))

    run(est, log, every=250, check=check)
    errors = np.array(errors)
    assert np.all(np.isfinite(est.mean))
    assert errors[:, 0].max() < 3.0
    assert errors[:, 1].max() < math.radians(5.0)
    assert est.stats.covariance_repairs == 0


@pytest.mark.parametrize("name", GAUSSIAN)
def test_unknown_association_maps_as_many_landmarks_as_known(name):
    log = loop_log(n_landmarks=15, n_steps=1500, seed=7)
    known = run(make_estimator(name), log)
    unknown = run(make_estimator(name, known_association=False), log)
    assert unknown.n_landmarks == known.n_landmarks == len(set(log.det_id.tolist()))
    np.testing.assert_array_equal(unknown.landmark_ids, np.arange(unknown.n_landmarks))
    # same landmarks, same places (matched by nearest estimate)
    d = np.linalg.norm(unknown.landmark_means[:, None] - known.landmark_means[None], axis=2)
    assert d.min(axis=1).max() < 0.5


# -- the lazy-prediction rewrite against the step-by-step implementation it replaced --------
@pytest.fixture(scope="module")
def legacy_ref():
    with np.load(legacy_oracles.GAUSSIAN_FILE, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("name, case", sorted(legacy_oracles.GAUSSIAN_CASES))
def test_replay_equals_the_previous_implementation_to_round_off(legacy_ref, name, case):
    # Against the old implementation's replays (tests/lmkf/data/legacy_gaussian.npz, recorded
    # from the tag oracle-legacy-v1 by tests/lmkf/legacy_oracles.py). Round-off only: EKF agrees
    # to ~1e-14. The cubature filters agree to ~1e-12 m, and their position covariance to ~2e-9
    # of its scale: after the first prediction P_vv is singular up to round-off, so which
    # square root the rule uses (Cholesky or eigen) turns on the sign of a 1e-21 pivot, and the
    # cubature rule depends on the square root at third order.
    import json

    from lmkf_gym.lmkf.replay import replay
    log = legacy_oracles.stored_log("gaussian")
    assert str(legacy_ref["log_digest"]) == legacy_oracles.log_digest(log), \
        "the stored log is not the one the reference was recorded on (regenerate: legacy_oracles.py)"
    new = replay(log, make_estimator(name, capacity_landmarks=4, **legacy_oracles.GAUSSIAN_CASES[name, case]))
    old = {k.split("/")[-1]: v for k, v in legacy_ref.items() if k.startswith(f"{name}/{case}/")}
    assert new.stats == json.loads(str(old["stats"]))
    d = new.pose - old["pose"]
    d[:, 2] = wrap(d[:, 2])
    assert np.abs(d).max() < 1e-10
    scale = np.abs(old["position_cov"]).max(axis=(1, 2))
    assert np.all(np.abs(new.position_cov - old["position_cov"]).max(axis=(1, 2)) <= 1e-8 * scale)
    np.testing.assert_array_equal(new.map_ids, old["map_ids"])
    np.testing.assert_allclose(new.map_means, old["map_means"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(new.map_covs, old["map_covs"], rtol=1e-9, atol=1e-12)
    assert new.map_ids.shape[0] == 15 and new.stats["updates"] == 30     # the whole map, every epoch


def test_the_stored_log_is_what_the_generator_draws_to_round_off():
    # the replays above run on the stored log; today's generator must still draw it (to the
    # last bits, which differ between CPUs: legacy_oracles' docstring)
    assert legacy_oracles.same_log_to_round_off(legacy_oracles.gaussian_log(),
                                                legacy_oracles.stored_log("gaussian")) is None


# -- numerically valid under extreme valid input (issue 12), the minimal failing cases -------
def _det(r, b, h=float("nan")):
    return Detections(np.array(r, dtype=float), np.array(b, dtype=float), None, heading_rad=h)


def test_ickf_precise_range_and_vague_bearing_stays_psd():
    # was: eigenvalue -61 of the full covariance, unrepaired (the push-through solve). The
    # issue's ranges were 0, which clean_detections now drops; 1e-9 m gave -44 before the fix.
    est = make_estimator("ickf", sigma_v_mps=1e-6, sigma_theta_rad=1e-6, sigma_r_m=1e-6,
                         sigma_G_rad=1.0, sigma_phi_rad=10.0, wheelbase_m=2.0, known_association=False)
    est.update(_det([30.709, 57.028], [-2.2358, 2.8189], 0.0))
    est.predict(Control(3.0, 0.0, 0.0), 10.0)
    est.update(_det([1e-9] * 4, [math.pi] * 4, 0.0))
    assert est.stats.detections_used == 6               # the four were fused, not dropped
    assert state_violation(est) is None
    assert est.stats.covariance_repairs == 0


def test_ickf_detection_at_the_sensor_after_a_long_turn_raises_nothing():
    # was: numpy.linalg.LinAlgError: Singular matrix
    est = make_estimator("ickf", sigma_v_mps=1e-6, sigma_theta_rad=1e-6, sigma_r_m=1e-6,
                         sigma_G_rad=1e-6, sigma_phi_rad=1.0, wheelbase_m=2.0)
    est.update(_det([1e4], [1.25], math.pi))
    est.predict(Control(50.0, 1.5, math.pi), 100.0)
    est.update(_det([0.0], [math.pi]))
    assert state_violation(est) is None


def test_ekf_compass_precise_heading_after_a_vague_turn_keeps_pose_cov_psd():
    # was: pose_cov eigenvalue -1.5e-8 at a scale of 1.4e-8 (P - k k^T S cancels)
    est = make_estimator("ekf_compass", sigma_v_mps=1e-6, sigma_theta_rad=1e-6, sigma_r_m=1e-6,
                         sigma_G_rad=1.0, sigma_phi_rad=1e-6)
    est.predict(Control(50.0, 0.52, math.pi), 100.0)
    est.predict(Control(0.0, 0.0, math.pi), 1e-9)
    assert state_violation(est) is None
    # the heading is known to sigma_theta, the position to the speed noise over the step
    P = est.pose_cov
    assert P[2, 2] == pytest.approx(1e-12, rel=1e-6)
    assert 0.5e-8 < P[0, 0] + P[1, 1] < 2e-8          # (sigma_v dt)^2 = 1e-8


@pytest.mark.parametrize("name", GAUSSIAN)
def test_absurd_motion_is_refused_with_the_state_unchanged(name):
    est = run(make_estimator(name), loop_log(n_landmarks=6, n_steps=60, seed=3))
    x, P = est.mean, est.covariance
    with pytest.raises(StateOverflowError, match="v dt"):
        est.predict(Control(1e155, 0.1, 0.0), 1.0)
    assert isinstance(StateOverflowError("x"), ValueError)
    np.testing.assert_array_equal(est.mean, x)
    np.testing.assert_array_equal(est.covariance, P)
    est.predict(Control(1.0, 0.1, 0.0), 0.1)            # and it carries on
    assert state_violation(est) is None


@pytest.mark.parametrize("name", GAUSSIAN)
def test_views_while_a_prediction_is_pending_equal_the_synchronised_state(name):
    est = run(make_estimator(name), loop_log(n_landmarks=8, n_steps=75, seed=4))
    assert est.map.pending                      # the last call was a predict
    views = (est.pose, est.pose_cov, est.landmark_means, est.landmark_covs, est.estimate_row())
    est.map.sync()
    P = est.covariance
    np.testing.assert_array_equal(views[0], est.pose)
    np.testing.assert_array_equal(views[1], est.pose_cov)
    np.testing.assert_allclose(views[2], est.landmark_means, rtol=0, atol=1e-12)
    np.testing.assert_allclose(views[3], est.landmark_covs, rtol=0, atol=1e-15)
    assert views[4] == (*est.pose, P[0, 0], P[0, 1], P[1, 1])
