"""envs: the MuJoCo car simulation, its noisy sensors, Gymnasium envs and sensor-log recording.

Importing this package registers (idempotently) the Gymnasium ids below, so
``gym.make("LMKF/CarSensors-v0", ...)`` works after ``import lmkf_gym.envs`` and
``gym.make("lmkf_gym.envs:LMKF/CarSensors-v0", ...)`` works without a prior import (Gymnasium
imports the module before the ``:``; it reads no plug-in entry points: docs/envs.md).
"""

import lmkf_gym.models.gl_backend  # noqa: F401  # isort: skip  (first: MUJOCO_GL before mujoco)

import gymnasium as gym

from lmkf_gym.envs.car_sensors import CarSensorsEnv, SensorReadings
from lmkf_gym.envs.physics import CarPhysics
from lmkf_gym.envs.record import record_log
from lmkf_gym.envs.sensors import LandmarkSensor, Lidar
from lmkf_gym.envs.slam_wrapper import SlamObservation, SlamObserver
from lmkf_gym.lmkf.noise import NoiseConfig

# id -> entry point. Other env modules add their line here.
ENV_IDS = {
    "LMKF/CarSensors-v0": "lmkf_gym.envs.car_sensors:CarSensorsEnv",
    "LMKF/CarNav-v0": "lmkf_gym.envs.car_nav:CarNavEnv",
    "LMKF/CarSlamNav-v0": "lmkf_gym.envs.car_nav:CarSlamNavEnv",
    "LMKF/PolicyNav-v0": "lmkf_gym.envs.policy_nav:PolicyNavEnv",
    "LMKF/CarExplore-v0": "lmkf_gym.envs.explore:CarExploreEnv",
}
#: id -> the batched env (envs.vector): gym.make_vec(id, num_envs=N,
#: vectorization_mode="vector_entry_point", **kwargs); also make_vec's default mode for these ids
VECTOR_ENTRY_POINTS = {
    "LMKF/CarSensors-v0": "lmkf_gym.envs.vector:car_sensors",
    "LMKF/CarNav-v0": "lmkf_gym.envs.vector:car_nav",
    "LMKF/CarSlamNav-v0": "lmkf_gym.envs.vector:car_slam_nav",
    "LMKF/PolicyNav-v0": "lmkf_gym.envs.vector:policy_nav",
    "LMKF/CarExplore-v0": "lmkf_gym.envs.explore:batched",
}


def _register() -> None:
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, vector_entry_point=VECTOR_ENTRY_POINTS[env_id])


_register()

__all__ = ["CarPhysics", "CarSensorsEnv", "ENV_IDS", "VECTOR_ENTRY_POINTS", "LandmarkSensor", "Lidar", "NoiseConfig",
           "SensorReadings", "SlamObservation", "SlamObserver", "record_log"]
