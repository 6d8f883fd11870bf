"""Configuration shared by every estimator: frozen, validated dataclasses.

Each estimator module defines its own subclass of :class:`FilterConfig` with its specific
fields (particles, use of G, ...). :func:`lmkf.make_estimator` builds one from flat keyword
arguments and names the valid fields when a keyword is wrong.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.validation import DEFAULT_MAX_RANGE_M, MAX_RANGE_LIMIT_M, real_number, real_vector


#: :meth:`FilterConfig.matching` accepts detections up to this many times the sensor's range
RANGE_MARGIN = 10.0


@dataclass(frozen=True)
class FilterConfig:
    """What every filter assumes about the noise, the vehicle and data association.

    Attributes
    ----------
    sigma_v_mps, sigma_G_rad, sigma_theta_rad, sigma_r_m, sigma_phi_rad :
        noise standard deviations the filter assumes (must be > 0).
    wheelbase_m : distance D between the axles (eq. 1); the reference point is the front axle.
    sensor_offset_m : (forward, left) position of the range-bearing sensor relative to the
        reference point, in the vehicle frame (0, 0 in simulation; the laser lever arm on
        Victoria Park).
    initial_pose : known initial pose [x, y, theta] of the reference point (the map frame).
    known_association : use the ids that come with detections (the simulator's); when False,
        or for detections with id -1, gated nearest neighbour on the NIS is used.
    gate_reject, gate_augment : NIS gates (Bailey): match below ``gate_reject``, new landmark
        above ``gate_augment``, drop in between.
    max_range_m : the farthest detection the filter accepts (m). A farther one is an
        implausible input: ``update`` raises a ValueError naming ``det_range`` and leaves the
        state as it was (:func:`lmkf.validation.check_ranges`). Default
        :data:`lmkf.validation.DEFAULT_MAX_RANGE_M` (10 km); :meth:`matching` raises it to
        ``RANGE_MARGIN`` (10) times the sensor's ``NoiseConfig.max_range_m`` when that is
        larger; at most :data:`lmkf.validation.MAX_RANGE_LIMIT_M` (1e6 m).
    """

    sigma_v_mps: float = 0.1
    sigma_G_rad: float = math.radians(1.0)
    sigma_theta_rad: float = math.radians(1.0)
    sigma_r_m: float = 0.1
    sigma_phi_rad: float = math.radians(1.0)
    wheelbase_m: float = 1.0
    sensor_offset_m: tuple[float, float] = (0.0, 0.0)
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    known_association: bool = True
    gate_reject: float = 4.0
    gate_augment: float = 25.0
    max_range_m: float = DEFAULT_MAX_RANGE_M

    def __post_init__(self):
        cls = type(self).__name__
        for name in ("sigma_v_mps", "sigma_G_rad", "sigma_theta_rad", "sigma_r_m", "sigma_phi_rad",
                     "wheelbase_m", "gate_reject", "gate_augment", "max_range_m"):
            value = real_number(cls, name, getattr(self, name))   # numpy scalars ok, bools not
            if value <= 0:
                raise ValueError(f"{cls}.{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.max_range_m > MAX_RANGE_LIMIT_M:
            raise ValueError(f"{cls}.max_range_m must be at most {MAX_RANGE_LIMIT_M:g} m, got {self.max_range_m!r}")
        if self.gate_augment < self.gate_reject:
            raise ValueError(f"{cls}.gate_augment ({self.gate_augment}) must be >= gate_reject "
                             f"({self.gate_reject})")
        for name, size in (("sensor_offset_m", 2), ("initial_pose", 3)):
            object.__setattr__(self, name, real_vector(cls, name, getattr(self, name), size))
        if not isinstance(self.known_association, (bool, np.bool_)):
            raise ValueError(f"{cls}.known_association must be True or False, got {self.known_association!r}")
        object.__setattr__(self, "known_association", bool(self.known_association))

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_kwargs(cls, **kwargs):
        """Build from flat keywords; an unknown keyword -> ValueError listing the valid ones."""
        valid = cls.field_names()
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; valid fields: {valid}")
        return cls(**kwargs)

    @classmethod
    def matching(cls, noise, model_error=None, **overrides):
        """Assume the noise of a :class:`lmkf.noise.NoiseConfig` (each sigma floored at 1e-6).

        ``model_error``: None (off, the default), or a :class:`lmkf.model_error.ModelError`
        measured on the log (:func:`lmkf.model_error.measure_model_error`): its variances are
        added as process noise, sigma_v^2 + sigma_v,model^2 and sigma_G^2 + sigma_G,model^2,
        so that the filter also allows for the departure of the true motion from eq. (1).
        """
        floor = 1e-6
        sv, sg = noise.sigma_v_mps, noise.sigma_G_rad
        if model_error is not None:
            sv, sg = math.hypot(sv, model_error.sigma_v_mps), math.hypot(sg, model_error.sigma_G_rad)
        values = dict(sigma_v_mps=max(sv, floor), sigma_G_rad=max(sg, floor),
                      sigma_theta_rad=max(noise.sigma_theta_rad, floor),
                      sigma_r_m=max(noise.sigma_r_m, floor), sigma_phi_rad=max(noise.sigma_phi_rad, floor))
        if RANGE_MARGIN * noise.max_range_m > DEFAULT_MAX_RANGE_M:
            values["max_range_m"] = min(RANGE_MARGIN * noise.max_range_m, MAX_RANGE_LIMIT_M)
        values.update(overrides)
        return cls.from_kwargs(**values)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)
