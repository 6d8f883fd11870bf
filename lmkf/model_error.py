"""How far a recorded motion departs from eq. (1), and that departure as process noise.

Every filter here predicts with eq. (1) of the paper (Bailey's kinematic model, front-axle
reference point, :func:`lmkf.vehicle.motion`)::

    x' = x + v dt cos(theta + G),  y' = y + v dt sin(theta + G),  theta' = theta + v dt sin(G) / D

A MuJoCo car does not move exactly so (tyre slip on turns, wheel damping). On a noise-free
log (truth and the noise-free odometry of :class:`~lmkf.log.SensorLog`) the residual of step k
is the true pose at k + 1 minus eq. (1) applied to the true pose at k with the noise-free
(v_k, G_k); it is split along and across the direction of motion a = theta_k + G_k::

    r_k = p_{k+1} - f(p_k, v_k, G_k)
    e_along_k = r_k . [cos a, sin a],   e_cross_k = r_k . [-sin a, cos a],
    e_theta_k = wrap(theta_{k+1} - theta_k - v_k dt_k sin(G_k) / D)

Process noise equivalent to that residual (:class:`ModelError`), by mean square (a bias is
included, not subtracted): a speed error of ``sqrt(mean(e_along^2)) / dt`` and a direction
error ``sqrt(mean((e_cross / (v dt))^2))``. The direction error is put on the steering angle,
which is where a slip angle acts (it turns the wheels' effective direction), so the filters'
own sigma_G channel carries it: :meth:`lmkf.config.FilterConfig.matching` with
``model_error=`` adds the two variances to sigma_v^2 and sigma_G^2. A filter that does not use
G (``lmkf_nosteer``, the paper's setting) gets no direction term from it.

The residual is systematic (the car slips the same way on every left turn), so white process
noise of the same variance is an approximation; it is what a filter can be told without a
richer vehicle model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.vehicle import motion


@dataclass(frozen=True)
class ModelError:
    """Extra process noise standing in for the model error (standard deviations, >= 0)."""

    sigma_v_mps: float = 0.0
    sigma_G_rad: float = 0.0

    def __post_init__(self):
        for name in ("sigma_v_mps", "sigma_G_rad"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0:
                raise ValueError(f"ModelError.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class MotionResidual:
    """Statistics of the residual of eq. (1) over one log (metres and radians per step)."""

    n_steps: int
    speed_mps: float  # mean odometry speed over the steps used
    along_mean_m: float
    along_rms_m: float
    cross_mean_m: float
    cross_rms_m: float
    heading_mean_rad: float
    heading_rms_rad: float
    model_error: ModelError

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "model_error"}
        d.update(sigma_v_model_mps=self.model_error.sigma_v_mps, sigma_G_model_rad=self.model_error.sigma_G_rad)
        return d


def motion_residuals(log: SensorLog, min_speed_mps: float = 0.05) -> np.ndarray:
    """(M, 3) residuals [e_along, e_cross, e_theta] of eq. (1) per step (see the module doc).

    Steps without truth at k or k + 1, or slower than ``min_speed_mps``, are left out. ``log``
    must hold noise-free odometry (a recorded log before :func:`envs.sensor_noise.with_noise`).
    """
    return _residuals(log, min_speed_mps)[0]


def _residuals(log, min_speed_mps):
    if not isinstance(log, SensorLog):
        raise TypeError(f"log must be a SensorLog, got {type(log).__name__}")
    if log.meta.get("noise_seed") is not None:
        raise ValueError("the model error is measured on the noise-free log; this one carries noise "
                         f"(noise_seed {log.meta['noise_seed']})")
    P, v, G, dt = log.true_pose, log.speed, log.steering, log.dt
    pred = motion(P[:-1], v[:-1], G[:-1], dt[:-1], log.wheelbase_m)
    r = P[1:] - pred
    r[:, 2] = wrap_angle(r[:, 2])
    a = P[:-1, 2] + G[:-1]
    c, s = np.cos(a), np.sin(a)
    out = np.column_stack([r[:, 0] * c + r[:, 1] * s, -r[:, 0] * s + r[:, 1] * c, r[:, 2]])
    keep = np.isfinite(out).all(axis=1) & (v[:-1] >= min_speed_mps)
    return out[keep], v[:-1][keep], dt[:-1][keep]


def measure_model_error(log: SensorLog, min_speed_mps: float = 0.05) -> MotionResidual:
    """Residual statistics of ``log`` and the :class:`ModelError` equivalent to them."""
    res, v, dt = _residuals(log, min_speed_mps)
    if res.shape[0] == 0:
        raise ValueError("measure_model_error: no step with known truth and speed >= "
                         f"{min_speed_mps} m/s in the log")
    ms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731 - root mean square
    me = ModelError(sigma_v_mps=ms(res[:, 0] / dt), sigma_G_rad=ms(res[:, 1] / (v * dt)))
    return MotionResidual(n_steps=int(res.shape[0]), speed_mps=float(v.mean()),
                          along_mean_m=float(res[:, 0].mean()), along_rms_m=ms(res[:, 0]),
                          cross_mean_m=float(res[:, 1].mean()), cross_rms_m=ms(res[:, 1]),
                          heading_mean_rad=float(res[:, 2].mean()), heading_rms_rad=ms(res[:, 2]),
                          model_error=me)
