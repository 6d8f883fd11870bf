"""The perception cells of the sweeps (experiments.sweeps.perception_cells) on a short MuJoCo log."""

import numpy as np
import pytest

from lmkf_gym.experiments.sweeps.perception_cells import get_scans, perception_task, scans_path
from lmkf_gym.experiments.sweeps.presets import PERCEPTION_MODES, preset_cells
from lmkf_gym.experiments.sweeps.tasks import Task, replay_task
from lmkf_gym.lmkf.noise import NoiseConfig


def test_perception_preset_grid():
    cells = preset_cells("perception")
    assert len(cells) == 2 * 2 * 2 * 3
    assert {(c.landmarks, c.known_association) for c in cells} == set(PERCEPTION_MODES)
    assert {c.speed_mps for c in cells} == {1.0, 3.0} and {round(c.sigma_deg) for c in cells} == {1, 5}
    # the old presets are unchanged: oracle with known ids
    assert all((c.landmarks, c.known_association) == ("oracle", True) for c in preset_cells("fig4"))
    assert all((c.landmarks, c.known_association) == ("oracle", True) for c in preset_cells("all"))


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    from lmkf_gym.agents.waypoint_follower import WaypointFollower
    from lmkf_gym.envs import record_log
    import lmkf_gym.models as models
    sc = models.load_scenario("closed_loop")
    log = record_log("closed_loop", WaypointFollower(sc.waypoints, 3.0), speed_mps=3.0,
                     noise=NoiseConfig.noiseless(), max_steps=400)
    path = tmp_path_factory.mktemp("logs") / "short.npz"
    log.save(path)
    return path, log


def test_scans_are_recorded_once_beside_the_log_on_the_same_path(short_log):
    path, log = short_log
    steps, scans = get_scans(path, log, "closed_loop", 3.0)
    assert scans_path(path).exists() and scans.shape == (len(log.obs_steps), 361)
    np.testing.assert_array_equal(steps, log.obs_steps)
    assert np.all(scans <= NoiseConfig().lidar_max_range_m) and np.any(scans < 25)


def test_perception_task_rows_for_unknown_ids_and_lidar(short_log):
    path, log = short_log
    get_scans(path, log, "closed_loop", 3.0)
    noise = NoiseConfig()
    known = replay_task(log, Task("h", noise, "lmkf", 3))["metrics"]
    unknown = perception_task(log, Task("h", noise, "lmkf", 3, known_association=False), path)["metrics"]
    lidar = perception_task(log, Task("h", noise, "lmkf", 3, landmarks="lidar", known_association=False),
                            path)["metrics"]
    for m in (unknown, lidar):
        assert m["misassociation_rate"] < 0.05 and 0.9 <= m["map_to_true"] <= 1.3
        assert m["rmse_position_m"] < 3 * known["rmse_position_m"] + 0.2
    assert lidar["false_detections"] == 0 and lidar["detections"] < unknown["detections"]


def _rows():
    from lmkf_gym.experiments.sweeps.perception_cells import MODE_LABELS
    rows = []
    for seed in range(3):
        for mode in MODE_LABELS.values():
            for est, rmse in (("lmkf", 0.5), ("ekf", 2.0 if mode.endswith("known ids") and "un" not in mode else 20.0)):
                rows.append(dict(estimator=est, seed=seed, status="ok", scenario="closed_loop", speed_mps=1.0,
                                 sigma_deg=5.0, mode=mode,
                                 metrics=dict(rmse_position_m=rmse * (1 + 0.1 * seed), rmse_landmarks_m=0.3,
                                              nees_mean=2.0, misassociation_rate=0.01, map_to_true=1.1)))
    rows.append(dict(rows[0], seed=9))   # a seed not finished in all modes is left out
    return rows


def test_summary_claims_and_figure_from_rows():
    from lmkf_gym.experiments.sweeps.perception_cells import figure_perception, format_claims, format_summary, summary
    rows = _rows()
    s = summary(rows)
    assert len(s) == 6 and all(r["runs"] == 3 for r in s)
    claims = format_claims(rows)
    assert "| ekf / lmkf | closed_loop | 4.00 (0/1 < 1) | 40.00 (0/1 < 1) | 40.00 (0/1 < 1) |" in claims
    assert "paired seeds per cell and estimator: 3-3" in claims
    assert "| closed_loop | 1 | 5 | ekf | 3 |" in format_summary(s)
    fig = figure_perception(s)
    assert len(fig.axes) == 4


def test_claims_say_so_when_rows_lack_the_association_audit():
    """Rows rebuilt from a row export (results import) have no audit metrics: the claims table
    shows '-' and says why, not nan."""
    from lmkf_gym.experiments.sweeps.perception_cells import format_claims
    rows = _rows()
    for r in rows:
        r["metrics"] = {k: v for k, v in r["metrics"].items() if k not in ("misassociation_rate", "map_to_true")}
    claims = format_claims(rows)
    assert "nan" not in claims and "| lmkf | 0.55 / 0.55 / 0.55 | - / - | - / - | 2.0 / 2.0 / 2.0 |" in claims
    assert "the association audit is not part of a row export" in claims
    assert "the association audit" not in format_claims(_rows())
