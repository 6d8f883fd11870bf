"""The sensor noise model: what the simulated sensors draw and what the filters assume.

Defaults are the paper's Table 1 (Bahreinian et al., Section 3): sigma_v 0.1 m/s,
sigma_G 1 deg, sigma_theta 1 deg, sigma_r 0.1 m, sigma_phi 1 deg, maximum range 25 m,
observation period 2 s, control at 10 Hz. Beyond the paper, and off by default: a constant
compass bias, a hard-iron offset of the magnetometer, missed detections and clutter.

All angles are radians and all lengths metres; degrees appear only at the user's edge
(CLI flags, :meth:`NoiseConfig.from_degrees`).

The generator that draws this noise is the simulators' (:mod:`envs.sensor_noise`: the live
MuJoCo sensors and the noise a recorded log gets per seed); the filters read only this
configuration (:meth:`lmkf.config.FilterConfig.matching`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from lmkf_gym.lmkf.validation import real_number, real_vector


@dataclass(frozen=True)
class NoiseConfig:
    """Sensor noise and sensing geometry (SI units, radians).

    Attributes
    ----------
    sigma_v_mps : standard deviation of the measured speed (m/s).
    sigma_G_rad : standard deviation of the measured steering angle G (rad).
    sigma_theta_rad : standard deviation of the compass heading (rad).
    sigma_r_m : standard deviation of a landmark range (m).
    sigma_phi_rad : standard deviation of a landmark bearing (rad).
    max_range_m : landmarks farther than this are not detected (m).
    fov_rad : field of view of the landmark sensor, centred on the heading (rad).
    observation_period_s : time between landmark observation epochs (s).
    control_period_s : control (and odometry/compass sampling) period dt (s).
    compass_bias_rad : constant error added to every compass heading (rad).
    hard_iron : hard-iron offset of the magnetometer in the body frame, as a fraction of the
        horizontal earth field (x forward, y left). It makes a heading-dependent error.
    p_miss : probability that a visible landmark is not reported in an epoch.
    clutter_per_epoch : mean number (Poisson) of spurious detections per epoch, uniform in
        range (0, max_range_m) and bearing over the field of view, with id -1.
    lidar_sigma_r_m : standard deviation of the range of one lidar beam (m). Default 0.01 m: the
        statistical error (1 sigma) of a SICK LMS291 in mm mode at 1-20 m, 10 mm (SICK, *LMS
        200 / LMS 211 / LMS 220 / LMS 221 / LMS 291 Laser Measurement Systems, Technical
        Description*, 2006, technical data); the LMS200 is quoted at 5 mm up to 8 m. The
        datasheet's systematic error (typ. +-35 mm for the LMS291) is a slowly varying offset,
        not white noise, and is not modelled. See :func:`noisy_scan` and docs/perception.md.
    lidar_range_resolution_m : the scan's ranges are rounded to multiples of this (m); 0 = no
        quantisation. Default 0.01 m: the 10 mm resolution of the LMS2xx range output.
    lidar_p_dropout : probability that a beam returns nothing (reads ``lidar_max_range_m``),
        independently per beam and scan. Default 0.01: an assumption (the datasheet gives no
        figure; dark or wet bark and grazing incidence lose returns outdoors).
    lidar_max_range_m : a beam without a return within this range reads this value (m). Default
        30 m: the LMS291's range at 10 % reflectivity (80 m at high reflectivity). Landmarks
        extracted from the scan are still reported only up to ``max_range_m``.
    """

    sigma_v_mps: float = 0.1
    sigma_G_rad: float = math.radians(1.0)
    sigma_theta_rad: float = math.radians(1.0)
    sigma_r_m: float = 0.1
    sigma_phi_rad: float = math.radians(1.0)
    max_range_m: float = 25.0
    fov_rad: float = math.pi
    observation_period_s: float = 2.0
    control_period_s: float = 0.1
    compass_bias_rad: float = 0.0
    hard_iron: tuple[float, float] = (0.0, 0.0)
    p_miss: float = 0.0
    clutter_per_epoch: float = 0.0
    lidar_sigma_r_m: float = 0.01
    lidar_range_resolution_m: float = 0.01
    lidar_p_dropout: float = 0.01
    lidar_max_range_m: float = 30.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name != "hard_iron":   # real numbers (numpy scalars ok; bools, strings refused)
                object.__setattr__(self, f.name, real_number("NoiseConfig", f.name, getattr(self, f.name)))
        for name in ("sigma_v_mps", "sigma_G_rad", "sigma_theta_rad", "sigma_r_m", "sigma_phi_rad",
                     "clutter_per_epoch", "lidar_sigma_r_m", "lidar_range_resolution_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"NoiseConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("max_range_m", "observation_period_s", "control_period_s", "lidar_max_range_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"NoiseConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.fov_rad <= 2 * math.pi:
            raise ValueError(f"NoiseConfig.fov_rad must be in (0, 2 pi], got {self.fov_rad!r}")
        if not 0 <= self.p_miss < 1:
            raise ValueError(f"NoiseConfig.p_miss must be in [0, 1), got {self.p_miss!r}")
        if not 0 <= self.lidar_p_dropout < 1:
            raise ValueError(f"NoiseConfig.lidar_p_dropout must be in [0, 1), got {self.lidar_p_dropout!r}")
        ratio = self.observation_period_s / self.control_period_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                "NoiseConfig.observation_period_s must be a whole multiple of control_period_s, "
                f"got {self.observation_period_s!r} and {self.control_period_s!r}")
        hi = real_vector("NoiseConfig", "hard_iron", self.hard_iron, 2)
        if math.hypot(*hi) >= 1:
            raise ValueError("NoiseConfig.hard_iron must be smaller than the earth field (norm < 1), "
                             f"got {self.hard_iron!r}")
        object.__setattr__(self, "hard_iron", hi)

    @property
    def steps_per_observation(self) -> int:
        """Control steps between observation epochs."""
        return int(round(self.observation_period_s / self.control_period_s))

    def to_dict(self) -> dict:
        """Every field by name, JSON-ready (``hard_iron`` as a list); ``NoiseConfig(**d)`` reads it back."""
        d = dataclasses.asdict(self)
        d["hard_iron"] = list(d["hard_iron"])
        return d

    @classmethod
    def noiseless(cls, **overrides) -> "NoiseConfig":
        """Every standard deviation zero, and a lidar without quantisation or dropouts (geometry
        and timing as the defaults unless overridden)."""
        base = dict(sigma_v_mps=0.0, sigma_G_rad=0.0, sigma_theta_rad=0.0, sigma_r_m=0.0,
                    sigma_phi_rad=0.0, lidar_sigma_r_m=0.0, lidar_range_resolution_m=0.0,
                    lidar_p_dropout=0.0)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def from_degrees(cls, *, sigma_G_deg=1.0, sigma_theta_deg=1.0, sigma_phi_deg=1.0,
                     compass_bias_deg=0.0, **others) -> "NoiseConfig":
        """Build from angles in degrees (the paper's units); other fields as in the class."""
        return cls(sigma_G_rad=math.radians(sigma_G_deg), sigma_theta_rad=math.radians(sigma_theta_deg),
                   sigma_phi_rad=math.radians(sigma_phi_deg),
                   compass_bias_rad=math.radians(compass_bias_deg), **others)

    def replace(self, **changes) -> "NoiseConfig":
        return dataclasses.replace(self, **changes)
