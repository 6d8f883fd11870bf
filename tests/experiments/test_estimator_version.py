"""The estimator version stored with every row covers the lmkf code the estimator runs."""

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.sweeps.tasks import estimator_sources, estimator_version


def test_the_sources_of_an_estimator_follow_its_imports():
    ekf = estimator_sources("ekf")
    assert {"ekf", "gaussian_map", "association", "vehicle", "replay", "metrics"} <= set(ekf)
    assert "lmkf_filter" not in ekf and "unfs" not in ekf
    assert {"lmkf_filter", "whitened_update"} <= set(estimator_sources("lmkf"))


def test_versions_are_short_hashes_that_differ_between_estimators():
    versions = {n: estimator_version(n) for n in lmkf.ESTIMATORS}
    assert all(len(v) == 12 and int(v, 16) >= 0 for v in versions.values())
    assert versions["ekf"] != versions["lmkf"]
    # lmkf_nosteer is a class in LMKF's module: the same code, the same version
    assert versions["lmkf_nosteer"] == versions["lmkf"]
