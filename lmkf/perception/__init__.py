"""Perception: landmarks from raw sensor data (pure numpy, no MuJoCo).

:mod:`lmkf.perception.trees` turns one planar laser scan into tree-trunk detections (range,
bearing and diameter with a covariance, unknown ids), on a live scan of ``LMKF/CarSensors-v0``
or on a recorded one alike.
"""

from lmkf_gym.lmkf.perception.trees import TreeDetections, TreeExtractor, TreeExtractorConfig, extract_trees
from lmkf_gym.lmkf.perception.model import lidar_detection_sigmas
from lmkf_gym.lmkf.perception.truth import match_to_truth

__all__ = ["TreeDetections", "TreeExtractor", "TreeExtractorConfig", "extract_trees", "lidar_detection_sigmas",
           "match_to_truth"]
