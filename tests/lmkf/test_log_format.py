"""Sensor-log files that are malformed in the ways issue 12 sec. 3 lists: each is a
LogFormatError at load that names the file and the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lmkf_gym.lmkf.log import _ARRAYS, LogFormatError, SensorLog
from lmkf_scenes import square_log


def _write(tmp_path, name="bad.npz", **changes):
    log = square_log(120)
    data = {k: getattr(log, k) for k in _ARRAYS}
    data["format_version"] = np.int64(1)
    data["meta"] = np.array(json.dumps(log.meta))
    data.update(changes)
    path = tmp_path / name
    np.savez(path, **data)
    return path


def test_the_unmodified_file_loads(tmp_path):
    assert SensorLog.load(_write(tmp_path)).n_steps == 120


@pytest.mark.parametrize("version", [1.5, 1.9, 1.0, "1", True, np.array([1, 1]), 2, np.array([])])
def test_format_version_must_be_the_integer_1(tmp_path, version):
    path = _write(tmp_path, format_version=version)
    with pytest.raises(LogFormatError, match=r"bad\.npz: format_version must be the integer 1"):
        SensorLog.load(path)


@pytest.mark.parametrize("meta", ["[1, 2]", "null", "3", '"text"'])
def test_meta_must_be_a_json_object(tmp_path, meta):
    with pytest.raises(LogFormatError, match=r"bad\.npz: meta must be a JSON object"):
        SensorLog.load(_write(tmp_path, meta=np.array(meta)))


def test_meta_that_is_not_a_string_is_refused(tmp_path):
    with pytest.raises(LogFormatError, match=r"bad\.npz: meta must be a JSON string"):
        SensorLog.load(_write(tmp_path, meta=np.array([1.0, 2.0])))


def _field_case(name):
    log = square_log(120)
    a = np.array(getattr(log, name), dtype=float)
    return log, a


@pytest.mark.parametrize("field, bad", [("landmarks", np.nan), ("landmarks", np.inf),
                                        ("heading", np.inf), ("heading", -np.inf),
                                        ("true_pose", np.inf), ("det_id", np.nan), ("det_id", 0.5),
                                        ("det_id", -7.0), ("obs_steps", 2.5), ("det_range", np.nan)])
def test_bad_values_are_refused_at_load_naming_the_field(tmp_path, field, bad):
    _, a = _field_case(field)
    a.reshape(-1)[a.size // 2] = bad
    with pytest.raises(LogFormatError, match=rf"bad\.npz: .*{field}"):
        SensorLog.load(_write(tmp_path, **{field: a}))


def test_nan_heading_and_unknown_true_pose_rows_stay_allowed(tmp_path):
    _, h = _field_case("heading")
    _, p = _field_case("true_pose")
    h[5:10] = np.nan
    p[7] = np.nan
    log = SensorLog.load(_write(tmp_path, heading=h, true_pose=p))
    assert np.isnan(log.heading[6]) and np.isnan(log.true_pose[7]).all()


def test_whole_float_ids_load_as_integers(tmp_path):
    _, ids = _field_case("det_id")
    log = SensorLog.load(_write(tmp_path, det_id=ids))
    assert log.det_id.dtype == np.int64


def test_t_must_be_one_dimensional(tmp_path):
    log = square_log(120)
    with pytest.raises(LogFormatError, match=r"bad\.npz: .*t has shape \(120, 1\)"):
        SensorLog.load(_write(tmp_path, t=log.t[:, None]))


@pytest.mark.parametrize("field", ["speed", "det_range", "landmarks"])
def test_string_or_complex_arrays_are_refused(tmp_path, field):
    log = square_log(120)
    a = np.asarray(getattr(log, field))
    with pytest.raises(LogFormatError, match=rf"bad\.npz: .*{field} must hold real numbers"):
        SensorLog.load(_write(tmp_path, **{field: a.astype(str)}))
    with pytest.raises(LogFormatError, match=rf"bad\.npz: .*{field} must hold real numbers"):
        SensorLog.load(_write(tmp_path, **{field: a.astype(complex)}))


def test_the_constructor_refuses_the_same_values():
    log = square_log(120)
    with pytest.raises(LogFormatError, match="det_id must hold whole numbers"):
        SensorLog(**{**{k: getattr(log, k) for k in _ARRAYS}, "det_id": log.det_id + 0.5})
    with pytest.raises(LogFormatError, match="meta must be a dict"):
        SensorLog(**{k: getattr(log, k) for k in _ARRAYS}, meta=None)


@pytest.mark.parametrize("key, value, match", [
    ("wheelbase_m", 1e308, r"meta\.wheelbase_m must be in \(0, 100\] m, got 1e\+308"),
    ("wheelbase_m", 0.0, r"meta\.wheelbase_m must be in"),
    ("wheelbase_m", "2.5", r"meta\.wheelbase_m must be a real number"),
    ("wheelbase_m", True, r"meta\.wheelbase_m must be a real number"),
    ("wheelbase_m", None, r"meta\.wheelbase_m must be a real number"),
    ("sensor_offset_m", None, r"meta\.sensor_offset_m must be a sequence of 2"),
    ("sensor_offset_m", [0.1], r"meta\.sensor_offset_m must have 2 numbers"),
    ("sensor_offset_m", [1e300, 0.0], r"meta\.sensor_offset_m must lie within \+-100 m"),
    ("sensor_offset_m", ["a", 0.0], r"meta\.sensor_offset_m\[0\] must be a real number")])
def test_implausible_vehicle_metadata_is_refused_at_load_naming_the_key(tmp_path, key, value, match):
    """Issue 22 sec. 4: ``wheelbase_m: 1e308`` was accepted (EKF RMSE 0.18 -> 27.6 m) and
    ``sensor_offset_m: null`` ended in a TypeError inside a filter."""
    meta = dict(square_log(120).meta, **{key: value})
    with pytest.raises(LogFormatError, match=r"bad\.npz: invalid SensorLog: " + match):
        SensorLog.load(_write(tmp_path, meta=np.array(json.dumps(meta))))


@pytest.mark.parametrize("field, value, match", [
    ("steering", 100.0, r"steering must lie within \+-pi/2 rad .*got 100\.0"),
    ("speed", 500.0, r"speed must lie within \+-100 m/s .*got 500\.0"),
    ("det_range", 1e200, r"det_range must be at most 1e\+06 m .*got 1e\+200")])
def test_implausible_controls_and_ranges_are_refused_at_load(tmp_path, field, value, match):
    _, a = _field_case(field)
    a[a.size // 2] = value
    with pytest.raises(LogFormatError, match=r"bad\.npz: invalid SensorLog: " + match):
        SensorLog.load(_write(tmp_path, **{field: a}))


def test_plausible_metadata_loads_and_absent_keys_take_the_defaults(tmp_path):
    meta = dict(square_log(120).meta, wheelbase_m=2.83, sensor_offset_m=[0.95, 0.5])
    log = SensorLog.load(_write(tmp_path, meta=np.array(json.dumps(meta))))
    assert log.wheelbase_m == 2.83 and log.sensor_offset_m == (0.95, 0.5)
    meta.pop("wheelbase_m"), meta.pop("sensor_offset_m")
    log = SensorLog.load(_write(tmp_path, meta=np.array(json.dumps(meta))))
    assert log.wheelbase_m == 1.0 and log.sensor_offset_m == (0.0, 0.0)
