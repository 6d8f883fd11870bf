"""An information-greedy explorer for ``LMKF/CarExplore-v0``: the heading with the best expected gain.

Every ``decision_s`` the agent simulates each candidate heading (the current heading plus each
of ``headings_rad``) over ``horizon_s`` with a *copy of the live estimator* (the model-predictive
scheme of the active-SLAM literature, e.g. Placed et al., T-RO 2023, sec. IV; Bourgault et al.,
IROS 2002): the car's bicycle model (Bailey's: x += v dt cos(G + theta), y += v dt sin(G +
theta), theta += v dt sin(G) / D) steered toward the heading by the follower's controller, the
estimator's ``predict`` with those controls, and at each observation epoch its ``update`` with
the *expected* detections (noise-free range and bearing, from the simulated pose, of the mapped
landmarks within the sensor's range and field of view). The expected gain of a candidate is::

    J = [H_now - H_end]  +  novelty_nats * (unvisited window cells within visit_radius_m of the path)

with H the task's entropy (:func:`envs.explore_task.posterior_entropy`, the env's prior and
floor), computed on the copy's predicted covariance. The first term is what the estimator's own
predicted covariance says about re-observing known trees; a tree not yet mapped has no
covariance to predict with, so the second term prices the unvisited area that may hold new ones
(a documented constant per cell, not learned). A candidate path within ``clearance_m`` of a
mapped landmark is discarded. Between decisions the agent steers toward the chosen heading with
the follower's controller; stuck, it backs up (:class:`agents.frontier_explorer.StuckRecovery`).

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

__all__ = ["InfoGreedyExplorer"]


class InfoGreedyExplorer:
    """Greedy expected information gain over a few headings (module docstring).

    Parameters
    ----------
    noise : the env's :class:`lmkf.NoiseConfig` (sensor range, field of view, epochs, dt).
    wheelbase_m : the car's D (m).  prior_sigma_m, floor_m : the env task's entropy parameters.
    grid_size, grid_cell_m, visit_radius_m : the env's visited window and radius.
    headings_rad : candidate heading offsets (rad).  horizon_s, decision_s : simulated horizon and
        re-planning period (s).  speed_mps : commanded speed.  novelty_nats : nats per unvisited cell.
    clearance_m : a simulated path this close to a mapped landmark is discarded (m).
    """

    def __init__(self, noise: NoiseConfig, *, wheelbase_m: float = 1.0, prior_sigma_m: float | None = None,
                 floor_m: float = 0.01, grid_size: int = 16, grid_cell_m: float = 4.0, visit_radius_m: float = 6.0,
                 headings_rad=tuple(math.radians(d) for d in (-90, -45, 0, 45, 90)), horizon_s: float = 4.0,
                 decision_s: float = 1.0, speed_mps: float = 2.0, accel_mps2: float = 1.0,
                 novelty_nats: float = 0.5, clearance_m: float = 2.0,
                 max_steer_rad: float = math.radians(30.0), rate_rad_s: float = math.radians(20.0)):
        if not isinstance(noise, NoiseConfig):
            raise ValueError(f"InfoGreedyExplorer.noise must be an lmkf.NoiseConfig, got {type(noise).__name__}")
        check_positive("InfoGreedyExplorer", wheelbase_m=wheelbase_m, floor_m=floor_m, grid_cell_m=grid_cell_m,
                       visit_radius_m=visit_radius_m, horizon_s=horizon_s, decision_s=decision_s,
                       speed_mps=speed_mps, accel_mps2=accel_mps2, clearance_m=clearance_m,
                       max_steer_rad=max_steer_rad, rate_rad_s=rate_rad_s)
        self.noise = noise
        self.D = float(wheelbase_m)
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
        self.novelty_nats, self.clearance_m = float(novelty_nats), float(clearance_m)
        self.max_steer_rad, self.rate_rad_s = float(max_steer_rad), float(rate_rad_s)
        off = (np.arange(self.G) - 0.5 * (self.G - 1)) * self.cell
        self._u, self._v = np.repeat(off, self.G), np.tile(off, self.G)
        self.recovery = StuckRecovery()
        self.reset()

    def reset(self) -> None:
        self.steering = 0.0
        self.speed_cmd = 0.0
        self.heading_target = None
        self._since = 0
        self.last_scores = None
        self.recovery.reset()

    def _entropy(self, est) -> float:
        return posterior_entropy(est.position_cov, est.landmark_covs, self.prior_sigma_m, self.floor_m)

    def score(self, obs, estimator, offset: float) -> float:
        """Expected gain J of the heading ``obs pose theta + offset`` (module docstring)."""
        est = copy.deepcopy(estimator)
        feeder = Feeder(est)
        h_now = self._entropy(est)
        x, y, th = (float(v) for v in obs["pose"][:3])
        goal = th + offset
        G = float(obs["steering"][0])
        v = max(self.speed_mps, 0.5)
        ids, means = np.asarray(est.landmark_ids), np.asarray(est.landmark_means).reshape(-1, 2)
        R, half_fov = self.noise.max_range_m, 0.5 * self.noise.fov_rad
        every = self.noise.steps_per_observation
        path = []
        for k in range(1, self.horizon_steps + 1):
            G = bailey_steering(math.atan2(math.sin(goal - th), math.cos(goal - th)), G,
                                self.rate_rad_s * self.dt, self.max_steer_rad)
            feeder.motion(v, G, th, self.dt)
            x += v * self.dt * math.cos(G + th)
            y += v * self.dt * math.sin(G + th)
            th += v * self.dt * math.sin(G) / self.D
            path.append((x, y))
            if means.shape[0]:
                d = means - (x, y)
                rng = np.hypot(d[:, 0], d[:, 1])
                if rng.min() < self.clearance_m:
                    return -math.inf
                if k % every == 0:
                    b = np.arctan2(d[:, 1], d[:, 0]) - th
                    b = np.arctan2(np.sin(b), np.cos(b))
                    seen = (rng <= R) & (np.abs(b) <= half_fov)
                    feeder.data(th, Detections(rng[seen], b[seen], ids[seen], heading_rad=th))
                else:
                    feeder.data(th)
            else:
                feeder.data(th)
        gain = h_now - self._entropy(est)
        return gain + self.novelty_nats * self._novel_cells(obs, np.array(path))

    def _novel_cells(self, obs, path) -> int:
        x, y, th = (float(v) for v in obs["pose"][:3])
        c, s = math.cos(th), math.sin(th)
        wx, wy = x + c * self._u - s * self._v, y + s * self._u + c * self._v
        free = np.abs(np.asarray(obs["visited"])) < 0.5
        if not free.any():
            return 0
        d2 = (wx[free, None] - path[None, :, 0]) ** 2 + (wy[free, None] - path[None, :, 1]) ** 2
        return int(np.sum(d2.min(axis=1) <= self.visit_radius_m ** 2))

    def act(self, obs, dt: float = 0.1, *, estimator=None) -> np.ndarray:
        """Action [speed, steering]; ``estimator``: the env's live estimator (not modified)."""
        if estimator is None:
            raise ValueError("InfoGreedyExplorer.act needs estimator= (the env's live estimator, "
                             "env.unwrapped.estimator)")
        back = self.recovery(obs, self.speed_cmd, self.steering, dt)
        if back is not None:
            self.heading_target, self.speed_cmd, self.steering = None, 0.0, float(back[1])
            return back
        th = float(obs["pose"][2])
        if self.heading_target is None or self._since >= self.decision_steps:
            scores = [self.score(obs, estimator, off) for off in self.headings]
            self.last_scores = scores
            best = int(np.argmax(scores))
            # all discarded (trees all around): turn toward the largest offset, away from them
            self.heading_target = th + self.headings[best if math.isfinite(scores[best]) else -1]
            self._since = 0
        self._since += 1
        err = math.atan2(math.sin(self.heading_target - th), math.cos(self.heading_target - th))
        self.steering = bailey_steering(err, self.steering, self.rate_rad_s * dt, self.max_steer_rad)
        self.speed_cmd = ramp(self.speed_cmd, self.speed_mps, self.accel_mps2, dt)
        return np.array([self.speed_cmd, self.steering])
