"""Each estimator's capability attributes say what it does, and the registry's one builder and
one name check serve every caller (issue 9, section 1)."""

import math

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.association import repeated_ids
from lmkf_gym.lmkf.estimator import CAPABILITIES, Control, Detections

LANDMARKS = np.array([[10.0, 3.0], [12.0, -4.0], [20.0, 1.0]])


def _detections(pose, ids=(0, 1, 2), heading=None):
    x, y, th = pose
    d = LANDMARKS[list(ids)] - [x, y]
    r = np.hypot(d[:, 0], d[:, 1])
    b = np.arctan2(d[:, 1], d[:, 0]) - th
    return Detections(r, (b + np.pi) % (2 * np.pi) - np.pi, np.asarray(ids),
                      heading_rad=th if heading is None else heading)


def _built(name, **kw):
    return lmkf.build(name, lmkf.NoiseConfig(), wheelbase_m=2.0, initial_pose=(0.0, 0.0, 0.0), seed=3, **kw)


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_capabilities_are_booleans_on_the_class(name):
    cls = lmkf.estimator_class(name)
    caps = cls.capabilities()
    assert set(caps) == set(CAPABILITIES) and all(isinstance(getattr(cls, k), bool) for k in CAPABILITIES)
    assert cls.label and cls.label != "estimator"


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_has_estimate_row_and_is_smoother_say_which_methods_the_class_has(name):
    cls = lmkf.estimator_class(name)
    assert cls.has_estimate_row == callable(getattr(cls, "estimate_row", None))
    assert cls.is_smoother == callable(getattr(cls, "batch_solve", None))
    if cls.has_estimate_row:   # the row is the pose and the (x, y) covariance
        est = _built(name)
        est.update(_detections((0.0, 0.0, 0.0)))
        est.predict(Control(1.0, 0.1, 0.05), 0.1)
        row = est.estimate_row()
        P = est.position_cov
        np.testing.assert_allclose(row, [*est.pose, P[0, 0], P[0, 1], P[1, 1]], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_has_heading_state_is_the_pose_covariance_shape(name):
    est = _built(name)
    est.update(_detections((0.0, 0.0, 0.0)))
    est.predict(Control(2.0, 0.1, 0.0), 0.1)
    assert est.pose_cov.shape == ((3, 3) if est.has_heading_state else (2, 2))
    assert est.pose_dim == est.pose_cov.shape[0]


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_map_fixed_in_predict_means_predict_leaves_the_map(name):
    est = _built(name)
    est.predict(Control(2.0, 0.05, 0.0), 0.5)     # pose uncertain first: the map correlates with it
    est.update(_detections((1.0, 0.02, 0.02)))
    est.predict(Control(2.0, 0.05, 0.0), 0.1)
    m0, c0 = est.landmark_means, est.landmark_covs
    est.predict(Control(2.0, 0.05, 0.01), 0.1)
    unchanged = np.array_equal(m0, est.landmark_means) and np.array_equal(c0, est.landmark_covs)
    if est.map_fixed_in_predict:
        assert unchanged
    elif est.builds_map:
        # the flag is not merely conservative: this estimator's predict does move the map
        assert not unchanged


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_uses_rng_means_a_seed_field_that_changes_the_result(name):
    cls = lmkf.estimator_class(name)
    assert cls.uses_rng == ("seed" in cls.config_class.field_names())

    def run(seed):
        est = lmkf.build(name, lmkf.NoiseConfig(), wheelbase_m=2.0, seed=seed)
        pose = (0.0, 0.0, 0.0)
        for _ in range(5):
            est.update(_detections(pose))
            est.predict(Control(2.0, 0.0, 0.0), 0.5)
        return est.pose

    np.testing.assert_array_equal(run(1), run(1))
    assert (not np.array_equal(run(1), run(2))) == cls.uses_rng


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_uses_compass_means_the_heading_input_matters(name):
    def run(compass):
        est = _built(name)
        for _ in range(3):
            est.update(_detections((0.0, 0.0, 0.0), heading=compass))
            est.predict(Control(2.0, 0.0, compass), 0.1)
        return np.r_[est.pose[:2], est.position_cov.ravel()]

    changed = not np.allclose(run(0.0), run(0.05), rtol=0, atol=1e-12)
    assert changed == lmkf.estimator_class(name).uses_compass


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_builds_map(name):
    est = _built(name)
    est.update(_detections((0.0, 0.0, 0.0)))
    assert (est.n_landmarks == 3) == est.builds_map
    assert est.n_landmarks in (0, 3)


def test_slam_estimators_are_those_that_build_a_map():
    assert "dead_reckoning" in lmkf.ESTIMATORS and "dead_reckoning" not in lmkf.slam_estimators()
    assert {"lmkf", "lmkf_nosteer", "ekf_compass"} <= set(lmkf.slam_estimators())


# -- one rule for repeated ids --------------------------------------------------------------
def test_repeated_ids_marks_later_repeats_of_known_ids_only():
    np.testing.assert_array_equal(repeated_ids([3, -1, 3, 5, -1, 5, 3]),
                                  [False, False, True, False, False, True, True])
    assert not repeated_ids([]).any()


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
@pytest.mark.parametrize("when", ["new", "mapped"])
def test_a_repeated_id_in_one_epoch_is_dropped_by_every_estimator(name, when):
    """The same data for every filter: an epoch that shows id 1 twice gives exactly the state of
    the epoch without the repeat, and the repeat is counted as dropped."""
    once, twice = _built(name), _built(name)
    if when == "mapped":
        for est in (once, twice):
            est.update(_detections((0.0, 0.0, 0.0)))
            est.predict(Control(1.0, 0.0, 0.0), 0.1)
    pose = (0.1, 0.0, 0.0)
    d = _detections(pose)
    once.update(d)
    dup = Detections(np.r_[d.ranges, d.ranges[1] + 0.3], np.r_[d.bearings, d.bearings[1] - 0.01],
                     np.r_[d.ids, 1], heading_rad=d.heading_rad)
    dropped0 = twice.stats.detections_dropped
    twice.update(dup)
    np.testing.assert_array_equal(once.pose, twice.pose)
    np.testing.assert_array_equal(once.pose_cov, twice.pose_cov)
    np.testing.assert_array_equal(once.landmark_means, twice.landmark_means)
    if twice.builds_map:
        assert twice.stats.detections_dropped - dropped0 == 1


# -- registry -------------------------------------------------------------------------------
def test_check_names_one_message_with_the_valid_choices():
    assert lmkf.check_names("lmkf, ekf") == ("lmkf", "ekf")
    for bad, match in (("", "no estimator"), ("lmkf,nope", "unknown estimator.*'nope'.*valid choices: lmkf"),
                       ("ekf,ekf", "listed twice")):
        with pytest.raises(ValueError, match=match):
            lmkf.check_names(bad, field="--estimators")
    with pytest.raises(ValueError, match="valid choices"):
        lmkf.estimator_class("EKF")


def test_build_assumes_the_noise_and_geometry_and_seeds_only_rng_estimators():
    noise = lmkf.NoiseConfig.from_degrees(sigma_v_mps=0.3, sigma_G_deg=3, sigma_theta_deg=2, sigma_r_m=0.2,
                                          sigma_phi_deg=1.5)
    est = lmkf.build("ekf", noise, wheelbase_m=4.0, initial_pose=(1.0, 2.0, 0.5), seed=7)
    cfg = est.config
    assert (cfg.sigma_v_mps, cfg.sigma_r_m, cfg.wheelbase_m, cfg.initial_pose) == (0.3, 0.2, 4.0, (1.0, 2.0, 0.5))
    assert cfg.sigma_G_rad == pytest.approx(math.radians(3))
    assert lmkf.build("unfs", noise, seed=7).config.seed == 7
    assert lmkf.build("unfs", noise).config.seed == lmkf.estimator_class("unfs").config_class().seed
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        lmkf.build("unfs", noise, seed=-1)
    with pytest.raises(ValueError, match="valid fields"):
        lmkf.build("lmkf", noise, not_a_field=1)


def test_the_plug_in_example_of_the_docs_runs():
    """docs/estimators.md's example estimator, executed as written: it replays a log."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "docs" / "estimators.md").read_text()
    block = text.split("<!-- example: plug-in -->", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(block, "docs/estimators.md", "exec"), scope)
    result = scope["result"]
    assert result.estimator == "compass_odometry"
    # dead reckoning with a 1-degree compass over 200 m: metres of drift, not kilometres, not 0
    assert 0.01 < result.summary()["rmse_position_m"] < 20.0


def test_the_capability_table_of_the_docs_matches_the_classes():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "docs" / "estimators.md").read_text()
    lines = [ln for ln in text.splitlines() if ln.startswith("| name | label |")]
    assert lines, "capability table missing from docs/estimators.md"
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for ln in text.splitlines():
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if ln.startswith("| `") and len(cells) == len(header):
            rows[cells[0].strip("`")] = dict(zip(header, cells))
    for name in lmkf.ESTIMATORS:
        cls = lmkf.estimator_class(name)
        row = rows[name]
        assert row["label"] == cls.label
        for cap in CAPABILITIES:
            assert row[cap].startswith("yes") == getattr(cls, cap), (name, cap)
