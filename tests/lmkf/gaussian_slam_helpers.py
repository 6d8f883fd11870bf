"""Helpers for the dense Gaussian SLAM filter tests (EKF, EKF+compass, CKF, ICKF).

A small kinematic world (envs.kinematic + Bailey's waypoint follower), a plain replay loop
(the call order of lmkf.estimator: update on epochs, then predict), and independent dense
versions of the vehicle and observation models written from the equations (not imported from
lmkf.vehicle), so that the reference filters in the tests share no code with the filters
under test.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.agents import WaypointFollower
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.envs.kinematic import simulate_log
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import with_noise

# A counter-clockwise square: heading 0, pi/2, +-pi (the west leg), -pi/2.
SQUARE = np.array([[40.0, 0.0], [40.0, 40.0], [0.0, 40.0], [0.0, 0.0]])


def loop_log(n_landmarks=20, n_steps=2000, seed=0, noise=None, loops=20, speed=2.0, noise_seed=1):
    """A noisy kinematic log driving loops of :data:`SQUARE` among random landmarks."""
    rng = np.random.default_rng(seed)
    landmarks = rng.uniform(-12.0, 52.0, (n_landmarks, 2))
    noise = noise or NoiseConfig()
    log = simulate_log(landmarks, WaypointFollower(SQUARE, speed, loops=loops), n_steps, noise=noise)
    return with_noise(log, noise, noise_seed)


def run(est, log, n_steps=None, every=None, check=None, start=0):
    """Replay steps [start, n_steps) of ``log`` into ``est``; call ``check(est, k)`` every
    ``every`` steps."""
    epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
    n = log.n_steps if n_steps is None else min(n_steps, log.n_steps)
    for k in range(start, n):
        if k in epochs:
            _, r, b, i = log.epoch(epochs[k])
            est.update(Detections(r, b, i, heading_rad=log.heading[k]))
        est.predict(Control(log.speed[k], log.steering[k], log.heading[k]), log.dt[k])
        if check is not None and every and (k + 1) % every == 0:
            check(est, k + 1)
    return est


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


# -- independent models (written from eq. 1 and eq. 3) ---------------------------------------
def f_motion(pose, v, G, dt, D):
    x, y, th = pose
    return np.array([x + v * dt * math.cos(th + G), y + v * dt * math.sin(th + G),
                     wrap(th + v * dt * math.sin(G) / D)])


def h_obs(pose, lm, offset=(0.0, 0.0)):
    x, y, th = pose
    sx = x + math.cos(th) * offset[0] - math.sin(th) * offset[1]
    sy = y + math.sin(th) * offset[0] + math.cos(th) * offset[1]
    dx, dy = lm[0] - sx, lm[1] - sy
    return np.array([math.hypot(dx, dy), wrap(math.atan2(dy, dx) - th)])


def g_init(pose, z, offset=(0.0, 0.0)):
    x, y, th = pose
    sx = x + math.cos(th) * offset[0] - math.sin(th) * offset[1]
    sy = y + math.sin(th) * offset[0] + math.cos(th) * offset[1]
    return np.array([sx + z[0] * math.cos(th + z[1]), sy + z[0] * math.sin(th + z[1])])


def is_symmetric_psd(P, tol=1e-9):
    P = np.asarray(P)
    if not np.all(np.isfinite(P)):
        return False
    scale = max(1.0, float(np.max(np.abs(np.diag(P)))))
    if np.max(np.abs(P - P.T)) > tol * scale:
        return False
    return float(np.linalg.eigvalsh(0.5 * (P + P.T)).min()) >= -tol * scale


def psd_violation(A, tol=1e-9):
    """None if ``A`` is finite, symmetric and PSD within ``tol`` relative to its own scale (the
    largest diagonal entry; an all-zero matrix is valid), else what is wrong."""
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return None
    if not np.all(np.isfinite(A)):
        return "not finite"
    scale = float(np.max(np.abs(np.diag(A))))
    if scale == 0.0:
        return None if not np.any(A) else "zero diagonal, non-zero entries"
    if np.max(np.abs(A - A.T)) > tol * scale:
        return f"asymmetric by {np.max(np.abs(A - A.T)) / scale:.2e} of its scale"
    w = float(np.linalg.eigvalsh(0.5 * (A + A.T)).min())
    return None if w >= -tol * scale else f"eigenvalue {w / scale:.2e} of its scale"


def state_violation(est, tol=1e-9):
    """None if the pose is finite and the pose, full and every landmark covariance pass
    :func:`psd_violation`, else what is wrong (issue 12's invariants)."""
    if not np.all(np.isfinite(est.pose)):
        return "pose not finite"
    for what, A in (("pose_cov", est.pose_cov), ("covariance", est.covariance)):
        bad = psd_violation(A, tol)
        if bad:
            return f"{what}: {bad}"
    for j, A in enumerate(est.landmark_covs):
        bad = psd_violation(A, tol)
        if bad:
            return f"landmark {j}: {bad}"
    return None
