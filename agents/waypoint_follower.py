"""Waypoint follower: T. Bailey's ``compute_steering`` (ekfslam_v1), acting on a pose.

The pose may be the ground truth (recording sensor logs) or a SLAM estimate (closed-loop
navigation). Each call turns the steering toward the current waypoint::

    dG = wrap(atan2(w_y - y, w_x - x) - theta - G)        # change that points at the waypoint
    dG = clip(dG, -rate dt, rate dt)                      # steering-rate limit (RATEG)
    G  = clip(G + dG, -G_max, G_max)                      # steering limit (MAXG)

and switches to the next waypoint once the current one is within ``at_waypoint_m``.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf.angles import wrap_scalar as _wrap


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
        for name, value in (("speed_mps", speed_mps), ("max_steer_rad", max_steer_rad),
                            ("rate_rad_s", rate_rad_s), ("at_waypoint_m", at_waypoint_m)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"WaypointFollower.{name} must be a finite number > 0, got {value!r}")
        if int(loops) < 1:
            raise ValueError(f"WaypointFollower.loops must be >= 1, got {loops!r}")
        self.waypoints = wp
        self.speed_mps = float(speed_mps)
        self.max_steer_rad = float(max_steer_rad)
        self.rate_rad_s = float(rate_rad_s)
        self.at_waypoint_m = float(at_waypoint_m)
        self.loops = int(loops)
        self.reset()

    def reset(self) -> None:
        self.index = 0          # current waypoint
        self.loop = 1
        self.steering = 0.0     # G commanded so far
        self.done = False

    @property
    def current_waypoint(self) -> np.ndarray:
        return self.waypoints[min(self.index, len(self.waypoints) - 1)].copy()

    def act(self, pose, dt: float) -> np.ndarray:
        """Action [speed, steering] for the pose [x, y, theta]; [0, G] once the route is done."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        if self.done:
            return np.array([0.0, self.steering])
        w = self.waypoints[self.index]
        if (w[0] - x) ** 2 + (w[1] - y) ** 2 < self.at_waypoint_m ** 2:
            self.index += 1
            if self.index >= len(self.waypoints):
                if self.loop < self.loops:
                    self.loop += 1
                    self.index = 0
                else:
                    self.index = len(self.waypoints) - 1
                    self.done = True
                    return np.array([0.0, self.steering])
            w = self.waypoints[self.index]
        dG = _wrap(math.atan2(w[1] - y, w[0] - x) - th - self.steering)
        limit = self.rate_rad_s * dt
        dG = min(max(dG, -limit), limit)
        self.steering = min(max(self.steering + dG, -self.max_steer_rad), self.max_steer_rad)
        return np.array([self.speed_mps, self.steering])

    def __call__(self, pose, dt: float = 0.1) -> np.ndarray:
        return self.act(pose, dt)
