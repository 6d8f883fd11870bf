"""Scenario files a new user writes by hand: bad seeds, names and degenerate routes are a
ScenarioFormatError naming the file (issue 9 sec. 7)."""

from __future__ import annotations

import json
import pytest

from lmkf_gym.models.scenarios import MIN_ROUTE_LENGTH_M, Scenario, ScenarioFormatError, load_scenario

GOOD = {"name": "hand", "waypoints": [[0, 0], [30, 0]], "landmarks": [[10, 5]],
        "landmark_radii": [0.3], "start_pose": [0, 0, 0], "seed": 4}


def _file(tmp_path, **changes):
    path = tmp_path / "hand.json"
    path.write_text(json.dumps({**GOOD, **changes}))
    return str(path)


def test_a_valid_hand_written_file_loads(tmp_path):
    assert load_scenario(_file(tmp_path)).seed == 4
    data = dict(GOOD)
    del data["seed"]
    (tmp_path / "noseed.json").write_text(json.dumps(data))
    assert load_scenario(str(tmp_path / "noseed.json")).seed == -1


@pytest.mark.parametrize("seed", [None, "x", "3", 1.5, True, -2, [1]])
def test_a_bad_seed_names_the_file_and_the_field(tmp_path, seed):
    path = _file(tmp_path, seed=seed)
    with pytest.raises(ScenarioFormatError, match=rf"{path}: seed must be an integer >= 0"):
        load_scenario(path)


@pytest.mark.parametrize("field", ["name", "description"])
def test_name_and_description_must_be_strings(tmp_path, field):
    path = _file(tmp_path, **{field: None})
    with pytest.raises(ScenarioFormatError, match=rf"{path}: {field} must be a string"):
        load_scenario(path)


@pytest.mark.parametrize("waypoints", [[[0, 0], [0, 0]], [[5, 5], [5, 5], [5, 5]], [[0, 0], [0.5, 0]]])
def test_a_degenerate_route_is_refused(tmp_path, waypoints):
    path = _file(tmp_path, waypoints=waypoints)
    with pytest.raises(ScenarioFormatError, match=rf"{path}: the route .* at least {MIN_ROUTE_LENGTH_M} m"):
        load_scenario(path)
    with pytest.raises(ValueError, match="degenerate route"):
        Scenario(name="x", waypoints=waypoints, landmarks=[], landmark_radii=[], start_pose=[0, 0, 0])


def test_scenario_seed_is_checked_in_the_constructor():
    with pytest.raises(ValueError, match="seed must be an integer"):
        Scenario(name="x", waypoints=[[0, 0], [9, 0]], landmarks=[], landmark_radii=[],
                 start_pose=[0, 0, 0], seed=1.5)


def test_a_missing_scenario_file_is_named(tmp_path):
    missing = str(tmp_path / "nowhere.json")
    with pytest.raises(ScenarioFormatError, match=rf"scenario file {missing} does not exist"):
        load_scenario(missing)


@pytest.mark.parametrize("field, value, bad", [
    ("waypoints", [[0, 0], ["30", 0]], "'30'"), ("waypoints", [[0, 0], [30, True]], "True"),
    ("landmarks", [[10, "5"]], "'5'"), ("landmark_radii", [True], "True"),
    ("start_pose", [0, 0, "0"], "'0'"), ("start_pose", [0, None, 0], "None"),
    ("clutter", [[0, 1, 2, 0, False, 0.5]], "False")])
def test_numbers_given_as_strings_or_booleans_are_refused_not_coerced(tmp_path, field, value, bad):
    """Issue 22 sec. 4: ``"1"`` and ``true`` used to become 1.0 silently."""
    path = _file(tmp_path, **{field: value})
    with pytest.raises(ScenarioFormatError, match=rf"{path}: {field} must hold JSON numbers only, got {bad}"):
        load_scenario(path)
