"""Victoria Park loader, vehicle model, GPS flags and derived heading, on the real data.

The data lives in ../shared/data/victoria_park beside the checkout (CI has it); these tests
do not skip when it is missing: they fail with the loader's message.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lmkf_gym.lmkf.datasets import victoria_park as vp


@pytest.fixture(scope="module")
def dataset():
    return vp.load_dataset()


def test_loader_counts_are_exact(dataset):
    d = dataset.data
    assert d.odometry.shape == (61_945, 3)
    assert d.detections.shape == (52_974, 4)
    assert d.n_scans == 7_230
    assert d.gps.shape == (4_466, 3)
    log = dataset.log
    assert log.obs_steps.shape[0] == 7_230
    assert log.det_step.shape[0] == 52_974
    assert log.ref_step.shape[0] == 4_466
    assert np.all(log.det_id == -1)
    assert log.meta["odometry_span_s"] == pytest.approx(1548.6, abs=1e-6)


def test_bearing_is_converted_to_zero_forward(dataset):
    raw = np.loadtxt(dataset.data.data_dir / "measurements.dat")
    np.testing.assert_allclose(dataset.log.det_bearing, raw[:, 2] - math.pi / 2, atol=0)
    assert np.all(np.abs(dataset.log.det_bearing) < math.pi / 2)


def test_every_scan_and_gps_fix_is_processed_at_its_own_time(dataset):
    log, d = dataset.log, dataset.data
    np.testing.assert_allclose(log.t[log.obs_steps], d.scan_times, atol=5e-4)
    np.testing.assert_allclose(log.t[log.ref_step], d.gps[:, 0], atol=5e-4)
    np.testing.assert_allclose(log.ref_xy, d.gps[:, 1:])
    # the detections of each epoch are exactly the rows of that scan
    k, r, b, _ = log.epoch(100)
    rows = d.detections[np.isclose(d.detections[:, 0], d.scan_times[100])]
    np.testing.assert_allclose(r, rows[:, 1])
    assert np.all(np.diff(log.t) > 0) and np.allclose(log.dt[:-1], np.diff(log.t))


def test_controls_are_held_from_the_last_odometry_sample(dataset):
    log, d = dataset.log, dataset.data
    odo_t = d.odometry[:, 0]
    k = np.arange(5000, 5200)
    j = np.searchsorted(np.round(odo_t * 1000), np.round(log.t[k] * 1000), side="right") - 1
    np.testing.assert_allclose(log.steering[k], d.odometry[j, 2])
    np.testing.assert_allclose(log.speed[k], d.front_axle_speed[j])
    assert np.all(log.speed[log.t < odo_t[0] - 1e-9] == 0.0)


def test_front_axle_dead_reckoning_equals_rear_axle_model_shifted_by_wheelbase(dataset):
    """Independent check of the model conversion: integrate the README's rear-axle model
    (v_c = v_e / (1 - tan(a) H / L), phi' = v_c tan(a) / L) on the raw 40 Hz odometry with a
    fine RK4 step, shift by L along phi, and compare with eq. (1) on the log's steps."""
    d = dataset.data
    n = 8000  # 200 s of driving, including turns
    t, ve, a = d.odometry[:n].T
    L, H = 2.83, 0.76
    vc = ve / (1 - np.tan(a) * H / L)
    sub = 20
    h = 0.025 / sub
    x = y = phi = 0.0
    rear = [(x, y, phi)]
    for i in range(n - 1):
        w = vc[i] * math.tan(a[i]) / L
        for _ in range(sub):  # exact integration of a constant-input arc, by small steps
            x += vc[i] * h * math.cos(phi + 0.5 * w * h)
            y += vc[i] * h * math.sin(phi + 0.5 * w * h)
            phi += w * h
        rear.append((x, y, phi))
    rear = np.array(rear)
    front_ref = rear[:, :2] + L * np.stack([np.cos(rear[:, 2]), np.sin(rear[:, 2])], axis=1)
    # eq. (1) on the log's odometry grid (steps of the log at the odometry times)
    log = dataset.log
    start = np.searchsorted(log.t, t[0] - 1e-9)
    stop = np.searchsorted(log.t, t[-1] + 1e-9)
    sel = slice(start, stop)
    poses = vp.dead_reckoning(log.speed[sel], log.steering[sel], log.dt[sel],
                              start_pose=(L, 0.0, 0.0), wheelbase=L)
    at_odo = np.searchsorted(log.t[sel], t - 1e-9)
    err = np.hypot(*(poses[at_odo, :2] - front_ref).T)
    dist = np.sum(np.abs(vc) * 0.025)
    assert dist > 300
    assert err.max() < 0.01 * dist ** 0.5 + 0.2, err.max()  # Euler vs exact arcs: cm over 100s of m
    np.testing.assert_allclose(np.unwrap(poses[at_odo, 2]), rear[:, 2], atol=1e-9)


def test_dead_reckoning_alone_drifts_far_from_gps(dataset):
    log = dataset.log
    poses = vp.dead_reckoning(log.speed, log.steering, log.dt, start_pose=tuple(log.meta["initial_pose"]))
    est = vp.point_at(poses[log.ref_step], tuple(log.meta["gps_offset_m"]))
    ok = np.ones(log.ref_step.shape[0], bool)
    ok[log.meta["ref_flagged"]] = False
    e = np.hypot(*(est - log.ref_xy).T)[ok]
    assert np.sqrt(np.mean(e ** 2)) > 20.0


def test_gps_jumps_are_flagged_and_few(dataset):
    flagged = dataset.gps_flagged
    gps = dataset.data.gps
    # the 141 m isolated jump at t = 1223.3 s (fix 3501) is flagged; its neighbours are not
    assert flagged[3501] and not flagged[3500] and not flagged[3502]
    assert 0.005 < flagged.mean() < 0.05
    assert np.all(np.isfinite(gps))


def test_laser_point_fits_gps_better_than_rear_axle(dataset):
    fit = vp.gps_point_fit(dataset.grid, dataset.data.gps)
    assert set(fit) == {"rear_axle", "front_axle", "laser"}
    assert fit["laser"] < fit["front_axle"] < fit["rear_axle"]


def test_derived_heading_is_finite_and_its_error_is_measured(dataset):
    h = dataset.heading
    log = dataset.log
    assert np.all(np.isfinite(log.heading)) and np.all(np.abs(log.heading) <= math.pi)
    # held-out validation error: a few degrees (GPS-limited), and the filters are told it
    assert math.radians(1.0) < h.validation_rms_rad < math.radians(8.0)
    assert log.meta["heading_sigma_rad"] == h.sigma_rad
    # the heading follows the odometry yaw rate; the GPS correction changes it slowly
    # (the steering bias makes the odometry heading drift by ~0.3 deg/s; turns happen at up
    # to ~30 deg/s): the correction rate stays below 0.06 rad/s at every step
    dth = np.diff(np.unwrap(log.heading))
    odo = log.speed[:-1] * np.sin(log.steering[:-1]) / 2.83 * log.dt[:-1]
    assert np.max(np.abs(dth - odo) / log.dt[:-1]) < 0.06


def test_missing_data_error_names_env_var_and_default_path(tmp_path, monkeypatch):
    monkeypatch.delenv(vp.ENV_VAR, raising=False)
    with pytest.raises(FileNotFoundError) as exc:
        vp.read(tmp_path / "nowhere")
    msg = str(exc.value)
    assert "LMKF_VICTORIA_PARK" in msg and str(vp.DEFAULT_DIR) in msg
    monkeypatch.setenv(vp.ENV_VAR, str(tmp_path / "also_nowhere"))
    with pytest.raises(FileNotFoundError) as exc:
        vp.load()
    assert "LMKF_VICTORIA_PARK" in str(exc.value) and str(vp.DEFAULT_DIR) in str(exc.value)


def test_default_dir_is_beside_the_checkout():
    from pathlib import Path
    repo = Path(__file__).resolve().parents[2]  # tests/lmkf/<this file>
    assert vp.DEFAULT_DIR == repo.parent / "shared" / "data" / "victoria_park"


def test_max_scans_truncates_at_that_scan(dataset):
    log = vp.load(max_scans=620)
    assert log.obs_steps.shape[0] == 620
    assert log.t[-1] == pytest.approx(dataset.data.scan_times[619], abs=5e-4)
    with pytest.raises(ValueError, match="max_scans"):
        vp.load(max_scans=0)


@pytest.mark.parametrize("name, col, value, match", [
    ("inputs.dat", 1, 500.0, r"inputs\.dat: row 101, column 2 is 500\.0: not a plausible encoder speed"),
    ("inputs.dat", 2, 100.0, r"inputs\.dat: row 101, column 3 is 100\.0: not a plausible steering"),
    ("measurements.dat", 1, 1e200, r"measurements\.dat: row 101, column 2 is 1e\+200: not a plausible range")])
def test_an_implausible_value_in_the_files_is_refused_naming_file_row_and_column(tmp_path, name, col, value, match):
    """Issue 22 sec. 4: one speed of 500 m/s used to be accepted (LMKF 1.92 -> 5.57 m)."""
    import shutil
    src = vp.resolve_data_dir()
    for n in ("inputs.dat", "measurements.dat", "gps.dat"):
        shutil.copy(src / n, tmp_path / n)
    table = np.loadtxt(src / name, ndmin=2)
    table[100, col] = value
    np.savetxt(tmp_path / name, table)
    with pytest.raises(ValueError, match=match):
        vp.read(tmp_path)
