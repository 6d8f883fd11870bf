"""Scenario files: the paper's two paths, landmark placement, loading and bad files."""

import json
import math

import numpy as np
import pytest

from lmkf_gym.models import SCENARIO_NAMES, ScenarioFormatError, load_scenario, random_scenario
from lmkf_gym.models.make_scenarios import SEEDS
from lmkf_gym.models.routes import densify, distance_to_polyline
from lmkf_gym.models.scenario_construction import paper_scenario, visibility_fraction


@pytest.mark.parametrize("name,length,count", [("closed_loop", 1350.0, 139), ("open_loop", 577.0, 63)])
def test_paper_scenarios_have_the_papers_length_and_landmark_count(name, length, count):
    sc = load_scenario(name)
    assert abs(sc.path_length / length - 1) <= 0.03
    assert sc.n_landmarks == count == sc.landmark_radii.shape[0]
    np.testing.assert_allclose(sc.start_pose[:2], sc.waypoints[0])


def test_closed_loop_fits_200m_square_starts_at_origin_and_ends_where_it_started():
    sc = load_scenario("closed_loop")
    pts = np.vstack([sc.waypoints, sc.landmarks])
    assert np.ptp(pts[:, 0]) <= 200 and np.ptp(pts[:, 1]) <= 200
    np.testing.assert_allclose(sc.start_pose, [0, 0, 0])
    np.testing.assert_allclose(sc.waypoints[-1], [0, 0], atol=1e-9)


def test_open_loop_has_no_loops():
    sc = load_scenario("open_loop")
    d = densify(sc.waypoints, 2.0)
    far = np.abs(np.arange(len(d))[:, None] - np.arange(len(d))[None]) > 40   # > 80 m apart along it
    dist = np.hypot(*(d[:, None] - d[None]).transpose(2, 0, 1))
    assert dist[far].min() > 30.0


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_landmarks_are_clear_of_the_route_and_two_are_visible_along_most_of_it(name):
    sc = load_scenario(name)
    clearance = distance_to_polyline(sc.landmarks, densify(sc.waypoints, 0.5)) - sc.landmark_radii
    assert clearance.min() >= 3.0
    assert visibility_fraction(sc.waypoints, sc.landmarks, max_range_m=25.0) >= 0.9


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_stored_files_are_reproduced_by_the_seeded_generator(name):
    stored, made = load_scenario(name), paper_scenario(name, SEEDS[name])
    np.testing.assert_allclose(stored.waypoints, made.waypoints, atol=1e-5)
    np.testing.assert_allclose(stored.landmarks, made.landmarks, atol=1e-5)
    np.testing.assert_allclose(stored.landmark_radii, made.landmark_radii, atol=1e-5)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_route_curvature_is_within_the_steering_limit(name):
    # turning through three consecutive waypoints: radius >= D / tan(30 deg) for D = 2.83 m
    wp = load_scenario(name).waypoints
    a, b, c = wp[:-2], wp[1:-1], wp[2:]
    ab, bc, ca = (np.hypot(*(b - a).T), np.hypot(*(c - b).T), np.hypot(*(a - c).T))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    radius = ab * bc * ca / np.maximum(2 * cross, 1e-12)
    assert radius.min() >= 2.83 / math.tan(math.radians(30)) * 1.5


def test_unknown_scenario_lists_the_valid_names():
    with pytest.raises(ValueError, match="closed_loop.*open_loop"):
        load_scenario("figure_eight")


@pytest.mark.parametrize("content,problem", [
    ("{not json", "not valid JSON"),
    (json.dumps({"waypoints": [[0, 0], [1, 0]], "landmarks": [], "start_pose": [0, 0, 0]}), "missing keys"),
    (json.dumps({"waypoints": [[0, 0], [1, 0]], "landmarks": [[5, 5]], "landmark_radii": [0.3, 0.2],
                 "start_pose": [0, 0, 0]}), "landmark_radii has 2 entries"),
    (json.dumps({"waypoints": [[0, 0], [1, 0]], "landmarks": [[5, 5]], "landmark_radii": [-0.3],
                 "start_pose": [0, 0, 0]}), "must all be > 0"),
    (json.dumps({"waypoints": [[0, 0]], "landmarks": [[5, 5]], "landmark_radii": [0.3],
                 "start_pose": [0, 0, 0]}), "N >= 2"),
    (json.dumps({"waypoints": [[0, 0], [1, "x"]], "landmarks": [[5, 5]], "landmark_radii": [0.3],
                 "start_pose": [0, 0, 0]}), "waypoints must hold JSON numbers only, got 'x'"),
])
def test_malformed_scenario_file_error_names_the_file_and_the_problem(tmp_path, content, problem):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ScenarioFormatError) as err:
        load_scenario(str(path))
    assert str(path) in str(err.value) and problem in str(err.value)


@pytest.mark.parametrize("kind", ["loop", "open"])
def test_random_scenario_is_reproducible_per_seed_and_valid(kind):
    a, b, c = random_scenario(5, kind=kind), random_scenario(5, kind=kind), random_scenario(6, kind=kind)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    assert not np.array_equal(a.waypoints, c.waypoints)
    clearance = distance_to_polyline(a.landmarks, densify(a.waypoints, 0.5)) - a.landmark_radii
    assert clearance.min() >= 3.0 and a.n_landmarks >= 2
    if kind == "loop":
        np.testing.assert_allclose(a.waypoints[0], a.waypoints[-1], atol=1e-9)


def test_scenario_round_trips_through_json(tmp_path):
    sc = random_scenario(3, n_landmarks=20)
    sc.save(tmp_path / "s.json")
    back = load_scenario(str(tmp_path / "s.json"))
    assert back.name == sc.name and back.n_landmarks == 20
    np.testing.assert_allclose(back.landmarks, sc.landmarks, atol=1e-6)
