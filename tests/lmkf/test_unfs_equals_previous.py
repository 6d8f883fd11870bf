"""lmkf/unfs.py after the speed rewrite (issue 11 sec. 3) computes what it computed before, to
round-off: replays of noisy logs compared with the reference trajectories of the old
implementation (``tests/lmkf/data/legacy_unfs.npz``, recorded from the tag oracle-legacy-v1 by
``tests/lmkf/legacy_oracles.py``): every particle's pose, pose covariance, log-weight, landmark
means, covariances and ids after every update, the recorded estimate (``estimate_row`` against
the old ``pose`` / ``position_cov``) at every step, the map views and the counters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import legacy_oracles as oracles
from lmkf_gym.lmkf.estimator import Control
from lmkf_gym.lmkf.estimator import Detections
from lmkf_gym.lmkf.unfs import UnFSConfig, UnscentedFastSLAM

TOL = 1e-9


@pytest.fixture(scope="module")
def ref():
    with np.load(oracles.UNFS_FILE, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _state_diff(new, old: dict) -> float:
    """Largest absolute difference between the particle set and a stored one (headings wrapped)."""
    assert np.array_equal(new.nlm, old["nlm"])
    d = [np.abs(_wrap(new.xv[:, 2] - old["xv"][:, 2])).max(), np.abs(new.xv[:, :2] - old["xv"][:, :2]).max(),
         np.abs(new.Pv - old["Pv"]).max(), np.abs(np.exp(new.logw) - np.exp(old["logw"])).max()]
    n = old["lm"].shape[1]
    for i in range(new.n_particles):
        k = int(new.nlm[i])
        d.append(np.abs(new.lm[i, :k] - old["lm"][i, :k]).max() if k else 0.0)
        d.append(np.abs(new.lP[i, :k] - old["lP"][i, :k]).max() if k else 0.0)
    assert np.array_equal(new.slot_id[:, :n], old["slot_id"])
    return float(max(d))


def _estimate_diff(new, old_row) -> float:
    d = np.array(new.estimate_row()) - old_row
    d[2] = _wrap(d[2])
    return float(np.abs(d).max())


def _stats_equal(new, stored, skip=()):
    a, b = new.stats.as_dict(), json.loads(str(stored))
    assert {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


def replay_against(ref, case: str) -> dict:
    """Replay the case's log through the current UnFS (replay's order: update, record,
    predict); the largest differences from the stored trajectory."""
    log = oracles.stored_log(oracles.unfs_log_name(case))
    p = f"{case}/"
    assert str(ref[p + "log_digest"]) == oracles.log_digest(log), \
        "the stored log is not the one the reference was recorded on (regenerate: legacy_oracles.py)"
    assert oracles.same_log_to_round_off(oracles.unfs_log(case), log) is None, \
        "the log generator no longer draws the stored log (to round-off)"
    new = UnscentedFastSLAM(oracles.unfs_config(log, case))
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    state = est = 0.0
    ties = 0
    for k in range(log.n_steps):
        if k in epochs:
            j = epochs[k]
            _, r, b, i = log.epoch(j)
            old_logw = ref[p + "prelogw"][j]
            old_best = int(np.argmax(old_logw))
            if new.best_particle != old_best:              # weights equal to round-off
                assert abs(old_logw[new.best_particle] - old_logw[old_best]) <= TOL
                ties += 1
            new.update(Detections(r, b, i, heading_rad=log.heading[k]))
            state = max(state, _state_diff(new, oracles.take(ref, p + "epoch_", j)))
        est = max(est, _estimate_diff(new, ref[p + "estimate"][k]))
        new.predict(Control(float(log.speed[k]), float(log.steering[k]), float(log.heading[k])), float(log.dt[k]))
    state = max(state, float(np.abs(new.xv - ref[p + "final_xv"]).max()), float(np.abs(new.Pv - ref[p + "final_Pv"]).max()))
    # the views of the map: the best particle's, the same one unless two weights tie (particles
    # equal in exact arithmetic, e.g. uniform weights, are ordered by round-off)
    old_logw = ref[p + "final_logw"]
    best = int(np.argmax(old_logw))
    if new.best_particle != best:
        assert old_logw[best] - old_logw[new.best_particle] <= TOL
        new.logw = old_logw.copy()                                  # read the same particle's map
    assert np.array_equal(new.landmark_ids, ref[p + "landmark_ids"])
    map_diff = float(np.abs(new.landmark_means - ref[p + "landmark_means"]).max(initial=0.0))
    map_diff = max(map_diff, float(np.abs(new.landmark_covs - ref[p + "landmark_covs"]).max(initial=0.0)))
    pose_diff = float(np.abs(np.concatenate([new.pose - ref[p + "pose"],
                                             (new.pose_cov - ref[p + "pose_cov"]).ravel()])).max())
    # the counters; those of the best particle's detections only when no tie reordered it
    _stats_equal(new, ref[p + "stats"],
                 skip=("detections_used", "associations_rejected", "landmarks_added") if ties else ())
    return dict(state=state, estimate=est, map=map_diff, pose_views=pose_diff,
                resamples=new.stats.resamples, landmarks=new.n_landmarks, ties=ties)


@pytest.mark.parametrize("case", [c for c in oracles.UNFS_CASES if c != "large-noise"])
def test_replay_equals_the_previous_implementation_to_round_off(ref, case):
    d = replay_against(ref, case)
    assert d["resamples"] > 0 or case == "one-particle"          # the resampling path ran
    assert d["landmarks"] > 40
    for key in ("state", "estimate", "map", "pose_views"):
        assert d[key] <= TOL, (key, d)


def test_large_noise_takes_the_general_paths_and_still_equals(ref):
    d = replay_against(ref, "large-noise")
    for key in ("state", "estimate", "map", "pose_views"):
        assert d[key] <= TOL, (key, d)


@pytest.mark.parametrize("case", sorted(oracles.UNFS_SPREADS))
def test_spreads_beyond_pi_take_the_wrapped_branches_and_still_equal(ref, case):
    # headings known to ~1.5 rad, landmarks near the sensor: sigma headings and bearings
    # spread beyond pi in the prediction, the proposal and the landmark update
    new = UnscentedFastSLAM(UnFSConfig(**oracles.spread_config(case)))
    dets, states = oracles.spread_inputs()
    new.update(dets)
    p = f"{case}/"
    for step, (xv, Pv) in enumerate(states):
        new.xv, new.Pv = xv.copy(), Pv.copy()
        new.predict(Control(2.0, 0.4), 0.5)
        assert _state_diff(new, oracles.take(ref, p + "call_", 2 * step)) <= TOL
        new.Pv = Pv.copy()
        new.update(dets)
        assert _state_diff(new, oracles.take(ref, p + "call_", 2 * step + 1)) <= TOL
        assert _estimate_diff(new, ref[p + "estimate"][step]) <= TOL
    _stats_equal(new, ref[p + "stats"])


def test_the_reference_is_not_trivially_met(ref):
    """The comparison can fail: a 1e-6 m change in one particle's landmark is caught."""
    snap = oracles.take(ref, "default/epoch_", 10)
    est = UnscentedFastSLAM(UnFSConfig(n_particles=snap["xv"].shape[0]))
    est.xv, est.Pv, est.logw, est.nlm = snap["xv"].copy(), snap["Pv"].copy(), snap["logw"].copy(), snap["nlm"].copy()
    n = snap["lm"].shape[1]
    est.lm, est.lP = np.zeros((est.n_particles, n, 2)), np.zeros((est.n_particles, n, 2, 2))
    est.slot_id = snap["slot_id"].copy()
    est.lm[:], est.lP[:] = snap["lm"], snap["lP"]
    assert _state_diff(est, snap) == 0.0
    est.lm[0, 0, 0] += 1e-6
    assert _state_diff(est, snap) > TOL
