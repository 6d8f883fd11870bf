"""The world model is built through mujoco.MjSpec: a scenario file cannot change the physics
(issue 22 sec. 2), and the compiled models are those of the MJCF-text version they replaced."""

import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from lmkf_gym.models import scenarios as scn
from lmkf_gym.models.random_worlds import random_world
from lmkf_gym.models.scenarios import Scenario, ScenarioFormatError, load_scenario
from lmkf_gym.models.world import build_model, world_xml

CLUTTERED = Path(__file__).resolve().parents[2] / "docs" / "results" / "scenarios" / "cluttered_1.json"
#: the issue's two payloads: one set gravity to -200, the other added an invisible wall at x = 5.6 m
GRAVITY = 'x"><option gravity="0 0 -200"/>'
WALL = ('x"><worldbody><geom name="wall" type="box" pos="5.6 0 1" size="0.1 20 1" contype="2" '
        'conaffinity="2" rgba="0 0 0 0"/></worldbody>')


def model_digest(m: mujoco.MjModel) -> str:
    """sha256 over every array of the compiled model (names included) and its option, visual
    and statistic structs."""
    h = hashlib.sha256()
    for k in sorted(dir(m)):
        v = getattr(m, k, None) if not k.startswith("_") else None
        if isinstance(v, np.ndarray):
            h.update(k.encode() + np.ascontiguousarray(v).tobytes())
    for obj in (m.opt, m.stat, m.vis.global_, m.vis.map, m.vis.quality, m.vis.headlight):
        h.update(repr([(a, repr(getattr(obj, a))) for a in dir(obj) if not a.startswith("_")]).encode())
    return h.hexdigest()[:16]


def _models():
    sc = load_scenario("closed_loop")
    cl = load_scenario(CLUTTERED)
    rw = random_world(1, 1, {"clutter_per_100m": 5})
    return {"closed_loop": build_model(sc),
            "cluttered_1": build_model(cl),
            "cluttered_1/pool": build_model(cl, tree_slots=cl.n_landmarks + 20, extent_m=300.0, clutter_slots=30),
            "random_d0_2": build_model(random_world(2, 0)),
            "random_d1_1_clutter/pool": build_model(rw, tree_slots=400, extent_m=250.0, clutter_slots=80)}


#: digests of the same models compiled from the MJCF text that world.py wrote before (commit
#: a5c0392, f-strings); 43 models (stored, random with and without clutter, pools) were compared
#: field by field when the change was made, all identical
TEXT_VERSION = {"closed_loop": "f50f3ecc327626e1", "cluttered_1": "1ff3ba951dfd1712",
                "cluttered_1/pool": "1f9017356a98a8f0", "random_d0_2": "b148ea5ea1c03d61",
                "random_d1_1_clutter/pool": "058529fbdb32f70e"}


def test_compiled_models_are_those_of_the_text_version():
    got = {k: model_digest(m) for k, m in _models().items()}
    assert got == TEXT_VERSION


def _write(tmp_path, **changes):
    data = load_scenario("open_loop").to_json()
    data.update(changes)
    path = tmp_path / "shared.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("payload", [GRAVITY, WALL], ids=["gravity", "wall"])
def test_a_name_with_mjcf_in_it_is_refused_naming_the_field(tmp_path, payload):
    with pytest.raises(ScenarioFormatError, match=r"shared\.json: name must be"):
        load_scenario(_write(tmp_path, name=payload))
    with pytest.raises(ValueError, match="name must be"):
        Scenario(name=payload, waypoints=[[0, 0], [9, 0]], landmarks=[], landmark_radii=[], start_pose=[0, 0, 0])


@pytest.mark.parametrize("payload", [GRAVITY, WALL], ids=["gravity", "wall"])
def test_a_name_cannot_change_the_model_even_past_the_check(payload):
    clean = load_scenario("open_loop")
    forced = load_scenario("open_loop")
    object.__setattr__(forced, "name", payload)      # past the name check: the builder alone
    m0, m = build_model(clean), build_model(forced)
    assert m.ngeom == m0.ngeom
    np.testing.assert_array_equal(m.opt.gravity, m0.opt.gravity)
    np.testing.assert_array_equal(m.geom_pos, m0.geom_pos)
    assert mujoco.MjModel.from_xml_string(world_xml(forced)).ngeom == m0.ngeom   # the text is escaped


@pytest.mark.parametrize("name", ["closed_loop", "random_d1_12", "cluttered_1", "w[380m]", "a.b-c+(2)"])
def test_the_names_the_project_makes_are_valid(name):
    assert scn.name_problem(name) is None


def test_scenario_sizes_are_capped_with_the_field_named(tmp_path, monkeypatch):
    n = scn.MAX_LANDMARKS + 1
    lm = np.c_[np.arange(n) * 0.01, np.full(n, 50.0)]
    with pytest.raises(ScenarioFormatError, match=f"landmarks has {n} rows, more than MAX_LANDMARKS"):
        load_scenario(_write(tmp_path, landmarks=lm.tolist(), landmark_radii=[0.2] * n))
    monkeypatch.setattr(scn, "MAX_FILE_BYTES", 1000)
    with pytest.raises(ScenarioFormatError, match="larger than MAX_FILE_BYTES = 1000 bytes"):
        load_scenario(_write(tmp_path))


def test_the_mjcf_text_compiles_to_the_same_world_within_its_printed_digits():
    sc = load_scenario("closed_loop")
    exact, text = build_model(sc), mujoco.MjModel.from_xml_string(world_xml(sc))
    assert text.ngeom == exact.ngeom and text.nbody == exact.nbody
    np.testing.assert_allclose(text.geom_pos, exact.geom_pos, rtol=0, atol=6e-5)
    np.testing.assert_allclose(text.geom_size, exact.geom_size, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(text.opt.gravity, exact.opt.gravity)
