"""Bad inputs a new user tries: each is refused with a ValueError naming the field (issue 9
sec. 7, issue 12 sec. 1), or, for unusable detections, dropped and counted."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.log import LogNotFoundError, SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.validation import check_control, clean_detections
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise


@pytest.mark.parametrize("value", ["abc", "0.2", True, False, None, 1 + 0j, [0.1], math.nan, math.inf])
@pytest.mark.parametrize("field", ["sigma_v_mps", "sigma_r_m", "max_range_m", "p_miss"])
def test_noise_config_refuses_non_real_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"NoiseConfig\.{field} must be"):
        NoiseConfig(**{field: value})


@pytest.mark.parametrize("value", ["abc", "1", True, None, 2 + 0j, math.nan])
@pytest.mark.parametrize("field", ["sigma_v_mps", "wheelbase_m", "gate_reject"])
def test_filter_config_refuses_bools_strings_and_complex(field, value):
    with pytest.raises(ValueError, match=rf"FilterConfig\.{field} must be"):
        FilterConfig(**{field: value})


@pytest.mark.parametrize("value", [np.float32(0.1), np.float64(0.1), np.int64(2), np.array(0.5)])
def test_configs_accept_numpy_scalars_and_store_python_floats(value):
    cfg = FilterConfig(sigma_v_mps=value, wheelbase_m=value)
    noise = NoiseConfig(sigma_v_mps=value, sigma_r_m=value)
    for v in (cfg.sigma_v_mps, cfg.wheelbase_m, noise.sigma_v_mps, noise.sigma_r_m):
        assert type(v) is float and v == pytest.approx(float(value))


@pytest.mark.parametrize("field, value", [("initial_pose", (True, 0, 0)), ("initial_pose", ("a", 0, 0)),
                                          ("initial_pose", (0, 0, 0, 0)), ("sensor_offset_m", "ab"),
                                          ("sensor_offset_m", 3.0)])
def test_vector_fields_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"FilterConfig\.{field}"):
        FilterConfig(**{field: value})
    with pytest.raises(ValueError, match=r"NoiseConfig\.hard_iron"):
        NoiseConfig(hard_iron=value)


def test_estimator_configs_refuse_a_bool_wheelbase():
    for name in lmkf.ESTIMATORS:
        cls = lmkf.estimator_class(name)
        with pytest.raises(ValueError, match="wheelbase_m must be a real number"):
            cls.config_class(wheelbase_m=True)


@pytest.mark.parametrize("ids, match", [([-7], "got -7"), ([1.5], "whole numbers"),
                                        ([np.nan], "whole numbers"), (["a"], "integers"),
                                        ([True], "integers")])
def test_invalid_detection_ids_are_refused(ids, match):
    with pytest.raises(ValueError, match=rf"Detections\.ids .*{match}"):
        clean_detections(Detections([5.0], [0.1], ids))


def test_integer_valued_float_ids_are_accepted_as_ints():
    r, b, ids, bad = clean_detections(Detections([5.0, 6.0], [0.1, 0.2], [3.0, -1.0]))
    assert ids.dtype == np.int64 and ids.tolist() == [3, -1] and bad == 0


def test_zero_and_negative_ranges_are_dropped_and_counted():
    r, b, ids, bad = clean_detections(Detections([0.0, -1.0, 5.0, np.inf, 2.0],
                                                 [0.1, 0.1, 0.2, 0.0, np.nan], [0, 1, 2, 3, 4]))
    assert r.tolist() == [5.0] and ids.tolist() == [2] and bad == 4


@pytest.mark.parametrize("name", sorted(lmkf.ESTIMATORS))
def test_every_estimator_counts_a_zero_range_as_dropped(name):
    est = lmkf.make_estimator(name)
    before = est.landmark_ids.shape[0]
    est.update(Detections([0.0, 0.0], [0.5, -0.5], [0, 1], heading_rad=0.0))
    assert est.stats.detections_dropped == 2
    assert est.landmark_ids.shape[0] == before
    assert np.all(np.isfinite(est.pose))


def test_complex_ranges_are_refused():
    with pytest.raises(ValueError, match=r"Detections\.ranges must be real"):
        clean_detections(Detections([5 + 1j], [0.1], [0]))


@pytest.mark.parametrize("speed", [1 + 1j, np.complex128(1.0), "1", True, None])
def test_complex_string_and_bool_controls_are_refused_not_cast(speed, recwarn):
    with pytest.raises(ValueError, match=r"Control\.speed_mps must be a real number"):
        check_control(Control(speed, 0.0), 0.1)
    assert not [w for w in recwarn if issubclass(w.category, np.exceptions.ComplexWarning)]


@pytest.mark.parametrize("dt", [True, 0.0, -1.0, math.nan, "0.1"])
def test_bad_dt_is_refused(dt):
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        check_control(Control(1.0, 0.0), dt)


def test_numpy_controls_are_accepted():
    check_control(Control(np.float32(1.0), np.float64(0.1)), np.float64(0.1))


@pytest.mark.parametrize("seed", [1.5, -1, True, "3", None])
def test_replay_and_with_noise_refuse_a_seed_that_is_not_a_non_negative_integer(seed):
    log = square_log(60)
    with pytest.raises(ValueError, match=r"with_noise: seed must be an integer >= 0"):
        with_noise(log, NoiseConfig(), seed)
    if seed is not None:   # replay's seed is optional: the estimator's own draws
        with pytest.raises(ValueError, match=r"replay: seed must be an integer >= 0"):
            lmkf.replay(log, "lmkf", seed=seed)


def test_numpy_integer_seed_is_accepted():
    log = square_log(60)
    assert lmkf.replay(with_noise(log, NoiseConfig(), np.int64(3)), "lmkf", seed=np.int64(3)).seed == 3


def test_a_missing_log_is_a_value_error_naming_the_file(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(LogNotFoundError, match=r"nope\.npz: no such sensor log file"):
        SensorLog.load(missing)
    with pytest.raises(FileNotFoundError):     # still a FileNotFoundError for callers that catch it
        SensorLog.load(missing)
    with pytest.raises(ValueError):            # and a ValueError, which the CLI reports cleanly
        SensorLog.load(missing)


def test_estimator_specific_float_fields_accept_numpy_scalars():
    lm = lmkf.estimator_class("lmkf").config_class(initial_position_std_m=np.float32(2.0))
    uf = lmkf.estimator_class("unfs").config_class(alpha=np.float32(0.5))
    assert type(lm.initial_position_std_m) is float and type(uf.alpha) is float
    with pytest.raises(ValueError, match="alpha must be a real number"):
        lmkf.estimator_class("unfs").config_class(alpha="0.5")


def test_unfs_seed_must_be_a_non_negative_integer():
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"UnFSConfig\.seed must be an integer >= 0"):
            lmkf.make_estimator("unfs", seed=seed)
    assert lmkf.make_estimator("unfs", seed=np.int64(3)).config.seed == 3


def test_integer_fields_accept_numpy_integers():
    cfg = lmkf.estimator_class("lmkf").config_class(initial_capacity=np.int64(8))
    assert type(cfg.initial_capacity) is int and cfg.initial_capacity == 8


@pytest.mark.parametrize("n", [1.5, True, "3"])
def test_truncated_needs_an_integer(n):
    with pytest.raises(ValueError, match=r"n_steps must be an integer"):
        square_log(60).truncated(n)


def _snapshot(est):
    return (est.pose, est.pose_cov, est.landmark_ids, est.landmark_means, est.landmark_covs,
            est.innovation, est.stats.as_dict())


@pytest.mark.parametrize("r_bad", [1e200, 1e100, 1e4 + 1.0])
@pytest.mark.parametrize("name", sorted(lmkf.ESTIMATORS))
def test_an_implausible_range_is_refused_naming_det_range_and_the_state_is_kept(name, r_bad):
    """Issue 22 sec. 4: a range of 1e200 used to brick every estimator (covariance 2.5e193, NaN
    landmark covariances, a pose at 6e79). Now the update raises before it changes anything,
    and the estimator goes on as if the call had not been made."""
    ref, est = lmkf.make_estimator(name), lmkf.make_estimator(name)
    for e in (ref, est):
        e.update(Detections(np.array([10.0, 7.0]), np.array([0.3, -0.4]), np.array([0, 1]), 0.1))
        e.predict(Control(1.0, 0.05, 0.1), 0.1)
    before = _snapshot(est)
    with pytest.raises(ValueError, match=r"det_range.*max_range_m = 10000"):
        est.update(Detections(np.array([9.9, r_bad]), np.array([0.31, 0.0]), np.array([0, 2]), 0.11))
    for a, b in zip(before, _snapshot(est)):
        np.testing.assert_array_equal(a, b) if not isinstance(a, dict) else (a == b or pytest.fail(f"{a} != {b}"))
    for e in (ref, est):     # then exactly as an estimator that never saw the refused call
        e.update(Detections(np.array([9.9]), np.array([0.31]), np.array([0]), 0.11))
        e.predict(Control(1.0, 0.05, 0.12), 0.1)
    for a, b in zip(_snapshot(ref), _snapshot(est)):
        np.testing.assert_array_equal(a, b) if not isinstance(a, dict) else (a == b or pytest.fail(f"{a} != {b}"))


def test_the_range_bound_is_the_configs_and_follows_a_longer_range_sensor():
    assert FilterConfig().max_range_m == 1e4
    est = lmkf.make_estimator("ekf", max_range_m=50.0)
    with pytest.raises(ValueError, match=r"det_range.*max_range_m = 50 m, got 50.5"):
        est.update(Detections(np.array([50.5]), np.array([0.0]), np.array([0])))
    est.update(Detections(np.array([50.0]), np.array([0.0]), np.array([0])))
    assert est.n_landmarks == 1
    assert FilterConfig.matching(NoiseConfig()).max_range_m == 1e4           # 25 m sensor: default
    assert FilterConfig.matching(NoiseConfig(max_range_m=5e3)).max_range_m == 5e4
    for bad in (0.0, -1.0, 2e6, math.inf, "100"):
        with pytest.raises(ValueError, match=r"FilterConfig\.max_range_m must be"):
            FilterConfig(max_range_m=bad)
