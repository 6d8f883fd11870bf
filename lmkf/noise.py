"""The sensor noise model, shared by the live MuJoCo sensors (``envs``) and log replay.

Defaults are the paper's Table 1 (Bahreinian et al., Section 3): sigma_v 0.1 m/s,
sigma_G 1 deg, sigma_theta 1 deg, sigma_r 0.1 m, sigma_phi 1 deg, maximum range 25 m,
observation period 2 s, control at 10 Hz. Beyond the paper, and off by default: a constant
compass bias, a hard-iron offset of the magnetometer, missed detections and clutter.

All angles are radians and all lengths metres; degrees appear only at the user's edge
(CLI flags, :meth:`NoiseConfig.from_degrees`).

The noise is drawn from a caller-supplied :class:`numpy.random.Generator`, so the same seed
gives the same numbers (MuJoCo's sensor ``noise`` attribute adds nothing).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle, wrap_scalar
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


def heading_from_field(bx, by):
    """Heading from the horizontal magnetometer components in the body frame.

    With the earth field along world +x, the body-frame field is [cos psi, -sin psi], so
    psi = atan2(-b_y, b_x). The one implementation: the simulated magnetometer
    (:class:`envs.physics.CarPhysics`) and the hard-iron model below both use it (it lives
    here, not in ``models.car``, because lmkf must not import the MuJoCo side). Python floats
    take a math fast path.
    """
    if type(bx) is float and type(by) is float:
        return math.atan2(-by, bx)
    return np.arctan2(-np.asarray(by, dtype=float), np.asarray(bx, dtype=float))


def compass_error_free(true_heading, hard_iron=(0.0, 0.0)):
    """Heading a magnetometer with a hard-iron offset reports, before white noise and bias.

    The body-frame field is b = R(psi)^T [1, 0] + h = [cos psi + h_x, -sin psi + h_y].
    """
    psi = np.asarray(true_heading, dtype=float)
    hx, hy = hard_iron
    if hx == 0.0 and hy == 0.0:
        return psi.copy() if psi.ndim else float(psi)
    return heading_from_field(np.cos(psi) + hx, -np.sin(psi) + hy)


def noisy_controls(speed, steering, heading, noise: NoiseConfig, rng: np.random.Generator):
    """Measured speed, steering and compass heading: true values plus noise (any equal shapes).

    Draw order is fixed (speed, steering, heading) so a seed gives the same numbers.
    The heading includes the hard-iron distortion and the constant bias, and is wrapped.
    Three Python floats (one live control step) take a scalar fast path that draws the same
    three normals (``standard_normal(3)`` yields the same stream as three single draws) and
    returns the same 0-d arrays.
    """
    if type(speed) is float and type(steering) is float and type(heading) is float:
        return tuple(map(np.array, noisy_control_floats(speed, steering, heading, noise, rng)))
    speed = np.asarray(speed, dtype=float)
    steering = np.asarray(steering, dtype=float)
    heading = np.asarray(heading, dtype=float)
    n_v = rng.standard_normal(speed.shape)
    n_g = rng.standard_normal(steering.shape)
    n_t = rng.standard_normal(heading.shape)
    meas_speed = speed + noise.sigma_v_mps * n_v
    meas_steer = steering + noise.sigma_G_rad * n_g
    meas_head = wrap_angle(compass_error_free(heading, noise.hard_iron) + noise.compass_bias_rad
                           + noise.sigma_theta_rad * n_t)
    return meas_speed, meas_steer, np.asarray(meas_head, dtype=float)


def noisy_control_floats(speed: float, steering: float, heading: float, noise: NoiseConfig,
                         rng: np.random.Generator) -> tuple[float, float, float]:
    """:func:`noisy_controls` of one control step's three Python floats, as Python floats (the
    live env's path: the same three normals, ``standard_normal(3)``, and the same arithmetic)."""
    n_v, n_g, n_t = rng.standard_normal(3).tolist()
    return noisy_control_normals(speed, steering, heading, noise, n_v, n_g, n_t)


def noisy_control_normals(speed: float, steering: float, heading: float, noise: NoiseConfig,
                          n_v: float, n_g: float, n_t: float) -> tuple[float, float, float]:
    """:func:`noisy_control_floats` with its three standard normals given (speed, steering,
    compass), e.g. from a block drawn ahead by one ``standard_normal`` call: a Generator's
    normals come in the same sequence one call or many."""
    hx, hy = noise.hard_iron
    psi = heading if (hx == 0.0 and hy == 0.0) else \
        heading_from_field(math.cos(heading) + hx, -math.sin(heading) + hy)
    h = psi + noise.compass_bias_rad + noise.sigma_theta_rad * n_t
    return speed + noise.sigma_v_mps * n_v, steering + noise.sigma_G_rad * n_g, wrap_scalar(h)


def noisy_detections(ranges, bearings, ids, noise: NoiseConfig, rng: np.random.Generator):
    """One epoch's detections with missed detections, range/bearing noise and clutter.

    Parameters are the noise-free ranges (m), bearings (rad, 0 = forward, positive left)
    and true ids of the visible landmarks. Returns (ranges, bearings, ids) as new arrays;
    clutter has id -1. Noisy ranges are clipped at 0; bearings are wrapped.
    """
    ranges = np.asarray(ranges, dtype=float)
    bearings = np.asarray(bearings, dtype=float)
    ids = np.asarray(ids, dtype=np.int64)
    n = ranges.shape[0]
    keep = rng.random(n) >= noise.p_miss if noise.p_miss > 0 else np.ones(n, dtype=bool)
    n_r = rng.standard_normal(n)
    n_b = rng.standard_normal(n)
    r = np.maximum(ranges + noise.sigma_r_m * n_r, 0.0)[keep]
    b = np.asarray(wrap_angle(bearings + noise.sigma_phi_rad * n_b), dtype=float).reshape(-1)[keep]
    i = ids[keep]
    if noise.clutter_per_epoch > 0:
        m = int(rng.poisson(noise.clutter_per_epoch))
        if m:
            cr = rng.uniform(0.0, noise.max_range_m, m)
            cb = rng.uniform(-noise.fov_rad / 2, noise.fov_rad / 2, m)
            r = np.concatenate([r, cr])
            b = np.concatenate([b, cb])
            i = np.concatenate([i, -np.ones(m, dtype=np.int64)])
    return r, b, i


def noisy_scan(clean_ranges, noise: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """One lidar scan as the laser reports it, from the noise-free ray-cast ranges.

    For each beam i with a return (clean range rho_i < ``lidar_max_range_m``)::

        rho_i' = Q(rho_i + sigma * n_i),  n_i ~ N(0, 1),  Q(x) = res * round(x / res)

    (sigma = ``lidar_sigma_r_m``, res = ``lidar_range_resolution_m``, no rounding when 0),
    clipped to [0, max]; with probability ``lidar_p_dropout`` the beam is lost and reads
    max = ``lidar_max_range_m``, as does a beam without a return. Draw order is fixed (one normal
    per beam, then one uniform per beam, whether the beam hit or not), so a seed gives the same
    scan. Works on one scan (B,) or a stack (S, B). Returns a new array.
    """
    clean = np.asarray(clean_ranges, dtype=float)
    rmax = noise.lidar_max_range_m
    n = rng.standard_normal(clean.shape)
    u = rng.random(clean.shape)
    hit = clean < rmax
    out = clean + noise.lidar_sigma_r_m * n
    res = noise.lidar_range_resolution_m
    if res > 0:
        out = np.round(out / res) * res
    np.clip(out, 0.0, rmax, out=out)
    out[~hit | (u < noise.lidar_p_dropout)] = rmax
    return out
