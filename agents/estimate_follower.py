"""Bailey's waypoint follower steering on a navigation env's ``obs["waypoint"]``.

The steering law is :func:`agents.waypoint_follower.bailey_steering` (``compute_steering`` of
ekfslam_v1: steering-rate and steering limits, constant speed), fed with the bearing of the
current waypoint that the env observes: in ``LMKF/CarSlamNav-v0`` it is computed on the
*estimated* pose (the switching rule, :class:`envs.route.WaypointSwitch`, runs in the env at
its ``at_waypoint_m``), so the car follows the route as the estimator sees it and the error of
the estimate becomes the car's error; in ``LMKF/CarNav-v0`` it is the true one.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.agents.waypoint_follower import bailey_steering, check_positive


class EstimateFollower:
    """Bailey's steering law on ``obs["waypoint"]`` = [range, bearing]; stops on ``route_done``.

    Parameters
    ----------
    speed_mps : commanded speed (m/s).
    accel_mps2 : the commanded speed ramps up (and down) at most this fast (m/s^2). Bailey's
        kinematic vehicle jumps to V at once; the MuJoCo car's rear wheels would spin and the
        encoders report speed the car does not have, so the ramp keeps the odometry honest.
        ``None`` or ``inf``: no ramp (Bailey's behaviour).
    max_steer_rad, rate_rad_s : steering limit MAXG and rate limit RATEG.

    The waypoint switching distances are the env's (``at_waypoint_m``, ``at_goal_m`` of
    ``LMKF/CarSlamNav-v0``): the follower has no route of its own.
    """

    def __init__(self, speed_mps: float = 2.0, *, accel_mps2: float | None = 1.0,
                 max_steer_rad: float = math.radians(30.0), rate_rad_s: float = math.radians(20.0)):
        if not isinstance(speed_mps, (int, float)) or isinstance(speed_mps, bool):
            raise ValueError(f"EstimateFollower.speed_mps must be a finite number > 0, got {speed_mps!r} "
                             "(the follower steers on obs['waypoint'] and takes no waypoints)")
        check_positive("EstimateFollower", speed_mps=speed_mps, max_steer_rad=max_steer_rad,
                       rate_rad_s=rate_rad_s)
        accel = math.inf if accel_mps2 is None else accel_mps2
        if isinstance(accel, bool) or not isinstance(accel, (int, float)) or not accel > 0:
            raise ValueError(f"EstimateFollower.accel_mps2 must be > 0 (or None), got {accel_mps2!r}")
        self.speed_mps = float(speed_mps)
        self.accel_mps2 = float(accel)
        self.max_steer_rad = float(max_steer_rad)
        self.rate_rad_s = float(rate_rad_s)
        self.reset()

    def reset(self) -> None:
        self.speed_cmd = 0.0
        self.steering = 0.0
        self.done = False

    def act(self, obs, dt: float = 0.1) -> np.ndarray:
        """Action [speed, steering] from ``obs["waypoint"]`` and ``obs["route_done"]``."""
        rng, bearing = (float(v) for v in obs["waypoint"])
        if not math.isfinite(rng + bearing):
            raise ValueError(f"EstimateFollower: the observed waypoint is not finite: {obs['waypoint']}")
        self.done = bool(obs["route_done"][0] > 0.5)
        target = 0.0
        if not self.done:
            self.steering = bailey_steering(bearing, self.steering, self.rate_rad_s * dt, self.max_steer_rad)
            target = self.speed_mps
        step = self.accel_mps2 * dt
        self.speed_cmd = min(max(target, self.speed_cmd - step), self.speed_cmd + step)
        return np.array([self.speed_cmd, self.steering])

    def __call__(self, obs, dt: float = 0.1) -> np.ndarray:
        return self.act(obs, dt)
