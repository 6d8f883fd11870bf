"""An information-greedy explorer for ``LMKF/CarExplore-v0``: the heading with the best expected gain.

Every ``decision_s`` the agent simulates each candidate heading (the current heading plus each
of ``headings_rad``) over ``horizon_s`` with a *copy of the live estimator* (the model-predictive
scheme of the active-SLAM literature, e.g. Placed et al., T-RO 2023, sec. IV; Bourgault et al.,
IROS 2002): the car's bicycle model (Bailey's: x += v dt cos(G + theta), y += v dt sin(G +
theta), theta += v dt sin(G) / D) steered toward the heading by the follower's controller, its
speed ramped from the current command, the estimator's ``predict`` with those controls, and at
each observation epoch its ``update`` with the *expected* detections (noise-free range and
bearing, from the simulated pose, of the mapped landmarks within the sensor's range and field
of view). The expected gain of a candidate is::

    J = [H_now - H_end]  +  novelty_nats * (unvisited window cells within visit_radius_m of the path)

with H the task's entropy (:func:`envs.explore_task.posterior_entropy`, the env's prior and
floor), computed on the copy's predicted covariance. The first term is what the estimator's own
predicted covariance says about re-observing known trees; a tree not yet mapped has no
covariance to predict with, so the second term prices the unvisited area that may hold new ones
(a documented constant per cell, not learned).

Safety. Every tree the estimator has mapped (the whole map, not only the observed nearest k) is
an obstacle: a disc at its estimated centre of radius::

    r_i = obstacle_radius_m + margin_m + n_sigma * sqrt(lambda_max(P_i + P_xy))

(the largest trunk of the worlds, a margin, and the estimated uncertainty of the tree relative
to the car). The clearance of a simulated pose is the distance from r_i's disc to the chassis
box (``footprint_m``: :meth:`models.car.CarParams.chassis_footprint`, around the reference
point), and a candidate's *infringement* is sum_k max(0, -clearance_k) dt over its horizon. A
candidate with zero infringement is safe; the agent takes the safe heading of largest J. With
no safe heading it considers backing up (``reverse_mps`` with the steering held full left,
straight or full right, speed ramped at ``brake_mps2``) and takes a safe one, else the candidate
(forward or reverse) of least infringement: it never drives blind into a tree it knows of. A
tree it has not detected (behind the car, outside the sensor's field of view) cannot be avoided;
stuck on one, it backs up (:class:`agents.frontier_explorer.StuckRecovery`). Between decisions
the agent steers toward the chosen heading (or holds the chosen reverse steering) with the
follower's steering-rate limit.

The agent needs the live estimator: ``act(obs, dt, estimator=env.unwrapped.estimator)``.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from lmkf_gym.agents.frontier_explorer import StuckRecovery, ramp
from lmkf_gym.agents.waypoint_follower import bailey_steering, check_positive
from lmkf_gym.envs.explore_task import posterior_entropy
from lmkf_gym.lmkf.estimator import Detections
from lmkf_gym.lmkf.feeding import Feeder
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.models.car import CarParams
from lmkf_gym.models.random_worlds import TREE_RADIUS_RANGE_M

__all__ = ["InfoGreedyExplorer", "footprint_clearance"]


def footprint_clearance(poses, centres, radii, footprint_m) -> np.ndarray:
    """Clearance (m) of each pose's chassis box to the nearest disc: (K,) from poses (K, 3) of
    the reference point, disc centres (M, 2) and radii (M,); negative: overlapping.

    The box spans [-back, front] x [-half_width, half_width] in the vehicle frame of the pose
    (``footprint_m`` = (back, front, half_width)); the distance of a point (u, w) in that frame
    to the box is hypot(max(-back - u, 0, u - front), max(|w| - half_width, 0)).
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if centres.shape[0] == 0:
        return np.full(poses.shape[0], np.inf)
    back, front, hw = footprint_m
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    dx, dy = centres[None, :, 0] - poses[:, 0:1], centres[None, :, 1] - poses[:, 1:2]
    u, w = c * dx + s * dy, -s * dx + c * dy
    du = np.maximum(np.maximum(-back - u, u - front), 0.0)
    dw = np.maximum(np.abs(w) - hw, 0.0)
    return np.min(np.hypot(du, dw) - np.asarray(radii, dtype=float)[None, :], axis=1)


class InfoGreedyExplorer:
    """Greedy expected information gain over a few headings, on safe paths (module docstring).

    Parameters
    ----------
    noise : the env's :class:`lmkf.NoiseConfig` (sensor range, field of view, epochs, dt).
    wheelbase_m : the car's D (m).  prior_sigma_m, floor_m : the env task's entropy parameters.
    grid_size, grid_cell_m, visit_radius_m : the env's visited window and radius.
    headings_rad : candidate heading offsets (rad).  horizon_s, decision_s : simulated horizon and
        re-planning period (s).  speed_mps : commanded speed.  novelty_nats : nats per unvisited cell.
    footprint_m : (back, front, half_width) of the chassis from the reference point (m); default
        that of :class:`models.car.CarParams` with this wheelbase.
    obstacle_radius_m : trunk radius assumed for a mapped tree (m; default the worlds' largest,
        :data:`models.random_worlds.TREE_RADIUS_RANGE_M`).  margin_m : extra clearance (m).
    n_sigma : standard deviations of the tree's position relative to the car added to its radius.
    reverse_mps, brake_mps2 : speed and deceleration of the backing-up candidates.
    """

    def __init__(self, noise: NoiseConfig, *, wheelbase_m: float = 1.0, prior_sigma_m: float | None = None,
                 floor_m: float = 0.01, grid_size: int = 16, grid_cell_m: float = 4.0, visit_radius_m: float = 6.0,
                 headings_rad=tuple(math.radians(d) for d in (-90, -45, 0, 45, 90)), horizon_s: float = 4.0,
                 decision_s: float = 1.0, speed_mps: float = 2.0, accel_mps2: float = 1.0,
                 novelty_nats: float = 0.5, footprint_m=None, obstacle_radius_m: float = TREE_RADIUS_RANGE_M[1],
                 margin_m: float = 0.3, n_sigma: float = 2.0, reverse_mps: float = 1.0, brake_mps2: float = 2.5,
                 max_steer_rad: float = math.radians(30.0), rate_rad_s: float = math.radians(20.0)):
        if not isinstance(noise, NoiseConfig):
            raise ValueError(f"InfoGreedyExplorer.noise must be an lmkf.NoiseConfig, got {type(noise).__name__}")
        check_positive("InfoGreedyExplorer", wheelbase_m=wheelbase_m, floor_m=floor_m, grid_cell_m=grid_cell_m,
                       visit_radius_m=visit_radius_m, horizon_s=horizon_s, decision_s=decision_s,
                       speed_mps=speed_mps, accel_mps2=accel_mps2, obstacle_radius_m=obstacle_radius_m,
                       reverse_mps=reverse_mps, brake_mps2=brake_mps2, max_steer_rad=max_steer_rad,
                       rate_rad_s=rate_rad_s)
        for name, value in (("margin_m", margin_m), ("n_sigma", n_sigma)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
                raise ValueError(f"InfoGreedyExplorer.{name} must be a finite number >= 0, got {value!r}")
        self.noise = noise
        self.D = float(wheelbase_m)
        self.footprint_m = (CarParams(wheelbase_m=self.D).chassis_footprint() if footprint_m is None
                            else tuple(float(v) for v in footprint_m))
        if len(self.footprint_m) != 3 or not all(math.isfinite(v) and v >= 0 for v in self.footprint_m):
            raise ValueError(f"InfoGreedyExplorer.footprint_m must be 3 finite numbers >= 0 "
                             f"(back, front, half_width), got {footprint_m!r}")
        self.prior_sigma_m = 0.5 * noise.max_range_m if prior_sigma_m is None else float(prior_sigma_m)
        self.floor_m = float(floor_m)
        self.G, self.cell, self.visit_radius_m = int(grid_size), float(grid_cell_m), float(visit_radius_m)
        self.headings = tuple(float(h) for h in headings_rad)
        if not self.headings:
            raise ValueError("InfoGreedyExplorer.headings_rad must hold at least one heading")
        self.dt = float(noise.control_period_s)
        self.horizon_steps = max(1, int(round(horizon_s / self.dt)))
        self.decision_steps = max(1, int(round(decision_s / self.dt)))
        self.speed_mps, self.accel_mps2 = float(speed_mps), float(accel_mps2)
        self.novelty_nats = float(novelty_nats)
        self.obstacle_radius_m, self.margin_m, self.n_sigma = float(obstacle_radius_m), float(margin_m), float(n_sigma)
        self.reverse_mps, self.brake_mps2 = float(reverse_mps), float(brake_mps2)
        self.max_steer_rad, self.rate_rad_s = float(max_steer_rad), float(rate_rad_s)
        off = (np.arange(self.G) - 0.5 * (self.G - 1)) * self.cell
        self._u, self._v = np.repeat(off, self.G), np.tile(off, self.G)
        self.recovery = StuckRecovery()
        self.reset()

    def reset(self) -> None:
        self.steering = 0.0
        self.speed_cmd = 0.0
        self.plan = None          # ("heading", map-frame heading) or ("reverse", steering)
        self._since = 0
        self.last_scores = None
        self.last_infringement = None
        self.recovery.reset()

    def _entropy(self, est) -> float:
        return posterior_entropy(est.position_cov, est.landmark_covs, self.prior_sigma_m, self.floor_m)

    def obstacles(self, estimator):
        """Centres (M, 2) and radii (M,) of the mapped trees as obstacles (module docstring)."""
        means = np.asarray(estimator.landmark_means, dtype=float).reshape(-1, 2)
        covs = np.asarray(estimator.landmark_covs, dtype=float).reshape(-1, 2, 2)
        rel = covs + np.asarray(estimator.position_cov, dtype=float).reshape(1, 2, 2)
        lam = np.linalg.eigvalsh(0.5 * (rel + rel.transpose(0, 2, 1)))[:, -1] if means.shape[0] else np.zeros(0)
        return means, self.obstacle_radius_m + self.margin_m + self.n_sigma * np.sqrt(np.maximum(lam, 0.0))

    def rollout(self, obs, mode: str, value: float) -> np.ndarray:
        """Simulated (x, y, theta, v, G) of the horizon's steps for a candidate: ``mode``
        "heading" (steer toward the map-frame heading ``value`` at ``speed_mps``) or "reverse"
        (steering toward ``value`` at -``reverse_mps``)."""
        x, y, th = (float(v) for v in obs["pose"][:3])
        G = float(obs["steering"][0])
        v = self.speed_cmd
        step_G = self.rate_rad_s * self.dt
        out = np.empty((self.horizon_steps, 5))
        for k in range(self.horizon_steps):
            if mode == "heading":
                G = bailey_steering(math.atan2(math.sin(value - th), math.cos(value - th)), G, step_G,
                                    self.max_steer_rad)
                v = ramp(v, self.speed_mps, self.brake_mps2 if v < 0 else self.accel_mps2, self.dt)
            else:
                G = min(max(value, G - step_G), G + step_G)
                v = ramp(v, -self.reverse_mps, self.brake_mps2, self.dt)
            x += v * self.dt * math.cos(G + th)
            y += v * self.dt * math.sin(G + th)
            th += v * self.dt * math.sin(G) / self.D
            out[k] = (x, y, th, v, G)
        return out

    def infringement(self, path, centres, radii) -> float:
        """sum_k max(0, -clearance_k) dt over a rollout (m s); 0: safe."""
        c = footprint_clearance(path[:, :3], centres, radii, self.footprint_m)
        return float(np.sum(np.maximum(-c, 0.0)) * self.dt)

    def gain(self, obs, estimator, path) -> float:
        """Expected gain J of a rollout (module docstring), on a copy of ``estimator``."""
        est = copy.deepcopy(estimator)
        feeder = Feeder(est)
        h_now = self._entropy(est)
        ids, means = np.asarray(est.landmark_ids), np.asarray(est.landmark_means).reshape(-1, 2)
        R, half_fov = self.noise.max_range_m, 0.5 * self.noise.fov_rad
        every = self.noise.steps_per_observation
        th = float(obs["pose"][2])
        for k, (x, y, th_next, v, G) in enumerate(path.tolist(), start=1):
            feeder.motion(v, G, th, self.dt)
            th = th_next
            if means.shape[0] and k % every == 0:
                d = means - (x, y)
                rng = np.hypot(d[:, 0], d[:, 1])
                b = np.arctan2(d[:, 1], d[:, 0]) - th
                b = np.arctan2(np.sin(b), np.cos(b))
                seen = (rng <= R) & (np.abs(b) <= half_fov)
                feeder.data(th, Detections(rng[seen], b[seen], ids[seen], heading_rad=th))
            else:
                feeder.data(th)
        return h_now - self._entropy(est) + self.novelty_nats * self._novel_cells(obs, path[:, :2])

    def _novel_cells(self, obs, path) -> int:
        x, y, th = (float(v) for v in obs["pose"][:3])
        c, s = math.cos(th), math.sin(th)
        wx, wy = x + c * self._u - s * self._v, y + s * self._u + c * self._v
        free = np.abs(np.asarray(obs["visited"])) < 0.5
        if not free.any():
            return 0
        d2 = (wx[free, None] - path[None, :, 0]) ** 2 + (wy[free, None] - path[None, :, 1]) ** 2
        return int(np.sum(d2.min(axis=1) <= self.visit_radius_m ** 2))

    def decide(self, obs, estimator):
        """The plan of the next ``decision_s`` (module docstring): ("heading", theta) or
        ("reverse", G)."""
        centres, radii = self.obstacles(estimator)
        th = float(obs["pose"][2])
        cands = [("heading", th + off) for off in self.headings]
        cands += [("reverse", g) for g in (self.max_steer_rad, 0.0, -self.max_steer_rad)]
        paths = [self.rollout(obs, m, val) for m, val in cands]
        bad = [self.infringement(p, centres, radii) for p in paths]
        n = len(self.headings)
        scores = [self.gain(obs, estimator, paths[i]) if bad[i] == 0.0 else -math.inf for i in range(n)]
        self.last_scores, self.last_infringement = scores, bad
        if any(math.isfinite(s) for s in scores):
            return cands[int(np.argmax(scores))]
        return cands[int(np.argmin(bad))]     # ties: the first, a forward heading before backing up

    def act(self, obs, dt: float = 0.1, *, estimator=None) -> np.ndarray:
        """Action [speed, steering]; ``estimator``: the env's live estimator (not modified)."""
        if estimator is None:
            raise ValueError("InfoGreedyExplorer.act needs estimator= (the env's live estimator, "
                             "env.unwrapped.estimator)")
        back = self.recovery(obs, self.speed_cmd, self.steering, dt)
        if back is not None:
            self.plan, self.speed_cmd, self.steering = None, 0.0, float(back[1])
            return back
        if self.plan is None or self._since >= self.decision_steps:
            self.plan = self.decide(obs, estimator)
            self._since = 0
        self._since += 1
        step_G = self.rate_rad_s * dt
        mode, value = self.plan
        if mode == "heading":
            th = float(obs["pose"][2])
            err = math.atan2(math.sin(value - th), math.cos(value - th))
            self.steering = bailey_steering(err, self.steering, step_G, self.max_steer_rad)
            self.speed_cmd = ramp(self.speed_cmd, self.speed_mps,
                                  self.brake_mps2 if self.speed_cmd < 0 else self.accel_mps2, dt)
        else:
            self.steering = min(max(value, self.steering - step_G), self.steering + step_G)
            self.speed_cmd = ramp(self.speed_cmd, -self.reverse_mps, self.brake_mps2, dt)
        return np.array([self.speed_cmd, self.steering])
