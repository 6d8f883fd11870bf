"""lmkf/unfs.py after the speed rewrite (issue 11 sec. 3) computes what it computed before, to
round-off: lock-step replays of noisy logs through the rewritten estimator and the frozen copy
(tests/lmkf/legacy_unfs.py, commit d7e3edf), comparing every particle's pose, pose covariance,
log-weight, landmark means and covariances after every update and prediction, the recorded
estimate (``estimate_row`` against the old ``pose`` / ``position_cov``) and the counters.

``python tests/lmkf/test_unfs_equals_previous.py LOG.npz`` runs the same comparison on a cached
closed-loop log (e.g. the MuJoCo log of ``lmkf-gym bench filters``) and prints the differences."""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest

import legacy_unfs
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.replay import build_estimator
from lmkf_gym.lmkf.unfs import UnFSConfig, UnscentedFastSLAM
from lmkf_scenes import square_log

TOL = 1e-9


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _pair(log, **cfg):
    base = build_estimator("unfs", log, seed=0).config          # the log's noise and geometry
    new = UnscentedFastSLAM(dataclasses.replace(base, **cfg))    # (an offset the log lacks is fine here)
    old = legacy_unfs.UnscentedFastSLAM(legacy_unfs.UnFSConfig(**dataclasses.asdict(new.config)))
    return new, old


def _state_diff(new, old) -> float:
    """Largest absolute difference between the two particle sets (headings wrapped)."""
    assert np.array_equal(new.nlm, old.nlm)
    n = int(new.nlm.max())
    d = [np.abs(_wrap(new.xv[:, 2] - old.xv[:, 2])).max(), np.abs(new.xv[:, :2] - old.xv[:, :2]).max(),
         np.abs(new.Pv - old.Pv).max(), np.abs(np.exp(new.logw) - np.exp(old.logw)).max()]
    if n:
        for i in range(new.n_particles):
            k = int(new.nlm[i])
            d.append(np.abs(new.lm[i, :k] - old.lm[i, :k]).max() if k else 0.0)
            d.append(np.abs(new.lP[i, :k] - old.lP[i, :k]).max() if k else 0.0)
        assert np.array_equal(new.slot_id[:, :n], old.slot_id[:, :n])
    return float(max(d))


def _estimate_diff(new, old) -> float:
    row = np.array(new.estimate_row())
    ref = np.concatenate([old.pose, old.position_cov.reshape(4)[[0, 1, 3]]])
    d = row - ref
    d[2] = _wrap(d[2])
    return float(np.abs(d).max())


def lockstep(log, **cfg) -> dict:
    """Replay ``log`` through both implementations in lock step (replay's order: update,
    record, predict); the largest differences of the particle states and of the estimates."""
    new, old = _pair(log, **cfg)
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    state = est = 0.0
    ties = 0
    for k in range(log.n_steps):
        if k in epochs:
            _, r, b, i = log.epoch(epochs[k])
            if new.best_particle != old.best_particle:          # weights equal to round-off
                assert abs(old.logw[new.best_particle] - old.logw[old.best_particle]) <= TOL
                ties += 1
            new.update(Detections(r, b, i, heading_rad=log.heading[k]))
            old.update(Detections(r, b, i, heading_rad=log.heading[k]))
            state = max(state, _state_diff(new, old))
        est = max(est, _estimate_diff(new, old))
        control = Control(float(log.speed[k]), float(log.steering[k]), float(log.heading[k]))
        new.predict(control, float(log.dt[k]))
        old.predict(control, float(log.dt[k]))
        state = max(state, _state_diff(new, old))
    # the views of the map: the best particle's, the same one unless two weights tie (particles
    # equal in exact arithmetic, e.g. uniform weights, are ordered by round-off)
    best = old.best_particle
    if new.best_particle != best:
        assert old.logw[best] - old.logw[new.best_particle] <= TOL
        new.logw = old.logw.copy()                                  # read the same particle's map
    assert np.array_equal(new.landmark_ids, old.landmark_ids)
    map_diff = float(np.abs(new.landmark_means - old.landmark_means).max(initial=0.0))
    map_diff = max(map_diff, float(np.abs(new.landmark_covs - old.landmark_covs).max(initial=0.0)))
    pose_diff = float(np.abs(np.concatenate([new.pose - old.pose, (new.pose_cov - old.pose_cov).ravel()])).max())
    # the counters; those of the best particle's detections only when no tie reordered it
    per_best = ("detections_used", "associations_rejected", "landmarks_added") if ties else ()
    a, b = dataclasses.asdict(new.stats), dataclasses.asdict(old.stats)
    assert {k: v for k, v in a.items() if k not in per_best} == {k: v for k, v in b.items() if k not in per_best}
    return dict(state=state, estimate=est, map=map_diff, pose_views=pose_diff,
                resamples=new.stats.resamples, landmarks=new.n_landmarks, ties=ties)


CASES = [
    pytest.param({}, id="default"),
    pytest.param({"known_association": False, "sensor_offset_m": (0.5, -0.2)}, id="unknown-offset"),
    pytest.param({"proposal": "batch", "resampling": "systematic"}, id="batch-systematic"),
    pytest.param({"n_particles": 1, "lambda_shift_code": False}, id="one-particle"),
    pytest.param({"alpha": 0.3, "lambda_shift_code": False}, id="negative-wc0"),   # W_c^0 = -7.2
]


@pytest.mark.parametrize("cfg", CASES)
def test_replay_equals_the_previous_implementation_to_round_off(cfg):
    log = square_log(1500, loops=2).with_noise(NoiseConfig(), seed=4)
    d = lockstep(log, **cfg)
    assert d["resamples"] > 0 or cfg.get("n_particles") == 1     # the resampling path ran
    assert d["landmarks"] > 40
    for key in ("state", "estimate", "map", "pose_views"):
        assert d[key] <= TOL, (key, d)


def test_large_noise_takes_the_general_paths_and_still_equals():
    # heading spreads near pi (sigma_G = 0.8 rad, vague bearings): the wrapped-angle branches
    log = square_log(400).with_noise(NoiseConfig(), seed=2)
    d = lockstep(log, sigma_G_rad=0.8, sigma_phi_rad=0.6, sigma_v_mps=1.0)
    for key in ("state", "estimate", "map", "pose_views"):
        assert d[key] <= TOL, (key, d)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.7, 0.3)])
def test_spreads_beyond_pi_take_the_wrapped_branches_and_still_equal(offset):
    # headings known to ~1.5 rad, landmarks near the sensor: sigma headings and bearings
    # spread beyond pi in the prediction, the proposal and the landmark update
    cfg = dict(n_particles=4, sigma_G_rad=0.5, sigma_phi_rad=0.9, sigma_r_m=0.5, sensor_offset_m=offset)
    new = UnscentedFastSLAM(UnFSConfig(**cfg))
    old = legacy_unfs.UnscentedFastSLAM(legacy_unfs.UnFSConfig(**cfg))
    rng = np.random.default_rng(8)
    dets = Detections(np.array([1.5, 2.0, 4.0]), np.array([3.0, -2.9, 0.4]), np.array([0, 1, 2]))
    for e in (new, old):
        e.update(dets)
    for step in range(6):
        A = rng.standard_normal((4, 3, 3))
        Pv = A @ np.swapaxes(A, 1, 2) * 0.8 + np.diag([0.1, 0.1, 2.5])
        xv = np.column_stack([rng.normal(0, 0.3, (4, 2)), rng.uniform(-3.1, 3.1, 4)])
        for e in (new, old):
            e.xv, e.Pv = xv.copy(), Pv.copy()
            e.predict(Control(2.0, 0.4), 0.5)
        assert _state_diff(new, old) <= TOL
        for e in (new, old):
            e.Pv = Pv.copy()
            e.update(dets)
        assert _state_diff(new, old) <= TOL
        assert _estimate_diff(new, old) <= TOL
    assert dataclasses.asdict(new.stats) == dataclasses.asdict(old.stats)


if __name__ == "__main__":
    from lmkf_gym.experiments.sweeps.logs import load_cached
    cached = load_cached(sys.argv[1]).with_noise(NoiseConfig(), seed=0)
    print({"steps": cached.n_steps, **lockstep(cached)})
