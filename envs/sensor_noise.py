"""The simulated sensors' noise: what the simulator adds to the true values.

One implementation, used by the live MuJoCo sensors (:class:`envs.car_sensors.CarSensorsEnv`,
:class:`envs.sensors.Lidar`) and by the noise a recorded noise-free log gets per seed
(:func:`with_noise`, the paired runs of the sweeps). The noise model's parameters are
:class:`lmkf.noise.NoiseConfig`, which the filters read to assume the same noise; the filters
never draw from it.

The noise is drawn from a caller-supplied :class:`numpy.random.Generator`, so the same seed
gives the same numbers (MuJoCo's sensor ``noise`` attribute adds nothing).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle, wrap_scalar
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.validation import check_seed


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


def with_noise(log: SensorLog, noise: NoiseConfig, seed: int) -> SensorLog:
    """A new log: ``log`` (noise-free, as recorded) with sensor noise drawn from ``seed``.

    Speed, steering and heading get white noise (plus the compass bias and hard-iron
    distortion of ``noise``); detections get range/bearing noise, missed detections and
    clutter. Observation epochs are subsampled to ``noise.observation_period_s`` (which
    must be a whole multiple of the recorded period) and detections beyond
    ``noise.max_range_m`` are removed. Truth is unchanged. Same seed, same numbers.
    """
    if not isinstance(noise, NoiseConfig):
        raise TypeError(f"noise must be a NoiseConfig, got {type(noise).__name__}")
    seed = check_seed("with_noise", seed)
    rng = np.random.default_rng(seed)
    speed, steering, heading = noisy_controls(log.speed, log.steering, log.heading, noise, rng)
    obs = log.subsampled_epochs(noise.observation_period_s)
    steps, ranges, bearings, ids = [], [], [], []
    for j in obs:
        k, r, b, i = log.epoch(j)
        keep = r <= noise.max_range_m
        rr, bb, ii = noisy_detections(r[keep], b[keep], i[keep], noise, rng)
        steps.append(np.full(rr.shape[0], k, dtype=np.int64))
        ranges.append(rr)
        bearings.append(bb)
        ids.append(ii)
    cat = lambda xs, dtype: np.concatenate(xs) if xs else np.zeros(0, dtype=dtype)  # noqa: E731
    meta = dict(log.meta)
    meta["noise"] = noise.to_dict()
    meta["noise_seed"] = int(seed)
    return dataclasses.replace(
        log, speed=speed, steering=steering, heading=heading, obs_steps=log.obs_steps[obs],
        det_step=cat(steps, np.int64), det_range=cat(ranges, float),
        det_bearing=cat(bearings, float), det_id=cat(ids, np.int64), meta=meta)
