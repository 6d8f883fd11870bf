"""lmkf: LMKF SLAM and its baselines, data association, metrics and sensor-log replay.

Pure numpy/scipy/filterpy: nothing here imports MuJoCo or Gymnasium.
"""

from lmkf.angles import wrap_angle
from lmkf.config import FilterConfig
from lmkf.estimator import Control, Detections, Estimator, EstimatorStats
from lmkf.log import LogFormatError, SensorLog
from lmkf.noise import NoiseConfig
from lmkf.registry import ESTIMATORS, estimator_class, make_estimator

__all__ = [
    "Control", "Detections", "ESTIMATORS", "Estimator", "EstimatorStats", "FilterConfig",
    "LogFormatError", "NoiseConfig", "SensorLog", "estimator_class", "make_estimator", "wrap_angle",
]


def __getattr__(name):  # lazy: replay pulls in metrics
    if name in ("replay", "RunResult"):
        from lmkf import replay as _replay
        return getattr(_replay, name)
    raise AttributeError(f"module 'lmkf' has no attribute {name!r}")
