"""Bailey's waypoint follower acting on a SLAM estimate (the observation of ``SlamObservation``).

The steering law is :class:`agents.WaypointFollower` (``compute_steering`` of ekfslam_v1:
next waypoint within 1 m, steering-rate and steering limits, constant speed), fed with the
*estimated* pose ``obs["pose"]`` instead of the true one. The car therefore follows the route
as the estimator sees it; the error of the estimate becomes the car's error.
"""

from __future__ import annotations

import math

import numpy as np

from agents.waypoint_follower import WaypointFollower


class EstimateFollower:
    """:class:`WaypointFollower` on the estimated pose of a :class:`envs.SlamObservation`.

    Parameters
    ----------
    waypoints : the route (N, 2) the env observes (``env.unwrapped.route.waypoints``).
    speed_mps : commanded speed (m/s).
    accel_mps2 : the commanded speed ramps up (and down) at most this fast (m/s^2). Bailey's
        kinematic vehicle jumps to V at once; the MuJoCo car's rear wheels would spin and the
        encoders report speed the car does not have, so the ramp keeps the odometry honest.
        ``None`` or ``inf``: no ramp (Bailey's behaviour).
    at_goal_m : Bailey's switching distance for the *last* waypoint (the route is done once the
        estimate is this close to it); default ``at_waypoint_m``. A larger ``at_waypoint_m``
        then works as a lookahead without stopping the car short of its goal.
    **kwargs : ``max_steer_rad``, ``rate_rad_s``, ``at_waypoint_m`` of :class:`WaypointFollower`.

    Its waypoint index follows the same switching rule as the wrapper's ``waypoint``
    observation (Bailey's AT_WAYPOINT on the estimated position), so both point at the same
    waypoint.
    """

    def __init__(self, waypoints, speed_mps: float = 2.0, *, accel_mps2: float | None = 1.0,
                 at_goal_m: float | None = None, **kwargs):
        self.follower = WaypointFollower(waypoints, speed_mps, **kwargs)
        self.at_waypoint_m = self.follower.at_waypoint_m
        if at_goal_m is not None and not (math.isfinite(at_goal_m) and at_goal_m > 0):
            raise ValueError(f"EstimateFollower.at_goal_m must be > 0 or None, got {at_goal_m!r}")
        self.at_goal_m = self.at_waypoint_m if at_goal_m is None else float(at_goal_m)
        accel = math.inf if accel_mps2 is None else float(accel_mps2)
        if not accel > 0:
            raise ValueError(f"EstimateFollower.accel_mps2 must be > 0 (or None), got {accel_mps2!r}")
        self.accel_mps2 = accel
        self.reset()

    def reset(self) -> None:
        self.follower.reset()
        self.speed_cmd = 0.0

    @property
    def done(self) -> bool:
        """True once the estimate has reached the last waypoint (the follower then stops)."""
        return self.follower.done

    @property
    def index(self) -> int:
        return self.follower.index

    def act(self, obs, dt: float = 0.1) -> np.ndarray:
        """Action [speed, steering] from the observation's estimated pose."""
        pose = obs["pose"]
        if not math.isfinite(float(pose[0]) + float(pose[1]) + float(pose[2])):
            raise ValueError(f"EstimateFollower: the observed pose is not finite: {pose}")
        f = self.follower
        # Bailey's rule with its radius; the last waypoint (the goal) has its own
        f.at_waypoint_m = self.at_goal_m if f.index == len(f.waypoints) - 1 else self.at_waypoint_m
        action = f.act(pose, dt)
        if not f.done and f.index == len(f.waypoints) - 1 and f.at_waypoint_m != self.at_goal_m:
            # just switched to the goal: Bailey's act used the lookahead radius for the step
            f.at_waypoint_m = self.at_goal_m
        step = self.accel_mps2 * dt
        self.speed_cmd = min(max(float(action[0]), self.speed_cmd - step), self.speed_cmd + step)
        action[0] = self.speed_cmd
        return action

    def __call__(self, obs, dt: float = 0.1) -> np.ndarray:
        return self.act(obs, dt)
