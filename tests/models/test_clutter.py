"""Non-tree clutter (models.clutter) in scenarios and worlds."""

import math

import numpy as np
import pytest

from lmkf_gym.envs import CarSensorsEnv, NoiseConfig
from lmkf_gym.models import Scenario
from lmkf_gym.models.clutter import BOX, BUSH
from lmkf_gym.models.routes import distance_to_polyline
from lmkf_gym.models.scenario_construction import random_scenario
from lmkf_gym.models.scenarios import load_scenario


def test_clutter_is_additive_same_route_and_trees_for_a_seed():
    plain = random_scenario(3)
    busy = random_scenario(3, clutter_per_100m=8)
    np.testing.assert_array_equal(plain.landmarks, busy.landmarks)
    np.testing.assert_array_equal(plain.waypoints, busy.waypoints)
    assert plain.clutter.shape == (0, 6)
    assert busy.clutter.shape[0] == round(busy.path_length * 8 / 100)
    kinds = set(busy.clutter[:, 0].tolist())
    assert kinds == {BOX, BUSH}
    bound = np.where(busy.clutter[:, 0] == BOX, np.hypot(busy.clutter[:, 4], busy.clutter[:, 5]),
                     np.max(busy.clutter[:, 4:], axis=1))
    assert np.all(distance_to_polyline(busy.clutter[:, 1:3], busy.waypoints) >= 2.5 + bound - 0.3)


def test_varied_tree_diameters():
    sc = random_scenario(4, radius_range_m=(0.1, 0.6))
    assert sc.landmark_radii.min() >= 0.1 and sc.landmark_radii.max() <= 0.6
    assert sc.landmark_radii.max() > 0.4          # beyond the default range
    with pytest.raises(ValueError, match="radius_range_m"):
        random_scenario(4, radius_range_m=(0.5, 0.1))
    with pytest.raises(ValueError, match="clutter_per_100m"):
        random_scenario(4, clutter_per_100m=-1)


def test_clutter_survives_a_json_round_trip(tmp_path):
    sc = random_scenario(5, clutter_per_100m=5)
    sc.save(tmp_path / "w.json")
    back = load_scenario(str(tmp_path / "w.json"))
    np.testing.assert_allclose(back.clutter, sc.clutter, atol=1e-6)
    bad = sc.to_json()
    bad["clutter"] = [[7, 0, 0, 0, 1, 1]]
    (tmp_path / "bad.json").write_text(__import__("json").dumps(bad))
    with pytest.raises(ValueError, match="clutter kinds"):
        load_scenario(str(tmp_path / "bad.json"))


@pytest.mark.parametrize("clutter,match", [([[0, 1, 2, 0, 1]], "\\(K, 6\\)"), ([[1, 1, 2, 0, 0, 1]], "> 0"),
                                           ([[0, np.nan, 2, 0, 1, 1]], "NaN")])
def test_bad_clutter_is_rejected(clutter, match):
    with pytest.raises(ValueError, match=match):
        Scenario(name="t", waypoints=[[0, 0], [50, 0]], landmarks=[[10, 5]], landmark_radii=[0.3],
                 start_pose=[0, 0, 0], clutter=clutter)


def test_a_box_is_seen_by_the_lidar_hides_a_tree_and_is_not_a_landmark():
    # a 1 m box at 8 m straight ahead, a tree right behind it, another tree in the open
    sc = Scenario(name="t", waypoints=[[0, 0], [50, 0]], landmarks=[[12, 0], [6, 6]], landmark_radii=[0.3, 0.3],
                  start_pose=[0, 0, 0], clutter=[[BOX, 8.0, 0.0, 0.0, 0.5, 0.5]])
    env = CarSensorsEnv(sc, NoiseConfig.noiseless(), landmark_source="lidar")
    obs, info = env.reset(seed=0)
    assert env.clean_readings.det_id.tolist() == [1]            # the oracle's ray to tree 0 hits the box
    assert obs["scan"][180] == pytest.approx(7.5, abs=1e-6)      # the box's face
    assert info["true_ids"][:info["n_detections"]].tolist() == [1]                      # the box is not a trunk
    assert obs["det_range"][0] == pytest.approx(math.hypot(6, 6), abs=1e-6)


def test_a_trunk_sized_bush_is_a_false_detection():
    sc = Scenario(name="t", waypoints=[[0, 0], [50, 0]], landmarks=[[10, -6]], landmark_radii=[0.3],
                  start_pose=[0, 0, 0], clutter=[[BUSH, 9.0, 3.0, 0.0, 0.3, 0.3]])
    env = CarSensorsEnv(sc, NoiseConfig.noiseless(), landmark_source="lidar")
    obs, info = env.reset(seed=0)
    assert sorted(info["true_ids"][:info["n_detections"]].tolist()) == [-1, 0]
