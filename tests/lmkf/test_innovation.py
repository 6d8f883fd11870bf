"""After an update every estimator reports the innovations it fused and their covariance S
(``Estimator.innovation`` / ``innovation_cov``, as filterpy's ``y`` and ``S``); checked by
the NIS: on a log whose noise the filter assumes, nu^T S^-1 nu averages 2 per detection."""

import numpy as np
import pytest

from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.replay import build_estimator
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise

#: estimators consistent on this log: the mean NIS of 2-d innovations must be 2 (band below);
#: measured 1.92 (lmkf), 1.96 (lmkf_corr), 1.97 (ekf), 1.98 (ekf_compass), 1.97 (ckf), 1.90 (ickf)
CONSISTENT = ("lmkf", "lmkf_corr", "ekf", "ekf_compass", "ckf", "ickf")
#: the others report their innovations too; their NIS is what it is (lmkf_nosteer ignores G,
#: a 5-particle UnFS is overconfident): only above 1 and finite
REPORTING = CONSISTENT + ("lmkf_nosteer", "unfs")


def _nis_samples(name, seeds=(0, 1, 2)):
    out, sizes = [], []
    for seed in seeds:
        log = with_noise(square_log(1200), NoiseConfig(), seed=seed)
        est = build_estimator(name, log)
        epoch = {int(k): j for j, k in enumerate(log.obs_steps)}
        for k in range(log.n_steps):
            if k in epoch:
                _, r, b, i = log.epoch(epoch[k])
                used = est.stats.detections_used
                est.update(Detections(r, b, i, heading_rad=log.heading[k]))
                nu, S = est.innovation, est.innovation_cov
                assert S.shape == (nu.size, nu.size) and np.array_equal(S, S.T)
                sizes.append((nu.size, est.stats.detections_used - used))
                for q in range(0, nu.size, 2):
                    blk = S[q:q + 2, q:q + 2]
                    assert np.all(np.linalg.eigvalsh(blk) > 0)
                    out.append(float(nu[q:q + 2] @ np.linalg.solve(blk, nu[q:q + 2])))
            est.predict(Control(log.speed[k], log.steering[k], log.heading[k]), log.dt[k])
    return np.array(out), sizes


@pytest.mark.parametrize("name", REPORTING)
def test_innovations_are_reported_and_well_formed(name):
    nis, sizes = _nis_samples(name, seeds=(0,))
    assert nis.size > 300
    assert np.all(np.isfinite(nis)) and nis.mean() > 1.0
    # re-observations only (new landmarks have no innovation): 2 numbers per fused detection
    assert all(n % 2 == 0 and n // 2 <= used for n, used in sizes)


@pytest.mark.parametrize("name", CONSISTENT)
def test_mean_nis_is_two_for_a_consistent_filter(name):
    """~1100 innovations: the mean of chi2(2) samples has a standard error of ~0.06; the band
    [1.7, 2.3] fails for an S wrong by a factor 2 (mean NIS 1 or 4)."""
    nis, _ = _nis_samples(name)
    assert 1.7 < nis.mean() < 2.3, nis.mean()


def test_an_update_without_matches_reports_nothing():
    log = square_log(200)
    est = build_estimator("lmkf", log)
    est.update(Detections(np.array([5.0]), np.array([0.1]), np.array([0]), heading_rad=0.0))  # new
    assert est.innovation.size == 0 and est.innovation_cov.shape == (0, 0)
