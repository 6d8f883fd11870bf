"""models: the MuJoCo car (MJCF generated from its parameters), the world built from a
scenario, and the scenario data files. Imports only MuJoCo and numpy."""

# first: chooses MuJoCo's OpenGL backend (MUJOCO_GL) before any module here imports mujoco
from lmkf_gym.models import gl_backend  # noqa: F401  # isort: skip
from lmkf_gym.models.car import (TIMESTEP_S, TREE_GROUP, CarParams, ackermann_angles, bicycle_angle,
                        car_xml)
from lmkf_gym.models.scenario_construction import random_scenario
from lmkf_gym.models.scenarios import SCENARIO_NAMES, Scenario, ScenarioFormatError, load_scenario
from lmkf_gym.models.world import build_model, tree_geom_ids, world_xml

__all__ = [
    "CarParams", "SCENARIO_NAMES", "Scenario", "ScenarioFormatError", "TIMESTEP_S", "TREE_GROUP",
    "ackermann_angles", "bicycle_angle", "build_model", "car_xml", "load_scenario",
    "random_scenario", "tree_geom_ids", "world_xml",
]
