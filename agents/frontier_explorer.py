"""A frontier explorer for ``LMKF/CarExplore-v0``: drive to the nearest frontier of the visited area.

Classical frontier-based exploration (Yamauchi, "A frontier-based approach for autonomous
exploration", CIRA 1997) on the env's ``obs["visited"]`` window (estimated vehicle frame): a
*frontier* cell is an unvisited cell (0) of the survey area with a visited 4-neighbour (1). The
agent picks the nearest frontier cell at least ``min_target_m`` away, keeps it as a target in
the map frame (on ``obs["pose"]``) until it is within ``reach_m`` or no longer a frontier, and
steers on it with the follower's controller (:func:`agents.waypoint_follower.bailey_steering`:
steering-rate and steering limits) at a constant speed with the follower's acceleration ramp.
With no frontier in the window it heads for the nearest unvisited cell, and with none of those
it drives straight. Stuck (measured ``obs["speed"]`` below 0.3 m/s for ``stuck_s`` while the
command is above 1 m/s: pushing on a tree) it backs up for ``reverse_s`` at 1 m/s with the
steering mirrored, then picks a new target. A mapped landmark in the corridor ahead (``obs["landmarks"]``, vehicle
frame) within ``avoid_m`` turns the target bearing away from it: the only obstacles the agent
can know of are the mapped trees.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.agents.waypoint_follower import bailey_steering, check_positive

__all__ = ["FrontierExplorer", "StuckRecovery", "avoid_bearing", "ramp"]


def ramp(current: float, target: float, accel_mps2: float, dt: float) -> float:
    """The commanded speed moved toward ``target`` by at most ``accel_mps2 dt``."""
    step = accel_mps2 * dt
    return min(max(target, current - step), current + step)


def avoid_bearing(bearing: float, obs, avoid_m: float, half_width_m: float = 1.6) -> float:
    """``bearing`` turned away from the nearest mapped landmark in the corridor ahead (x in
    (0, avoid_m), |y| < half_width_m, vehicle frame): to pass it on the side it is not on."""
    lm = np.asarray(obs["landmarks"]).reshape(-1, 2)
    mask = np.asarray(obs["landmarks_mask"]) > 0.5
    best = None
    for (x, y), ok in zip(lm.tolist(), mask.tolist()):
        if ok and 0.0 < x < avoid_m and abs(y) < half_width_m and (best is None or x < best[0]):
            best = (x, y)
    if best is None:
        return bearing
    x, y = best
    away = -1.0 if y >= 0 else 1.0              # a tree on the left: turn right
    return away * max(abs(bearing), math.radians(45.0) * (1.0 - x / avoid_m) + math.radians(20.0))


class StuckRecovery:
    """Back up when stuck: measured ``obs["speed"]`` below 0.3 m/s for ``stuck_s`` while the
    command is above 1 m/s, then ``reverse_s`` at -1 m/s with the steering mirrored."""

    def __init__(self, stuck_s: float = 1.0, reverse_s: float = 2.0):
        check_positive("StuckRecovery", stuck_s=stuck_s, reverse_s=reverse_s)
        self.stuck_s, self.reverse_s = float(stuck_s), float(reverse_s)
        self.reset()

    def reset(self) -> None:
        self._stuck_for = 0.0
        self._reverse_left = 0.0

    def __call__(self, obs, speed_cmd: float, steering: float, dt: float):
        """The backing-up action [speed, steering], or None when not recovering."""
        if self._reverse_left <= 0.0:
            moving = abs(float(obs["speed"][0])) >= 0.3 or speed_cmd <= 1.0
            self._stuck_for = 0.0 if moving else self._stuck_for + dt
            if self._stuck_for < self.stuck_s:
                return None
            self._stuck_for, self._reverse_left = 0.0, self.reverse_s
            self._steer = -steering
        self._reverse_left -= dt
        return np.array([-1.0, self._steer])


class FrontierExplorer:
    """Nearest-frontier exploration on ``obs["visited"]`` (module docstring).

    Parameters
    ----------
    grid_size, grid_cell_m : the env's window (``CarExploreEnv.grid_size``, ``grid_cell_m``).
    speed_mps : commanded speed (m/s).  accel_mps2 : its ramp (m/s^2).
    min_target_m, reach_m : frontier targets nearer than this are skipped; a target this near
        counts as reached (m).
    avoid_m : look-ahead of the tree avoidance (m).
    max_steer_rad, rate_rad_s : the steering limits of the follower.
    """

    def __init__(self, grid_size: int = 16, grid_cell_m: float = 4.0, *, speed_mps: float = 2.0,
                 accel_mps2: float = 1.0, min_target_m: float = 6.0, reach_m: float = 3.0,
                 avoid_m: float = 6.0, max_steer_rad: float = math.radians(30.0),
                 rate_rad_s: float = math.radians(20.0), stuck_s: float = 1.0, reverse_s: float = 2.0):
        check_positive("FrontierExplorer", grid_cell_m=grid_cell_m, speed_mps=speed_mps, accel_mps2=accel_mps2,
                       min_target_m=min_target_m, reach_m=reach_m, avoid_m=avoid_m,
                       max_steer_rad=max_steer_rad, rate_rad_s=rate_rad_s)
        if isinstance(grid_size, bool) or not isinstance(grid_size, (int, np.integer)) or grid_size < 2:
            raise ValueError(f"FrontierExplorer.grid_size must be an integer >= 2, got {grid_size!r}")
        self.G, self.cell = int(grid_size), float(grid_cell_m)
        self.speed_mps, self.accel_mps2 = float(speed_mps), float(accel_mps2)
        self.min_target_m, self.reach_m, self.avoid_m = float(min_target_m), float(reach_m), float(avoid_m)
        self.max_steer_rad, self.rate_rad_s = float(max_steer_rad), float(rate_rad_s)
        self.recovery = StuckRecovery(stuck_s, reverse_s)
        off = (np.arange(self.G) - 0.5 * (self.G - 1)) * self.cell
        self._u, self._v = np.meshgrid(off, off, indexing="ij")   # forward, left of cell [i, j]
        self.reset()

    def reset(self) -> None:
        self.target = None   # map-frame (x, y)
        self.steering = 0.0
        self.speed_cmd = 0.0
        self.recovery.reset()

    def frontier(self, visited: np.ndarray) -> np.ndarray:
        """Boolean (G, G): unvisited survey cells with a visited 4-neighbour."""
        g = visited.reshape(self.G, self.G)
        vis = g > 0.5
        nb = np.zeros_like(vis)
        nb[1:] |= vis[:-1]
        nb[:-1] |= vis[1:]
        nb[:, 1:] |= vis[:, :-1]
        nb[:, :-1] |= vis[:, 1:]
        return (np.abs(g) < 0.5) & nb

    def _pick(self, obs):
        g = np.asarray(obs["visited"]).reshape(self.G, self.G)
        d = np.hypot(self._u, self._v)
        for cand in (self.frontier(g), np.abs(g) < 0.5):
            cand = cand & (d >= self.min_target_m)
            if cand.any():
                i, j = np.unravel_index(np.argmin(np.where(cand, d, np.inf)), cand.shape)
                x, y, th = (float(v) for v in obs["pose"][:3])
                u, v = self._u[i, j], self._v[i, j]
                return (x + math.cos(th) * u - math.sin(th) * v, y + math.sin(th) * u + math.cos(th) * v)
        return None

    def _still_frontier(self, obs) -> bool:
        x, y, th = (float(v) for v in obs["pose"][:3])
        dx, dy = self.target[0] - x, self.target[1] - y
        if math.hypot(dx, dy) < self.reach_m:
            return False
        u = math.cos(th) * dx + math.sin(th) * dy
        v = -math.sin(th) * dx + math.cos(th) * dy
        i = int(round(u / self.cell + 0.5 * (self.G - 1)))
        j = int(round(v / self.cell + 0.5 * (self.G - 1)))
        if not (0 <= i < self.G and 0 <= j < self.G):
            return True   # out of the window: keep going
        return abs(float(np.asarray(obs["visited"]).reshape(self.G, self.G)[i, j])) < 0.5

    def act(self, obs, dt: float = 0.1) -> np.ndarray:
        """Action [speed, steering]."""
        back = self.recovery(obs, self.speed_cmd, self.steering, dt)
        if back is not None:
            self.target, self.speed_cmd, self.steering = None, 0.0, float(back[1])
            return back
        if self.target is None or not self._still_frontier(obs):
            self.target = self._pick(obs)
        x, y, th = (float(v) for v in obs["pose"][:3])
        bearing = 0.0 if self.target is None else math.atan2(self.target[1] - y, self.target[0] - x) - th
        bearing = math.atan2(math.sin(bearing), math.cos(bearing))
        bearing = avoid_bearing(bearing, obs, self.avoid_m)
        self.steering = bailey_steering(bearing, self.steering, self.rate_rad_s * dt, self.max_steer_rad)
        self.speed_cmd = ramp(self.speed_cmd, self.speed_mps, self.accel_mps2, dt)
        return np.array([self.speed_cmd, self.steering])

    def __call__(self, obs, dt: float = 0.1) -> np.ndarray:
        return self.act(obs, dt)
