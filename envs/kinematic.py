"""A kinematic (no physics) simulator of eq. (1) that makes :class:`~lmkf.log.SensorLog` s.

Bailey's simulator, which the paper used: the reference point (front axle) moves exactly by
eq. (1) under the commanded (speed, steering); landmarks inside ``max_range_m`` and the field
of view are detected every ``steps_per_observation`` steps (no occlusion). It is the
independent, physics-free counterpart of the MuJoCo logs (``envs.record_log``), beside it here
because both simulate (``lmkf`` keeps only what runs on recorded data); used by the estimator
tests, the sweeps' ``kinematic`` and ``tiny`` log sources and quick experiments. The logs it makes
keep ``meta["source"] = "lmkf.kinematic"`` (the name they were recorded under).
"""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.vehicle import motion, observe


def simulate_log(landmarks, driver, n_steps, *, start_pose=(0.0, 0.0, 0.0), noise=None,
                 wheelbase_m=1.0, name="kinematic") -> SensorLog:
    """Drive ``driver(pose, dt) -> (speed, steering)`` for up to ``n_steps`` steps.

    Stops early when the driver has an attribute ``done`` that becomes True. The log holds
    noise-free values; draw noise with :func:`envs.sensor_noise.with_noise`.
    """
    noise = noise or NoiseConfig()
    landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    dt = noise.control_period_s
    every = noise.steps_per_observation
    pose = np.asarray(start_pose, dtype=float)
    poses, speeds, steers, obs = [], [], [], []
    det = ([], [], [], [])
    for k in range(int(n_steps)):
        if getattr(driver, "done", False):
            break
        if k % every == 0:
            obs.append(k)
            if len(landmarks):
                z = observe(pose, landmarks)
                vis = np.flatnonzero((z[:, 0] <= noise.max_range_m) & (np.abs(z[:, 1]) <= noise.fov_rad / 2))
                det[0].extend([k] * len(vis))
                det[1].extend(z[vis, 0])
                det[2].extend(z[vis, 1])
                det[3].extend(vis)
        v, G = driver(pose, dt)
        poses.append(pose)
        speeds.append(float(v))
        steers.append(float(G))
        pose = motion(pose, float(v), float(G), dt, wheelbase_m)
    K = len(poses)
    poses = np.array(poses)
    return SensorLog(
        t=np.arange(K) * dt, dt=np.full(K, dt), true_pose=poses, speed=np.array(speeds),
        steering=np.array(steers), heading=poses[:, 2].copy(), obs_steps=np.array(obs, dtype=np.int64),
        det_step=np.array(det[0], dtype=np.int64), det_range=np.array(det[1], dtype=float),
        det_bearing=np.array(det[2], dtype=float), det_id=np.array(det[3], dtype=np.int64),
        landmarks=landmarks,
        meta=dict(scenario=name, source="lmkf.kinematic", wheelbase_m=float(wheelbase_m),
                  sensor_offset_m=[0.0, 0.0], observation_period_s=noise.observation_period_s,
                  control_period_s=dt, max_range_m=noise.max_range_m))
