"""The detection noise the filters assume in lidar mode, from measurements of the extractor.

``lmkf-gym bench perception`` drives the closed loop (3 m/s, waypoint follower on the true
pose) with ``landmark_source="lidar"`` and the default lidar noise (LMS-class: sigma 10 mm,
10 mm quantisation, 1 % dropouts), and compares every detection matched to a true trunk with
that trunk's true centre (docs/perception.md has the table). Over the whole run (about 750
matched detections) the RMS errors were

    range   0.0286 m    (0.015 m at 5-10 m, 0.038 m at 20-25 m; mean +0.001 m)
    bearing 0.0317 deg  (mean +0.0002 deg)

The filters assume the RMS over all ranges, rounded up: sigma_r = 0.03 m, sigma_phi = 0.035 deg
at the default beam noise. The fit's errors are linear in the beam noise (least squares), so
for another lidar noise both scale with beam_sigma / beam_sigma_default, where beam_sigma =
sqrt(lidar_sigma_r^2 + resolution^2 / 12) (:attr:`TreeExtractorConfig.beam_sigma_m`).
tests/envs/test_lidar_landmarks.py re-measures them on a shorter drive.
"""

from __future__ import annotations

import math

#: measured RMS errors of the extractor's detections at the default lidar noise (see above)
MEASURED_SIGMA_R_M = 0.0286
MEASURED_SIGMA_PHI_RAD = math.radians(0.0317)
#: what the filters assume at the default lidar noise (the measurements rounded up)
ASSUMED_SIGMA_R_M = 0.03
ASSUMED_SIGMA_PHI_RAD = math.radians(0.035)
#: beam sigma of the default lidar noise, sqrt(0.01^2 + 0.01^2 / 12)
DEFAULT_BEAM_SIGMA_M = math.sqrt(0.01 ** 2 + 0.01 ** 2 / 12.0)


def lidar_detection_sigmas(noise) -> dict:
    """``{"sigma_r_m": ..., "sigma_phi_rad": ...}`` a filter should assume for detections
    extracted from a scan with the lidar noise of ``noise`` (a :class:`lmkf.noise.NoiseConfig`);
    see the module docstring for where the numbers come from."""
    beam = math.sqrt(noise.lidar_sigma_r_m ** 2 + noise.lidar_range_resolution_m ** 2 / 12.0)
    scale = beam / DEFAULT_BEAM_SIGMA_M
    return {"sigma_r_m": ASSUMED_SIGMA_R_M * scale, "sigma_phi_rad": ASSUMED_SIGMA_PHI_RAD * scale}
