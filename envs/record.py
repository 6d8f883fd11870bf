"""Record a sensor log: drive the simulator once and keep the noise-free readings and the truth.

The log (:class:`lmkf.log.SensorLog`) holds, per control step k, the true reference-point pose
and compass heading at ``t[k]``, the noise-free odometry (mean speed and steering) of the
interval [t_k, t_k + dt] that takes step k to step k + 1 (see
:class:`envs.car_sensors.CarSensorsEnv` and :mod:`envs.physics` for their definitions), and at
every observation epoch the noise-free detections (range, bearing, true id). Noise is drawn
later, per seed, by :func:`envs.sensor_noise.with_noise`, so one physics run serves many
noise seeds and every estimator.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.envs.car_sensors import CarSensorsEnv
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig


def record_log(scenario, driver, *, speed_mps: float | None = None, noise: NoiseConfig | None = None,
               seed: int = 0, max_steps: int | None = None, wheelbase_m: float = 1.0,
               stop_on_collision: bool = False, **env_kwargs) -> SensorLog:
    """Drive ``scenario`` with ``driver`` on ground truth and return the noise-free log.

    Parameters
    ----------
    scenario : scenario name, .json path or :class:`models.Scenario`.
    driver : either an object with ``act(pose, dt) -> [speed, steering]`` and a ``done``
        attribute (e.g. ``agents.WaypointFollower``; it is ``reset()`` first if it has that
        method), or a callable ``driver(true_pose) -> (speed, steering)``. It is given the true
        pose [x, y, theta] of the reference point.
    speed_mps : recorded in ``meta["speed"]`` (default: ``driver.speed_mps`` if it exists).
    noise : only its sensing geometry and timing are used (``max_range_m``, ``fov_rad``,
        ``observation_period_s``, ``control_period_s``); the readings are recorded noise-free.
    seed : seed of the env reset (the physics is deterministic; kept for completeness).
    max_steps : stop after this many control steps (default: when the driver is done, or at
        ``10 * path_length / speed`` steps as a guard when there is no ``done``).
    wheelbase_m : D of the car.
    stop_on_collision : stop at the first collision with a tree.
    env_kwargs : further keywords of :class:`CarSensorsEnv` (e.g. ``max_detections``).

    Returns
    -------
    SensorLog with ``meta``: scenario, wheelbase_m, sensor_offset_m, observation_period_s,
    control_period_s, max_range_m, fov_rad, speed, recorded_noise (None: noise-free),
    steps, collisions, sim_unstable, driver_done.
    """
    noise = NoiseConfig() if noise is None else noise
    clean = NoiseConfig.noiseless(max_range_m=noise.max_range_m, fov_rad=noise.fov_rad,
                                  observation_period_s=noise.observation_period_s,
                                  control_period_s=noise.control_period_s)
    env_kwargs.setdefault("max_detections", 256)
    env = CarSensorsEnv(scenario, clean, wheelbase_m=wheelbase_m, **env_kwargs)
    try:
        return _record(env, driver, speed_mps, seed, max_steps, stop_on_collision)
    finally:
        env.close()


def _record(env, driver, speed_mps, seed, max_steps, stop_on_collision) -> SensorLog:
    sc = env.scenario
    dt = env.dt
    act = getattr(driver, "act", None)
    if act is not None and hasattr(driver, "reset"):
        driver.reset()
    if speed_mps is None:
        speed_mps = getattr(driver, "speed_mps", None)
    if max_steps is None:
        if act is None or not hasattr(driver, "done"):
            guard_speed = speed_mps or 1.0
            max_steps = int(math.ceil(10 * sc.path_length / guard_speed / dt))
        else:
            max_steps = 10 ** 7
    _, info = env.reset(seed=seed)
    t, dts, poses, speed, steering, heading = [], [], [], [], [], []
    obs_steps, det_step, det_r, det_b, det_i = [], [], [], [], []
    collisions = 0
    unstable = False
    done = False
    k = 0
    while True:
        rd = env.clean_readings
        t.append(k * dt)
        dts.append(dt)
        poses.append(rd.pose)
        # speed[k], steering[k]: the odometry of [t_k, t_k + dt], reported after the next step
        # (a last step that is not driven keeps speed 0 and the current steering angle)
        speed.append(0.0)
        steering.append(rd.steering)
        heading.append(rd.heading)
        if rd.epoch:
            obs_steps.append(k)
            n = len(rd.det_id)
            det_step.append(np.full(n, k, dtype=np.int64))
            det_r.append(rd.det_range)
            det_b.append(rd.det_bearing)
            det_i.append(rd.det_id)
        if k + 1 >= max_steps:
            break
        pose = info["true_pose"]
        a = act(pose, dt) if act is not None else driver(pose)
        if act is not None and getattr(driver, "done", False):
            done = True
            break
        _, _, _, truncated, info = env.step(np.asarray(a, dtype=float))
        interval = env.clean_readings
        speed[k] = interval.speed
        steering[k] = interval.steering
        k += 1
        collisions += int(info["collision"])
        if info["sim_unstable"]:
            unstable = True
            break
        if stop_on_collision and info["collision"]:
            break
    cat = lambda xs, dtype: np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype=dtype)  # noqa: E731
    meta = {
        "scenario": sc.name, "wheelbase_m": env.wheelbase_m, "sensor_offset_m": list(env.sensor_offset_m),
        "observation_period_s": env.noise.observation_period_s, "control_period_s": dt,
        "max_range_m": env.noise.max_range_m, "fov_rad": env.noise.fov_rad,
        "speed": None if speed_mps is None else float(speed_mps), "recorded_noise": None,
        "steps": k + 1, "collisions": collisions, "sim_unstable": unstable, "driver_done": done,
        "path_length_m": sc.path_length, "source": "envs.record_log (MuJoCo)",
    }
    if unstable:
        n = len(t) - 1  # drop the last (reset) sample
        t, dts, poses, speed, steering, heading = t[:n], dts[:n], poses[:n], speed[:n], steering[:n], heading[:n]
    return SensorLog(
        t=np.array(t), dt=np.array(dts), true_pose=np.array(poses, dtype=float).reshape(-1, 3),
        speed=np.array(speed), steering=np.array(steering), heading=np.array(heading),
        obs_steps=np.array([s for s in obs_steps if s < len(t)], dtype=np.int64),
        det_step=cat(det_step, np.int64), det_range=cat(det_r, float),
        det_bearing=cat(det_b, float), det_id=cat(det_i, np.int64),
        landmarks=np.asarray(sc.landmarks, dtype=float), meta=meta)
