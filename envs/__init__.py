"""envs: the MuJoCo car simulation, its noisy sensors, Gymnasium envs and sensor-log recording.

Importing this package registers (idempotently) the Gymnasium ids below, so
``gym.make("LMKF/CarSensors-v0", ...)`` works after ``import envs`` and
``gym.make("envs:LMKF/CarSensors-v0", ...)`` works without a prior import.
"""

import lmkf_gym.models.gl_backend  # noqa: F401  # isort: skip  (first: MUJOCO_GL before mujoco)

import gymnasium as gym

from lmkf_gym.envs.car_sensors import CarSensorsEnv, SensorReadings
from lmkf_gym.envs.physics import CarPhysics
from lmkf_gym.envs.record import record_log
from lmkf_gym.envs.sensors import LandmarkSensor, Lidar
from lmkf_gym.lmkf.noise import NoiseConfig

# id -> entry point. Other env modules add their line here.
ENV_IDS = {
    "LMKF/CarSensors-v0": "lmkf_gym.envs.car_sensors:CarSensorsEnv",
    "LMKF/CarNav-v0": "lmkf_gym.envs.car_nav:CarNavEnv",
    "LMKF/CarSlamNav-v0": "lmkf_gym.envs.car_nav:CarSlamNavEnv",
    "LMKF/PolicyNav-v0": "lmkf_gym.envs.policy_nav:PolicyNavEnv",
}


def _register() -> None:
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)


_register()

__all__ = ["CarPhysics", "CarSensorsEnv", "ENV_IDS", "LandmarkSensor", "Lidar", "NoiseConfig",
           "SensorReadings", "record_log"]


def __getattr__(name):  # lazy: the SLAM wrapper pulls in the estimators
    if name in ("SlamObservation", "SlamObserver"):
        from lmkf_gym.envs import slam_wrapper
        return getattr(slam_wrapper, name)
    raise AttributeError(f"module 'envs' has no attribute {name!r}")
