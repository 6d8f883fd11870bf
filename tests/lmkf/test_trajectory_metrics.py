"""lmkf.metrics ATE (none / origin / se2 / sim2) and RPE, checked against evo on TUM files
written by lmkf.trajectory_io and read by evo's own reader."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from lmkf_gym.lmkf import metrics as M
from lmkf_gym.lmkf import trajectory_io as T

evo_fi = pytest.importorskip("evo.tools.file_interface")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core.metrics import PoseRelation, Unit  # noqa: E402


def _truth(K=800, dt=0.1, seed=0):
    rng = np.random.default_rng(seed)
    omega = np.convolve(rng.normal(0, 0.25, K), np.ones(25) / 25, mode="same")
    v = 2.0 + 0.5 * np.sin(np.arange(K) * dt / 7.0)
    th = np.cumsum(omega * dt)
    x = np.cumsum(v * dt * np.cos(th))
    y = np.cumsum(v * dt * np.sin(th))
    return np.arange(K) * dt, np.stack([x, y, th], axis=1)


def _estimate(truth, seed=1, scale=1.0):
    """The truth in a rotated, shifted (and scaled) frame, with drift and white noise."""
    rng = np.random.default_rng(seed)
    K = truth.shape[0]
    a = 0.07
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    xy = scale * truth[:, :2] @ R.T + np.array([1.5, -2.0])
    xy += np.cumsum(rng.normal(0, 0.02, (K, 2)), axis=0) + rng.normal(0, 0.1, (K, 2))
    th = truth[:, 2] + a + np.cumsum(rng.normal(0, 0.002, K)) + rng.normal(0, 0.01, K)
    return np.column_stack([xy, th])


@pytest.fixture
def files(tmp_path):
    t, truth = _truth()
    est = _estimate(truth, scale=1.03)
    T.write_tum(tmp_path / "gt.tum", t, truth, comments=["truth"])
    T.write_tum(tmp_path / "est.tum", t, est, comments=["estimate"])
    return tmp_path / "gt.tum", tmp_path / "est.tum"


def _loaded(files):
    ref = evo_fi.read_tum_trajectory_file(str(files[0]))
    est = evo_fi.read_tum_trajectory_file(str(files[1]))
    _, ours_ref = T.read_tum(files[0])
    _, ours_est = T.read_tum(files[1])
    return ref, est, ours_ref, ours_est


def test_tum_files_load_in_evo_with_the_written_poses(files, tmp_path):
    t, truth = _truth()
    ref = evo_fi.read_tum_trajectory_file(str(files[0]))
    np.testing.assert_allclose(ref.timestamps, t, atol=1e-9)
    np.testing.assert_allclose(ref.positions_xyz[:, :2], truth[:, :2], atol=1e-8)
    assert np.all(ref.positions_xyz[:, 2] == 0)
    yaw = np.array([np.arctan2(R[1, 0], R[0, 0]) for R in (p[:3, :3] for p in ref.poses_se3)])
    np.testing.assert_allclose(M.position_errors(np.c_[np.cos(yaw), np.sin(yaw)],
                                                 np.c_[np.cos(truth[:, 2]), np.sin(truth[:, 2])]), 0, atol=1e-8)


def _evo_ape(ref, est):
    ape = evo_metrics.APE(PoseRelation.translation_part)
    ape.process_data((ref, est))
    return ape.get_statistic(evo_metrics.StatisticsType.rmse)


@pytest.mark.parametrize("method", M.ALIGNMENTS)
def test_ate_matches_evo_ape_for_every_alignment(files, method):
    ref, est, ours_ref, ours_est = _loaded(files)
    est = copy.deepcopy(est)
    if method == "origin":
        est.align_origin(ref)
    elif method in ("se2", "sim2"):
        est.align(ref, correct_scale=(method == "sim2"))
    ours = M.ate(ours_est, ours_ref, method)
    assert ours.rmse == pytest.approx(_evo_ape(ref, est), abs=1e-6)
    # the alignments differ from one another: the test would notice a wrong one
    assert ours.rmse != pytest.approx(M.ate(ours_est, ours_ref, "none" if method != "none" else "se2").rmse, abs=1e-3)


def test_ate_none_is_the_position_rmse_and_sim2_recovers_the_scale(files):
    _, _, ref, est = _loaded(files)
    assert M.ate(est, ref, "none").rmse == pytest.approx(M.rmse(M.position_errors(est, ref)), rel=1e-12)
    assert M.alignment(est, ref, "sim2").scale == pytest.approx(1 / 1.03, rel=5e-3)  # drift blurs it; 1.0 is 3 % away
    assert M.alignment(est, ref, "se2").angle_rad == pytest.approx(-0.07, abs=5e-3)


@pytest.mark.parametrize("delta, unit", [(10.0, "m"), (3.5, "m"), (1, "frames"), (7, "frames")])
def test_rpe_matches_evo_translation_and_heading(files, delta, unit):
    ref, est, ours_ref, ours_est = _loaded(files)
    ours_t, ours_h = M.rpe(ours_est, ours_ref, delta, unit)
    evo_unit = Unit.meters if unit == "m" else Unit.frames
    for relation, ours in ((PoseRelation.translation_part, ours_t), (PoseRelation.rotation_angle_rad, ours_h)):
        r = evo_metrics.RPE(relation, delta=delta, delta_unit=evo_unit, all_pairs=False,
                            pairs_from_reference=True)
        r.process_data((ref, est))
        assert ours.pairs[:, 1].tolist() == r.delta_ids
        np.testing.assert_allclose(ours.errors, r.error, atol=1e-6)
        assert ours.rmse == pytest.approx(r.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-6)


def test_rpe_point_distance_matches_evo(files):
    ref, est, ours_ref, ours_est = _loaded(files)
    ours = M.rpe_point_distance(ours_est[:, :2], ours_ref[:, :2], 10.0)
    r = evo_metrics.RPE(PoseRelation.point_distance, delta=10.0, delta_unit=Unit.meters, all_pairs=False,
                        pairs_from_reference=True)
    r.process_data((ref, est))
    assert ours.pairs[:, 1].tolist() == r.delta_ids
    assert ours.rmse == pytest.approx(r.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-6)


def test_rpe_is_zero_for_a_rigidly_moved_trajectory_and_ate_se2_removes_the_move():
    _, truth = _truth(300)
    a = 0.3
    moved = M.Similarity2(a, np.array([5.0, -1.0])).apply_pose(truth)
    t_err, h_err = M.rpe(moved, truth, 10.0)
    assert t_err.rmse < 1e-9 and h_err.rmse < 1e-12 and len(t_err.errors) > 5
    assert M.ate(moved, truth, "none").rmse > 1.0
    assert M.ate(moved, truth, "se2").rmse < 1e-9
    assert M.ate(moved, truth, "origin").rmse < 1e-9


def test_trajectory_metrics_skip_unknown_truth_and_name_their_alignment():
    _, truth = _truth(400)
    est = _estimate(truth)
    ref = truth.copy()
    ref[100:150] = np.nan
    m = M.trajectory_metrics(est, ref)
    assert set(m) == {"ate_none_m", "ate_se2_m", "rpe_10m_m", "rpe_10m_heading_rad", "rpe_frame_m",
                      "rpe_frame_heading_rad"}
    ok = np.all(np.isfinite(ref), axis=1)
    assert m["ate_none_m"] == pytest.approx(M.rmse(M.position_errors(est[ok], ref[ok])))
    assert m["ate_se2_m"] < m["ate_none_m"]
    assert all(np.isfinite(v) for v in m.values())


def test_bad_alignment_and_rpe_arguments_are_clear_errors():
    _, truth = _truth(50)
    with pytest.raises(ValueError, match="valid choices: none, origin, se2, sim2"):
        M.ate(truth, truth, "se3")
    with pytest.raises(ValueError, match="valid choices: m, frames"):
        M.rpe(truth, truth, 1, "seconds")
    with pytest.raises(ValueError, match="whole number"):
        M.rpe(truth, truth, 1.5, "frames")
    with pytest.raises(ValueError, match="origin alignment needs poses"):
        M.ate(truth[:, :2], truth[:, :2], "origin")
    with pytest.raises(ValueError, match="same shape|both be"):
        M.ate(truth, truth[:10])
    t_err, _ = M.rpe(truth[:3], truth[:3], 100.0)     # a path shorter than the interval
    assert np.isnan(t_err.rmse) and t_err.errors.size == 0
