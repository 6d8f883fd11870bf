"""lmkf.trajectory_io and RunResult.write_trajectories: TUM files and map CSVs that evo reads."""

from __future__ import annotations

import os

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf import metrics as M
from lmkf_gym.lmkf import trajectory_io as T
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise


def test_quaternion_round_trip_and_convention():
    yaw = np.array([0.0, 0.5, -2.0, np.pi - 1e-9, -np.pi + 1e-9])
    q = T.yaw_to_quaternion(yaw)
    np.testing.assert_allclose(q[:, :2], 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(q[1], [0, 0, np.sin(0.25), np.cos(0.25)])   # w last
    np.testing.assert_allclose(np.cos(T.quaternion_to_yaw(q) - yaw), 1.0, atol=1e-12)


def test_write_tum_drops_unknown_rows_and_reads_back(tmp_path):
    t = np.arange(5) * 0.1
    pose = np.array([[0, 0, 0], [1, 2, 0.3], [np.nan] * 3, [3, 4, -1.0], [5, 6, 3.0]])
    T.write_tum(tmp_path / "a.tum", t, pose, comments=["hello"])
    text = (tmp_path / "a.tum").read_text().splitlines()
    assert text[0] == "# hello" and text[1].startswith("# timestamp")
    assert len(text) == 2 + 4 and all(len(line.split(" ")) == 8 for line in text[2:])
    t2, p2 = T.read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(t2, t[[0, 1, 3, 4]])
    np.testing.assert_allclose(p2, pose[[0, 1, 3, 4]], atol=1e-9)
    with pytest.raises(ValueError, match="pose must be"):
        T.write_tum(tmp_path / "b.tum", t, pose[:3])


def test_map_csv_round_trip(tmp_path):
    ids = np.array([3, 7])
    means = np.array([[1.0, 2.0], [-3.5, 4.25]])
    covs = np.array([[[0.1, 0.01], [0.01, 0.2]], [[0.3, -0.02], [-0.02, 0.4]]])
    T.write_map_csv(tmp_path / "m.csv", ids, means, covs)
    assert (tmp_path / "m.csv").read_text().splitlines()[0] == "id,x,y,cov_xx,cov_xy,cov_yy"
    i2, m2, c2 = T.read_map_csv(tmp_path / "m.csv")
    assert i2.tolist() == [3, 7]
    np.testing.assert_allclose(m2, means)
    np.testing.assert_allclose(c2, covs)
    T.write_map_csv(tmp_path / "e.csv", [], np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert T.read_map_csv(tmp_path / "e.csv")[0].size == 0


def test_prepare_directory_creates_one_level_and_refuses_bad_paths(tmp_path):
    assert T.prepare_directory(tmp_path / "new").is_dir()
    with pytest.raises(T.TrajectoryDirError, match="--trajectories .*parent directory .* does not exist"):
        T.prepare_directory(tmp_path / "no" / "such" / "dir")
    (tmp_path / "file").write_text("x")
    with pytest.raises(T.TrajectoryDirError, match="not a directory"):
        T.prepare_directory(tmp_path / "file")
    with pytest.raises(T.TrajectoryDirError, match="no directory"):
        T.prepare_directory("")
    if os.geteuid() != 0:       # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(T.TrajectoryDirError, match="not writable"):
            T.prepare_directory(ro)


@pytest.mark.parametrize("name, heading_state", [("lmkf", False), ("ekf", True)])
def test_run_result_files_load_in_evo_and_give_the_replay_metrics(tmp_path, name, heading_state):
    fi = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics as em

    res = lmkf.replay(with_noise(square_log(900), lmkf.NoiseConfig(), 3), name, seed=3)
    paths = res.write_trajectories(tmp_path)
    assert {p.name for p in paths.values()} == {f"{name}_seed3_est.tum", f"{name}_seed3_gt.tum",
                                                f"{name}_seed3_map.csv"}
    header = paths["estimate"].read_text().splitlines()[1]
    assert ("no heading state" in header) is (not heading_state)
    ref = fi.read_tum_trajectory_file(str(paths["truth"]))
    est = fi.read_tum_trajectory_file(str(paths["estimate"]))
    assert est.num_poses == res.n_steps
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ape.get_statistic(em.StatisticsType.rmse) == pytest.approx(res.metrics["ate_none_m"], abs=1e-6)
    assert res.metrics["ate_none_m"] == pytest.approx(res.metrics["rmse_position_m"], rel=1e-12)
    ids, means, covs = T.read_map_csv(paths["map"])
    assert ids.tolist() == res.map_ids.tolist()
    np.testing.assert_allclose(means, res.map_means, atol=1e-8)
    np.testing.assert_allclose(covs, res.map_covs, rtol=1e-9, atol=1e-15)
    rt, rh = M.rpe(res.pose, res.true_pose, 10.0)
    assert res.metrics["rpe_10m_m"] == rt.rmse and res.metrics["rpe_10m_heading_rad"] == rh.rmse
