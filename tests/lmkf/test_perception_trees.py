"""The tree extractor (lmkf.perception.trees) on synthetic scans with known circles and walls."""

import math

import numpy as np
import pytest

from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import noisy_scan
from lmkf_gym.lmkf.perception import TreeDetections, TreeExtractor, TreeExtractorConfig, extract_trees
from lmkf_gym.lmkf.perception.synthetic import beam_angles, synthetic_scan

NOISE = NoiseConfig(lidar_p_dropout=0.0)  # LMS-class default: sigma 10 mm, 10 mm quantisation
CFG = TreeExtractorConfig.from_noise(NOISE)


def _polar(x, y):
    return math.hypot(x, y), math.atan2(y, x)


def test_circles_are_recovered_exactly_without_noise():
    circles = [(10, 0, 0.3), (8, 5, 0.2), (15, -6, 0.4), (5, -3, 0.15), (20, 8, 0.3), (3, -8, 0.5)]
    det = extract_trees(synthetic_scan(circles), CFG)
    assert len(det) == len(circles)
    truth = sorted((math.hypot(x, y), math.atan2(y, x), 2 * r) for x, y, r in circles)
    np.testing.assert_allclose(det.ranges, [t[0] for t in truth], atol=1e-9)
    np.testing.assert_allclose(det.bearings, [t[1] for t in truth], atol=1e-10)
    np.testing.assert_allclose(det.diameters, [t[2] for t in truth], atol=1e-9)
    assert np.all(det.ids == -1) and np.all(det.rms_m < 1e-9)
    assert np.all(np.linalg.eigvalsh(det.covs) > 0) and np.all(det.diameter_vars > 0)


@pytest.mark.parametrize("x,y,R,max_bias_r,max_bias_b_deg", [
    (10.0, 0.0, 0.3, 0.004, 0.01),     # 7 beams
    (10.0, 3.0, 0.15, 0.004, 0.01),    # 4 beams
    (22.0, 5.0, 0.4, 0.008, 0.01),     # 4 beams at 22.6 m
])
def test_noisy_scans_give_small_bias_and_a_covariance_that_is_not_overconfident(x, y, R, max_bias_r, max_bias_b_deg):
    """600 noisy scans (LMS-class noise): the mean error is within the stated bounds (several
    standard errors above the bias measured here), and the mean NEES of (range, bearing) is
    between 0.4 and 2.5 (2 for an exact covariance; the fit's is conservative, never 2x
    overconfident)."""
    ex = TreeExtractor(CFG)
    clean = synthetic_scan([(x, y, R)])
    rt, bt = _polar(x, y)
    rng = np.random.default_rng(7)
    err, nees, found = [], [], 0
    for _ in range(600):
        det = ex(noisy_scan(clean, NOISE, rng))
        if len(det):
            found += 1
            e = np.array([det.ranges[0] - rt, det.bearings[0] - bt])
            err.append(e)
            nees.append(e @ np.linalg.solve(det.covs[0], e))
    err = np.array(err)
    assert found >= 0.97 * 600
    assert abs(err[:, 0].mean()) < max_bias_r
    assert abs(math.degrees(err[:, 1].mean())) < max_bias_b_deg
    assert err[:, 0].std() < 0.05 and math.degrees(err[:, 1].std()) < 0.1
    assert 0.4 < np.mean(nees) < 2.5


def test_two_gauss_newton_steps_are_converged():
    rng = np.random.default_rng(3)
    clean = synthetic_scan([(10, 0, 0.3), (8, 5, 0.2), (15, -6, 0.4), (5, -3, 0.15)])
    for _ in range(20):
        scan = noisy_scan(clean, NOISE, rng)
        a = TreeExtractor(CFG)(scan)
        b = TreeExtractor(CFG.replace(gauss_newton_steps=30))(scan)
        assert len(a) == len(b)
        np.testing.assert_allclose(a.ranges, b.ranges, atol=5e-4)   # range noise: 15-30 mm
        np.testing.assert_allclose(a.diameters, b.diameters, atol=1e-3)


@pytest.mark.parametrize("wall", [(4, -3, 4, 3), (6, 2, 12, 6), (15, -5, 18, -1), (20, 3, 20.4, 3.3)])
def test_walls_are_not_trees(wall):
    rng = np.random.default_rng(0)
    clean = synthetic_scan(segments=[wall])
    assert len(extract_trees(clean, CFG)) == 0
    ex = TreeExtractor(CFG)
    false = sum(len(ex(noisy_scan(clean, NOISE, rng))) for _ in range(200))
    assert false <= 2                      # the straightness test is a 3-sigma test


def test_a_box_face_on_is_not_a_tree_and_a_trunk_in_front_of_a_wall_is():
    box = [(8, -0.5, 8, 0.5), (8, 0.5, 9, 0.5), (9, 0.5, 9, -0.5), (9, -0.5, 8, -0.5)]
    assert len(extract_trees(synthetic_scan(segments=box), CFG)) == 0
    det = extract_trees(synthetic_scan([(7, 4, 0.25)], segments=[(9, -2, 9, 10)]), CFG)
    assert len(det) == 1 and det.ranges[0] == pytest.approx(math.hypot(7, 4), abs=1e-9)


def test_two_touching_trunks_are_both_found():
    # side by side across the line of sight at 8 m: one segment with a notch between them
    circles = [(8.0, 0.3, 0.3), (8.0, -0.3, 0.3)]
    scan = synthetic_scan(circles)
    det = extract_trees(scan, CFG)
    assert len(det) == 2
    got = sorted(zip(det.bearings, det.ranges, det.diameters))
    for (b, r, d), (x, y, R) in zip(got, sorted(circles, key=lambda c: math.atan2(c[1], c[0]))):
        assert r == pytest.approx(math.hypot(x, y), abs=1e-6)
        assert b == pytest.approx(math.atan2(y, x), abs=1e-7)
        assert d == pytest.approx(2 * R, abs=1e-6)
    rng = np.random.default_rng(1)
    ex = TreeExtractor(CFG)
    counts = [len(ex(noisy_scan(scan, NOISE, rng))) for _ in range(200)]
    assert np.mean(np.array(counts) == 2) > 0.9


def test_a_trunk_cut_by_the_edge_of_the_field_of_view_is_not_reported_but_one_inside_is():
    # the fov ends at +-90 deg: a trunk centred on the y axis is half outside
    assert len(extract_trees(synthetic_scan([(0.0, 6.0, 0.3)]), CFG)) == 0
    inside = (0.8, 6.0, 0.3)   # about 7.6 deg inside the edge: every beam on it is inside
    det = extract_trees(synthetic_scan([inside]), CFG)
    assert len(det) == 1 and det.bearings[0] == pytest.approx(math.atan2(6.0, 0.8), abs=1e-9)
    # kept when the edge rule is off: the half-arc is still a circle (exact without noise)
    cut = extract_trees(synthetic_scan([(0.0, 6.0, 0.3)]), CFG.replace(reject_fov_edge=False))
    assert len(cut) == 1 and cut.ranges[0] == pytest.approx(6.0, abs=1e-9)


def test_a_lone_dropout_inside_a_trunk_does_not_split_it():
    scan = synthetic_scan([(6.0, 0.0, 0.4)])
    hit = np.flatnonzero(scan < CFG.no_return_m)
    scan[hit[len(hit) // 2]] = CFG.no_return_m
    det = extract_trees(scan, CFG)
    assert len(det) == 1 and det.n_beams[0] == len(hit) - 1
    assert det.ranges[0] == pytest.approx(6.0, abs=1e-9)


def test_each_detection_is_bit_for_bit_the_fit_of_its_segment_alone():
    """The fit is vectorised over segments: a trunk's detection in a scan of many (touching
    pairs, walls, dropouts) is exactly that of a scan holding only its segment's beams. The
    noise is not quantised, so no range lies exactly on a notch or breakpoint threshold."""
    noise = NoiseConfig(lidar_range_resolution_m=0.0, lidar_p_dropout=0.02)
    cfg = TreeExtractorConfig.from_noise(noise)
    ex = TreeExtractor(cfg)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        k = int(rng.integers(5, 25))
        circles = np.c_[rng.uniform(1, 22, k), rng.uniform(-20, 20, k), rng.uniform(0.08, 0.5, k)]
        x, y, r = circles[0]
        circles = np.r_[circles, [[x, y + 2 * r, r]]]                    # a touching pair
        walls = [tuple(rng.uniform(-20, 20, 4)) for _ in range(2)]
        scan = noisy_scan(synthetic_scan(circles, segments=walls), noise, rng)
        det = ex(scan)
        for i in range(len(det)):
            alone = np.full_like(scan, cfg.no_return_m)
            beams = slice(det.first_beam[i], det.last_beam[i] + 1)
            alone[beams] = scan[beams]
            one = ex(alone)
            assert len(one) == 1
            for name in TreeDetections.__slots__:
                assert np.array_equal(getattr(one, name)[0], getattr(det, name)[i]), name
            checked += 1
    assert checked > 150


def test_empty_scan_and_out_of_range_trunks_give_no_detection():
    empty = extract_trees(np.full(361, CFG.no_return_m), CFG)
    assert len(empty) == 0 and empty.covs.shape == (0, 2, 2) and empty.ids.dtype == np.int64
    far = synthetic_scan([(27.0, 0.0, 1.2)])           # 8 beams, but beyond the 25 m detection range
    assert len(extract_trees(far, CFG.replace(max_diameter_m=3.0))) == 0


@pytest.mark.parametrize("scan,match", [
    (np.full(360, 10.0), "361 ranges"),
    (np.full((2, 361), 10.0), "361 ranges"),
    (np.r_[np.full(100, 10.0), np.nan, np.full(260, 10.0)], "NaN or inf ranges at beams \\[100\\]"),
    (np.r_[np.full(5, -1.0), np.full(356, 10.0)], "negative"),
])
def test_bad_scans_raise_a_clear_error(scan, match):
    with pytest.raises(ValueError, match=match):
        extract_trees(scan, CFG)


@pytest.mark.parametrize("field,value", [("n_beams", 2), ("min_beams", 2), ("max_diameter_m", 0.05),
                                         ("breakpoint_lambda_rad", 0.001), ("sigma_r_m", -1.0),
                                         ("reject_fov_edge", 1), ("gauss_newton_steps", 1.5)])
def test_bad_configuration_is_rejected_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TreeExtractorConfig(**{field: value})


def test_config_from_noise_takes_the_lidar_model():
    noise = NoiseConfig(lidar_sigma_r_m=0.03, lidar_range_resolution_m=0.0, lidar_max_range_m=40.0,
                        max_range_m=20.0)
    c = TreeExtractorConfig.from_noise(noise)
    assert (c.sigma_r_m, c.range_resolution_m, c.no_return_m, c.max_detection_range_m) == (0.03, 0.0, 40.0, 20.0)
    assert c.beam_sigma_m == pytest.approx(0.03)
    assert beam_angles().shape == (361,)
