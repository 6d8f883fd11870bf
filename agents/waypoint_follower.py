"""Waypoint follower: T. Bailey's ``compute_steering`` (ekfslam_v1).

Each step turns the steering toward the current waypoint, seen at bearing b from the heading::

    dG = wrap(b - G)                                      # change that points at the waypoint
    dG = clip(dG, -rate dt, rate dt)                      # steering-rate limit (RATEG)
    G  = clip(G + dG, -G_max, G_max)                      # steering limit (MAXG)

(:func:`bailey_steering`). The waypoint comes from Bailey's switching rule
(:class:`envs.route.WaypointSwitch`, the one implementation, which also makes the navigation
envs' ``obs["waypoint"]``): :class:`WaypointFollower` applies it to a pose it is given (the
ground truth, when recording sensor logs); :class:`agents.EstimateFollower` steers on the env's
``obs["waypoint"]`` instead.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.envs.route import WaypointSwitch
from lmkf_gym.lmkf.angles import wrap_scalar


def bailey_steering(bearing: float, steering: float, max_step: float, max_steer: float) -> float:
    """The new steering angle G toward a waypoint at ``bearing`` (rad) from the heading."""
    dG = wrap_scalar(bearing - steering)
    dG = min(max(dG, -max_step), max_step)
    return min(max(steering + dG, -max_steer), max_steer)


def check_positive(owner: str, **values) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


class WaypointFollower:
    """Bailey's steering law over a list of waypoints, at a constant commanded speed.

    Parameters
    ----------
    waypoints : array (N, 2) of route points (m).
    speed_mps : commanded speed (m/s).
    max_steer_rad : steering limit MAXG (default 30 deg).
    rate_rad_s : steering-rate limit RATEG (default 20 deg/s).
    at_waypoint_m : distance at which a waypoint counts as reached (default 1 m).
    loops : how many times to drive the route (Bailey's NUMBER_LOOPS), default 1.
    """

    def __init__(self, waypoints, speed_mps=1.0, *, max_steer_rad=math.radians(30.0),
                 rate_rad_s=math.radians(20.0), at_waypoint_m=1.0, loops=1):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1 or not np.all(np.isfinite(wp)):
            raise ValueError(f"waypoints must be a finite (N, 2) array with N >= 1, got shape {wp.shape}")
        check_positive("WaypointFollower", speed_mps=speed_mps, max_steer_rad=max_steer_rad,
                       rate_rad_s=rate_rad_s, at_waypoint_m=at_waypoint_m)
        if int(loops) < 1:
            raise ValueError(f"WaypointFollower.loops must be >= 1, got {loops!r}")
        self.waypoints = wp
        self.speed_mps = float(speed_mps)
        self.max_steer_rad = float(max_steer_rad)
        self.rate_rad_s = float(rate_rad_s)
        self.at_waypoint_m = float(at_waypoint_m)
        self.loops = int(loops)
        self.switch = WaypointSwitch(wp, self.at_waypoint_m)
        self.reset()

    def reset(self) -> None:
        self.switch.reset()
        self.loop = 1
        self.steering = 0.0     # G commanded so far
        self.done = False

    @property
    def index(self) -> int:
        return self.switch.index

    @property
    def current_waypoint(self) -> np.ndarray:
        return self.waypoints[self.switch.index].copy()

    def act(self, pose, dt: float) -> np.ndarray:
        """Action [speed, steering] for the pose [x, y, theta]; [0, G] once the route is done."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        if self.done:
            return np.array([0.0, self.steering])
        wx, wy = self.switch.update(x, y)
        if self.switch.done:
            if self.loop < self.loops:
                self.loop += 1
                self.switch.reset()
                wx, wy = self.switch.waypoints[0]
            else:
                self.done = True
                return np.array([0.0, self.steering])
        self.steering = bailey_steering(math.atan2(wy - y, wx - x) - th, self.steering,
                                        self.rate_rad_s * dt, self.max_steer_rad)
        return np.array([self.speed_mps, self.steering])

    def __call__(self, pose, dt: float = 0.1) -> np.ndarray:
        return self.act(pose, dt)
