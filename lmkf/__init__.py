"""lmkf: LMKF SLAM and its baselines, data association, metrics and sensor-log replay.

Pure numpy/scipy/filterpy: nothing here imports MuJoCo or Gymnasium.
"""

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator, EstimatorStats, StateOverflowError
from lmkf_gym.lmkf.log import LogFormatError, SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import ESTIMATORS, build, check_names, estimator_class, make_estimator, slam_estimators
# Imported eagerly: a lazy module __getattr__ would be shadowed by the submodule lmkf.replay
# as soon as it is imported, turning lmkf.replay into the module instead of the function.
from lmkf_gym.lmkf.replay import RunResult, replay  # noqa: E402  (cheap: numpy only at import)

__all__ = [
    "Control", "Detections", "ESTIMATORS", "Estimator", "EstimatorStats", "FilterConfig",
    "LogFormatError", "NoiseConfig", "RunResult", "SensorLog", "StateOverflowError", "build",
    "check_names", "estimator_class", "make_estimator", "slam_estimators",
    "replay", "wrap_angle",
]


