"""lmkf.log.SensorLog: save/load round trip, malformed files, truncation (its noise: tests/envs/test_sensor_noise.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lmkf_gym.lmkf.log import LogFormatError, SensorLog
from lmkf_scenes import square_log


def test_save_load_round_trip(tmp_path):
    log = square_log(300)
    path = tmp_path / "log.npz"
    log.save(path)
    back = SensorLog.load(path)
    for name in ("t", "dt", "true_pose", "speed", "steering", "heading", "obs_steps", "det_step",
                 "det_range", "det_bearing", "det_id", "landmarks", "ref_step", "ref_xy"):
        assert np.array_equal(getattr(log, name), getattr(back, name)), name
    assert back.meta == log.meta


def test_malformed_files_name_the_file_and_the_problem(tmp_path):
    bad = tmp_path / "junk.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(LogFormatError, match="junk.npz"):
        SensorLog.load(bad)
    log = square_log(100)
    arrays = {k: getattr(log, k) for k in ("t", "dt", "true_pose", "speed")}
    partial = tmp_path / "partial.npz"
    np.savez(partial, format_version=1, meta="{}", **arrays)
    with pytest.raises(LogFormatError, match=r"partial.npz: missing keys"):
        SensorLog.load(partial)


def test_inconsistent_arrays_are_rejected():
    log = square_log(100)
    with pytest.raises(LogFormatError, match="speed"):
        dataclasses.replace(log, speed=log.speed[:-1])
    with pytest.raises(LogFormatError, match="dt"):
        dataclasses.replace(log, dt=-log.dt)


def test_truncated_keeps_the_first_steps():
    log = square_log(400)
    short = log.truncated(101)
    assert short.n_steps == 101 and short.det_step.max() <= 100
    assert np.array_equal(short.true_pose, log.true_pose[:101])
    with pytest.raises(ValueError):
        log.truncated(0)
