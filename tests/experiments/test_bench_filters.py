"""experiments/bench/filters.py: the measuring functions run and report sane numbers (a smoke
test with tiny sizes; the benchmark itself is not a timed test)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from lmkf_gym.experiments.bench import filters as B
from lmkf_gym.envs.sensor_noise import with_noise

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lmkf"))
from lmkf_scenes import square_log  # noqa: E402


def test_scaling_measures_every_size_and_fits_the_exponent_of_the_times(monkeypatch):
    # scripted times: predict constant, update growing as n^2 -> exponents exactly 0 and 2
    sizes = (20, 40, 80)
    law = iter([(n, kind) for n in sizes for kind in ("pred", "upd")])
    calls = []

    def scripted(fn, *args, **kwargs):
        fn()  # the measured call must run
        n, kind = next(law)
        calls.append((n, kind))
        return 1e-6 if kind == "pred" else 1e-9 * n ** 2

    monkeypatch.setattr(B, "_best_time", scripted)
    pred, upd, ep, eu = B.scaling("lmkf", sizes, quick=True)
    assert len(calls) == 6 and set(pred) == set(upd) == set(sizes)
    assert upd[40] == pytest.approx(1.6e-6) and pred[80] == pytest.approx(1e-6)
    assert ep == pytest.approx(0.0, abs=1e-9) and eu == pytest.approx(2.0, abs=1e-9)


def test_estimator_with_map_initialises_each_landmark_from_its_detection():
    # from the known start (zero pose covariance, heading 0): l = r [cos b, sin b] with covariance
    # J diag(sigma_r^2, var_b) J^T, var_b = sigma_phi^2 (EKF) or sigma_phi^2 + sigma_theta^2 (LMKF,
    # which converts with the compass heading, eq. 17); UnFS's unscented initialisation is close
    r, b, _ = B._map_detections(30)
    xy = np.c_[r * np.cos(b), r * np.sin(b)]
    for name, rel, cov_tol in (("lmkf", 1e-9, (1e-9, 1e-12)), ("ekf", 1e-9, (1e-9, 1e-12)), ("unfs", 5e-3, (1e-2, 1e-5))):
        est = B._estimator_with_map(name, 30)
        c = est.config
        var_b = c.sigma_phi_rad ** 2 + (c.sigma_theta_rad ** 2 if name == "lmkf" else 0.0)
        J = np.stack([np.c_[np.cos(b), -r * np.sin(b)], np.c_[np.sin(b), r * np.cos(b)]], axis=1)
        cov = J @ np.diag([c.sigma_r_m ** 2, var_b]) @ J.transpose(0, 2, 1)
        assert est.n_landmarks == 30
        np.testing.assert_allclose(est.landmark_means, xy, rtol=rel, atol=rel * 30)
        np.testing.assert_allclose(est.landmark_covs, cov, rtol=cov_tol[0], atol=cov_tol[1])


def test_dense_kf_of_the_benchmark_is_the_same_update_as_lmkf():
    from lmkf_gym.lmkf.estimator import Detections
    kf, z, est = B.dense_kf(10)
    kf.update(z)
    r, b, _ = B._map_detections(10)
    est.update(Detections(r[:1], b[:1], np.array([0]), heading_rad=0.0))
    np.testing.assert_allclose(kf.x.ravel(), est.mean, atol=1e-12)
    np.testing.assert_allclose(kf.P, est.covariance, atol=1e-12)
    assert 0 < B.dense_kf_update_time(10) < 1.0


def test_replays_report_the_accuracy_of_the_seed_0_replay_and_a_time_per_estimator():
    import lmkf_gym.lmkf as lmkf
    log = square_log(300)
    wall, cpu, rmse = B.replays(["lmkf", "ekf"], log, rounds=1)
    assert set(wall) == set(cpu) == set(rmse) == {"lmkf", "ekf"}
    for name in ("lmkf", "ekf"):
        ref = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 0), name, seed=0).metrics["rmse_position_m"]
        assert rmse[name] == pytest.approx(ref, rel=1e-12)
    assert all(t > 0 for t in (*wall.values(), *cpu.values()))


def test_estimator_with_map_refuses_a_map_of_the_wrong_size(monkeypatch):
    monkeypatch.setattr(B, "_map_detections", lambda n, seed=0: (np.full(n, 5.0), np.zeros(n), np.zeros(n, int)))
    with pytest.raises(RuntimeError, match="expected 4 landmarks"):
        B._estimator_with_map("lmkf", 4)


def test_profile_names_where_the_ekf_replay_spends_its_time():
    rows = B.profile("ekf", square_log(300), top=20)
    names = [r[0] for r in rows]
    assert "ekf.predict" in names and "gaussian_map.update" in names
    cum = dict((r[0], r[1]) for r in rows)
    assert 0 < cum["ekf.predict"] < 1 and 0 < cum["gaussian_map.update"] < 1
    assert all(0 <= own <= c <= 1 and calls > 0 for _, c, own, calls in rows)
