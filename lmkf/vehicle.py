"""The vehicle motion model (eq. 1 of the paper, Bailey's simulator) and the range-bearing
observation model with a sensor lever arm. One implementation shared by every filter.

Reference point: the centre of the front axle, which moves along theta + G (eq. 1)::

    x' = x + v dt cos(theta + G)
    y' = y + v dt sin(theta + G)
    theta' = theta + v dt sin(G) / D

The sensor sits at s = p + R(theta) o, with o = (forward, left) offset in the vehicle frame.
Observation of landmark l: z = [|l - s|, atan2(l_y - s_y, l_x - s_x) - theta] (eq. 3).
All functions are vectorised over leading axes (particles, sigma points, landmarks).
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle


def motion(pose, v, G, dt, wheelbase):
    """Eq. (1) without noise. ``pose`` (..., 3); v, G broadcast against pose[..., 0]."""
    pose = np.asarray(pose, dtype=float)
    a = pose[..., 2] + G
    out = np.empty(np.shape(a) + (3,))              # a already has the broadcast shape
    vdt = v * dt
    out[..., 0] = pose[..., 0] + vdt * np.cos(a)
    out[..., 1] = pose[..., 1] + vdt * np.sin(a)
    out[..., 2] = wrap_angle(pose[..., 2] + vdt * np.sin(G) / wheelbase)
    return out


def motion_jacobians(theta, v, G, dt, wheelbase):
    """Bailey's Gv = d f / d pose (3x3) and Gu = d f / d [v, G] (3x2) at one pose."""
    s, c = np.sin(theta + G), np.cos(theta + G)
    Gv = np.array([[1.0, 0.0, -v * dt * s],
                   [0.0, 1.0, v * dt * c],
                   [0.0, 0.0, 1.0]])
    Gu = np.array([[dt * c, -v * dt * s],
                   [dt * s, v * dt * c],
                   [dt * np.sin(G) / wheelbase, v * dt * np.cos(G) / wheelbase]])
    return Gv, Gu


def sensor_position(pose, offset):
    """Position of the sensor s = p + R(theta) o, shape (..., 2)."""
    pose = np.asarray(pose, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    ox, oy = offset
    out = np.empty(pose.shape[:-1] + (2,))          # (filled in place: np.stack is slow for small arrays)
    out[..., 0] = pose[..., 0] + c * ox - s * oy
    out[..., 1] = pose[..., 1] + s * ox + c * oy
    return out


def observe(pose, landmark, offset=(0.0, 0.0)):
    """Predicted range and bearing (eq. 3) of ``landmark`` (..., 2) from ``pose`` (..., 3).

    Returns an array (..., 2) [range, bearing], bearing wrapped to [-pi, pi).
    """
    pose = np.asarray(pose, dtype=float)
    d = np.asarray(landmark, dtype=float) - sensor_position(pose, offset)
    r = np.hypot(d[..., 0], d[..., 1])
    b = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - pose[..., 2])
    out = np.empty(r.shape + (2,))
    out[..., 0] = r
    out[..., 1] = b
    return out


def observe_jacobians(pose, landmark, offset=(0.0, 0.0)):
    """Predicted observation and Jacobians Hv = dz/dpose (2x3), Hf = dz/dlandmark (2x2).

    Vectorised: ``landmark`` may be (n, 2), giving z (n, 2), Hv (n, 2, 3), Hf (n, 2, 2).

    A landmark at the sensor (squared distance 0 in floating point, e.g. one initialised from
    a range of 1e-17 m) has no Jacobian: its rows of Hv and Hf are NaN (its z is [0, -theta]),
    without dividing by zero; callers treat a NaN innovation covariance as "no match".
    """
    pose = np.asarray(pose, dtype=float)
    landmark = np.asarray(landmark, dtype=float)
    th = pose[2]
    c, s = np.cos(th), np.sin(th)
    ox, oy = offset
    sx = pose[0] + c * ox - s * oy
    sy = pose[1] + s * ox + c * oy
    dsdth = np.array([-s * ox - c * oy, c * ox - s * oy])
    dx = landmark[..., 0] - sx
    dy = landmark[..., 1] - sy
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    z = np.stack([r, wrap_angle(np.arctan2(dy, dx) - th) * np.ones_like(r)], axis=-1)
    at_sensor = ~(q > 0)
    if at_sensor.any():                              # divide by 1 there, then NaN the rows
        q = np.where(at_sensor, 1.0, q)
        r_div = np.where(at_sensor, 1.0, r)
    else:
        r_div = r
    Hf = np.empty(landmark.shape[:-1] + (2, 2))
    Hf[..., 0, 0] = dx / r_div
    Hf[..., 0, 1] = dy / r_div
    Hf[..., 1, 0] = -dy / q
    Hf[..., 1, 1] = dx / q
    if at_sensor.any():
        Hf[at_sensor] = np.nan
    Hv = np.empty(landmark.shape[:-1] + (2, 3))
    Hv[..., :, :2] = -Hf
    Hv[..., :, 2] = -(Hf @ dsdth)
    Hv[..., 1, 2] -= 1.0
    return z, Hv, Hf
