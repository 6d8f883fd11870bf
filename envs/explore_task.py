"""The exploration task: reward from what the estimator learns, a time budget, metrics from the truth.

dm_control's Task for active SLAM (``LMKF/CarExplore-v0``, :mod:`envs.explore`). There is no
route: the car has a time budget to map a forest. The reward is computed from the estimator's
*own* covariance (what it believes it has learned); the episode metrics use the truth.

Entropy of the posterior (nats). For a 2-D Gaussian with covariance C,
h(C) = log(2 pi e) + 0.5 log det C. The posterior over the position and the map is scored as::

    H = h(P_xy + eps^2 I) + sum_{mapped i} [ h(P_i + eps^2 I) - h_0 ],     h_0 = h(sigma_0^2 I)

* P_xy: the (x, y) marginal of the pose covariance (every estimator has it; LMKF has no heading
  state, so the heading is left out for all, as the project's NEES is);
* P_i: the 2x2 marginal of mapped landmark i;
* h_0: the documented prior entropy of a landmark not yet mapped, sigma_0 = R / 2 with R the
  landmark sensor's range: before its first detection a tree is known only to be somewhere in
  the sensor's reach, and a point uniform in a disc of radius R has variance R^2 / 4 per axis.
  Every not-yet-mapped landmark contributes h_0; the constant N h_0 of a map of N trees is
  dropped, so mapping a landmark changes H by h(P_i) - h_0 (negative: information gained);
* eps (``floor_m``, 1 cm): the start pose is known exactly (zero covariance, log det = -inf);
  the floor keeps H finite and makes the first metres of drift cost a bounded amount.

This is the entropy of the *block-diagonal* Gaussian with the same marginals: by Fischer's
inequality it is an upper bound of the joint entropy 0.5 log det of the full pose-and-map
covariance. It is used because it is defined for every estimator (the particle filter and a
plug-in expose only marginals) and costs O(n) a step; what it misses is information held in the
correlations (a loop closure shows up through the marginals it shrinks, not through the
decorrelation itself). It is the entropy-decrease criterion of Placed and Castellanos (2020)
on the marginals, not D-optimality (which would normalise by the state size: here the map grows,
and the per-landmark prior makes growing it worth a fixed amount).

Reward of step k -> k + 1 (terms reported in ``info``)::

    r = w_i (H_k - H_k+1)                   reward_info: information gained (nats)
      - collision_penalty   every step the chassis touches a tree (reward_collision)
      - time_cost dt                         optional (reward_time, off by default)

Truncated at the time budget, on an unstable simulation or a failed estimator; terminated on
a collision only with ``terminate_on_collision``.
"""

from __future__ import annotations

import math

import numpy as np

from lmkf_gym.lmkf.metrics import ate, landmark_errors
from lmkf_gym.envs.slam_observer import position_nees
from lmkf_gym.envs.task import checked_number

__all__ = ["ExplorationTask", "LOG_2PIE", "VisitedGrid", "entropy_2d", "exploration_metrics",
           "mapped_within", "posterior_entropy", "METRIC_KEYS"]

LOG_2PIE = math.log(2.0 * math.pi * math.e)
#: radius within which a tree counts as mapped (m)
MAPPED_RADIUS_M = 0.5
#: the episode metrics (info at the episode's last step, ``lmkf-gym evaluate``'s JSON)
METRIC_KEYS = ("trees_total", "trees_mapped", "trees_mapped_fraction", "map_rmse_m", "ate_m",
               "area_covered_m2", "collisions", "final_nees")


def entropy_2d(covs, floor_var: float = 0.0) -> np.ndarray:
    """h(C + floor I) = log(2 pi e) + 0.5 log det(C + floor I) of 2x2 covariances (..., 2, 2)."""
    c = np.asarray(covs, dtype=float)
    a, b, cc, d = c[..., 0, 0] + floor_var, c[..., 0, 1], c[..., 1, 0], c[..., 1, 1] + floor_var
    det = a * d - b * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        return LOG_2PIE + 0.5 * np.log(det)


def posterior_entropy(position_cov, landmark_covs, prior_sigma_m: float, floor_m: float) -> float:
    """H of the module docstring: position marginal + mapped landmarks relative to the prior."""
    f = floor_m * floor_m
    h0 = LOG_2PIE + 2.0 * math.log(prior_sigma_m)        # 0.5 log det(sigma_0^2 I)
    h = float(entropy_2d(np.asarray(position_cov, dtype=float).reshape(2, 2), f))
    lc = np.asarray(landmark_covs, dtype=float).reshape(-1, 2, 2)
    if lc.shape[0]:
        h += float(np.sum(entropy_2d(lc, f) - h0))
    return h


def mapped_within(ids, means, true_landmarks, *, by_id: bool, radius_m: float = MAPPED_RADIUS_M) -> int:
    """How many true trees have an estimate within ``radius_m``: by id (known association), or
    one-to-one greedy nearest matching inside the radius (:func:`lmkf.metrics.landmark_errors`)."""
    truth = np.asarray(true_landmarks, dtype=float).reshape(-1, 2)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    if by_id:
        ok = (ids >= 0) & (ids < truth.shape[0])
        d = np.hypot(*(means[ok] - truth[ids[ok]]).T) if ok.any() else np.zeros(0)
        return int(np.unique(ids[ok][d <= radius_m]).size)
    return int(landmark_errors(ids, means, truth, by_id=False, gate_m=radius_m).matched)


def exploration_metrics(*, true_landmarks, map_ids, map_means, by_id, est_xy, true_xy,
                        area_m2, collisions, final_error, final_cov) -> dict:
    """The episode metrics (:data:`METRIC_KEYS`) from the truth.

    ``map_rmse_m``: RMSE of the mapped trees (by id, or each true tree to its nearest estimate
    within 5 m; NaN when none is mapped); ``ate_m``: RMSE of the estimated against the true
    trajectory in the map frame (no alignment: the estimator starts at the true pose);
    ``final_nees``: position NEES of the last estimate (:func:`envs.slam_observer.position_nees`).
    """
    truth = np.asarray(true_landmarks, dtype=float).reshape(-1, 2)
    n = truth.shape[0]
    mapped = mapped_within(map_ids, map_means, truth, by_id=by_id)
    lm = landmark_errors(map_ids, map_means, truth, by_id=by_id)
    return {"trees_total": int(n), "trees_mapped": mapped,
            "trees_mapped_fraction": float(mapped / n) if n else 0.0,
            "map_rmse_m": float(lm.rmse_m), "ate_m": float(ate(est_xy, true_xy).rmse),
            "area_covered_m2": float(area_m2), "collisions": int(collisions),
            "final_nees": float(position_nees(final_error[0], final_error[1], final_cov))}


class VisitedGrid:
    """Cells of side ``cell_m`` over the square [x0, x0 + size) x [y0, y0 + size) marked visited
    when their centre comes within ``radius_m`` of a position."""

    def __init__(self, origin_xy, size_m: float, cell_m: float, radius_m: float):
        self.x0, self.y0 = float(origin_xy[0]), float(origin_xy[1])
        self.cell_m, self.radius_m = float(cell_m), float(radius_m)
        self.n = int(math.ceil(size_m / cell_m))
        self.cells = np.zeros((self.n, self.n), dtype=bool)  # [ix, iy]
        r = int(math.ceil(radius_m / cell_m)) + 1
        off = np.arange(-r, r + 1)
        self._off = off

    def mark(self, x: float, y: float) -> None:
        c = self.cell_m
        ix, iy = int(math.floor((x - self.x0) / c)), int(math.floor((y - self.y0) / c))
        gx, gy = ix + self._off, iy + self._off
        gx, gy = gx[(gx >= 0) & (gx < self.n)], gy[(gy >= 0) & (gy < self.n)]
        if not (gx.size and gy.size):
            return
        cx = self.x0 + (gx + 0.5) * c - x
        cy = self.y0 + (gy + 0.5) * c - y
        near = cx[:, None] ** 2 + cy[None, :] ** 2 <= self.radius_m ** 2
        self.cells[np.ix_(gx, gy)] |= near

    def visited_at(self, xs, ys) -> np.ndarray:
        """Visited flags of the cells holding the points (False outside the grid)."""
        ix = np.floor((np.asarray(xs) - self.x0) / self.cell_m).astype(np.int64)
        iy = np.floor((np.asarray(ys) - self.y0) / self.cell_m).astype(np.int64)
        ok = (ix >= 0) & (ix < self.n) & (iy >= 0) & (iy < self.n)
        out = np.zeros(ix.shape, dtype=bool)
        out[ok] = self.cells[ix[ok], iy[ok]]
        return out

    @property
    def area_m2(self) -> float:
        return float(self.cells.sum()) * self.cell_m ** 2


def _number(name, value, positive=False):
    return checked_number("CarExploreEnv", name, value, positive,
                          types=(int, float, np.floating, np.integer))


class ExplorationTask:
    """Reward, termination and truncation of exploring (module docstring).

    Parameters
    ----------
    dt : control period (s).  time_limit_s : the time budget (s).
    prior_sigma_m : sigma_0 of the prior entropy of an unmapped landmark (m).
    info_weight, collision_penalty, time_cost, floor_m, terminate_on_collision : as above.
    """

    def __init__(self, dt: float, *, time_limit_s: float, prior_sigma_m: float, info_weight: float = 1.0,
                 collision_penalty: float = 10.0, time_cost: float = 0.0, floor_m: float = 0.01,
                 terminate_on_collision: bool = False):
        self.dt = float(dt)
        self.time_limit_s = _number("time_limit_s", time_limit_s, positive=True)
        self.prior_sigma_m = _number("prior_sigma_m", prior_sigma_m, positive=True)
        self.info_weight = _number("info_weight", info_weight)
        self.collision_penalty = _number("collision_penalty", collision_penalty)
        self.time_cost = _number("time_cost", time_cost)
        self.floor_m = _number("floor_m", floor_m, positive=True)
        self.terminate_on_collision = bool(terminate_on_collision)
        self.max_steps = int(math.ceil(self.time_limit_s / self.dt - 1e-9))
        self.steps = 0
        self.entropy = 0.0
        self.collisions = 0
        self._touching = False

    def entropy_of(self, position_cov, landmark_covs) -> float:
        return posterior_entropy(position_cov, landmark_covs, self.prior_sigma_m, self.floor_m)

    def reset(self, entropy: float, collision: bool, info: dict) -> dict:
        self.steps = 0
        self.entropy = float(entropy)
        self.collisions = int(bool(collision))
        self._touching = bool(collision)
        return self._info(info, (0.0, 0.0, 0.0), False)

    def step(self, entropy, collision: bool, unstable: bool, failed: bool, info: dict):
        """(reward, terminated, truncated, info). ``entropy``: H after the step (None when the
        estimator failed: no information term)."""
        self.steps += 1
        collision = bool(collision)
        if collision and not self._touching:
            self.collisions += 1
        self._touching = collision
        r_info = 0.0
        if entropy is not None and not failed:
            r_info = self.info_weight * (self.entropy - float(entropy))
            self.entropy = float(entropy)
        r_col = -self.collision_penalty if collision else 0.0
        r_time = -self.time_cost * self.dt
        terminated = collision and self.terminate_on_collision
        time_limit = self.steps >= self.max_steps
        truncated = bool(unstable or failed or time_limit) and not terminated
        info = self._info(info, (r_info, r_col, r_time), time_limit)
        return float(r_info + r_col + r_time), bool(terminated), truncated, info

    def _info(self, info, terms, time_limit):
        info.update(reward_info=float(terms[0]), reward_collision=float(terms[1]), reward_time=float(terms[2]),
                    entropy=float(self.entropy), time_s=self.steps * self.dt, time_limit=bool(time_limit),
                    collisions=int(self.collisions))
        return info
