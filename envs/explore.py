"""``LMKF/CarExplore-v0``: active SLAM, map a forest in a time budget on a live estimate.

Composed the dm_control way: ``LMKF/CarSensors-v0`` (physics and raw sensors; this env is its
subclass) + the exploration task (:class:`envs.explore_task.ExplorationTask`: reward from the
estimator's own covariance, time budget, metrics from the truth) + the SLAM observer
(:class:`envs.slam_observer.SlamObserver`, the one feeding loop) with a coarse grid of the
visited area in the estimated frame.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from lmkf_gym.envs import render as _render
from lmkf_gym.envs.car_sensors import CarSensorsEnv
from lmkf_gym.envs.explore_task import ExplorationTask, VisitedGrid, exploration_metrics, METRIC_KEYS
from lmkf_gym.envs.route import Route, RouteGuide
from lmkf_gym.envs.slam_observer import SlamObserver, overlay_height_m
from lmkf_gym.envs.vector import BatchedEnv, make_batched
from lmkf_gym.lmkf.noise import NoiseConfig

__all__ = ["CarExploreEnv", "METRIC_KEYS", "batched"]

#: the SLAM observer's route keys, which exploration (no route) leaves out
_ROUTE_KEYS = tuple(RouteGuide.spaces())
MAPPED_RGBA = (0.1, 0.85, 0.2, 1.0)
UNMAPPED_RGBA = (0.35, 0.35, 0.35, 1.0)
VISITED_RGBA = (1.0, 0.9, 0.2, 0.25)
SURVEY_RGBA = (1.0, 1.0, 1.0, 1.0)


class CarExploreEnv(CarSensorsEnv):
    """Map as many trees of a forest as well as possible within a time budget, on a SLAM estimate.

    ## Description

    The car starts at the world's start pose in a forest (``scenario="random"``: a procedural
    world of ``difficulty`` 0, 1 or 2 and ``world_split`` train/validation/test, as
    ``LMKF/CarNav-v0``; the world's route is not used and not observed). A SLAM estimator
    (``estimator``: a name of ``lmkf.ESTIMATORS`` or a plug-in object) runs on the noisy
    sensors; the agent sees only its estimate, and is rewarded for what the estimator learns.

    The *survey area* is the axis-aligned box around the world's trees grown by
    ``survey_margin_m`` (given to the agent, like a survey's boundary; in the map frame, which
    is the start pose's world frame: the estimator starts at the true start pose).

    ## Action Space

    ``Box([-v_max, -G_max], [v_max, G_max])``: [speed m/s, steering rad], as CarSensors
    (v_max the level's speed on random worlds). For learning wrap it in ``RescaleAction``.

    ## Observation Space

    The SLAM observer's estimate keys (``pose``, ``position_cov``, ``heading_var``,
    ``landmarks``, ``landmarks_cov``, ``landmarks_mask``, ``speed``, ``steering``; the k nearest
    *mapped* landmarks and their covariances in the estimated vehicle frame) and:

    ==========  =======  ====================================================================
    key         shape    meaning
    ==========  =======  ====================================================================
    visited     (G*G,)   a G x G window (``grid_size``, cells of ``grid_cell_m``) centred on the
                         estimated position, in the estimated vehicle frame, row-major with
                         row i at x = (i - (G-1)/2) c forward and column j at y = (j - (G-1)/2) c
                         to the left: 1 where the map cell (``map_cell_m``) holding the window
                         cell's centre was within ``visit_radius_m`` of an *estimated* position
                         of the episode, 0 where not yet, -1 outside the survey area
    time_left   (1,)     fraction of the time budget left, 1 -> 0
    ==========  =======  ====================================================================

    ## Rewards

    :mod:`envs.explore_task`: ``reward_info`` = decrease of the (marginal) entropy of the
    pose-and-map posterior with the prior entropy of an unmapped landmark at sigma_0 =
    ``prior_sigma_m`` (default: half the landmark sensor's range); ``reward_collision`` =
    ``-collision_penalty`` per step touching a tree; ``reward_time`` = ``-time_cost dt``.

    ## Starting State

    The world's start pose at rest; the estimator starts there with zero covariance.

    ## Episode End

    Truncated at ``time_limit_s``, on an unstable simulation or a failed estimator;
    terminated on touching a tree only with ``terminate_on_collision=True``.

    ## Info

    CarSensors' and the SLAM observer's keys, ``reward_info``, ``reward_collision``,
    ``reward_time``, ``entropy`` (H, nats), ``time_s``, ``time_limit``, ``collisions`` (contact
    onsets so far), ``area_covered_m2`` (true, so far); at the episode's last step also the
    metrics from the truth :data:`envs.explore_task.METRIC_KEYS`: ``trees_total``,
    ``trees_mapped`` (trees with an estimate within 0.5 m), ``trees_mapped_fraction``,
    ``map_rmse_m``, ``ate_m``, ``area_covered_m2`` (within ``visit_radius_m`` of the true path,
    on the ``map_cell_m`` grid), ``collisions``, ``final_nees``.

    ## Arguments

    =====================  ==============  =========  =========================================
    name                   type            default    meaning
    =====================  ==============  =========  =========================================
    estimator              str, Estimator  "lmkf"     a name of ``lmkf.ESTIMATORS`` or an object
    scenario               str, Scenario   "random"   ``"random"`` or a stored scenario
    difficulty             int, None       0          random worlds' level
    world_split            str, None       "train"    ``envs.worlds.WORLD_SPLITS``
    world_kwargs           dict, None      None       overrides of the level's world
    time_limit_s           float           120.0      the time budget (s)
    k_landmarks            int             8          nearest mapped landmarks observed
    grid_size              int             16         G of the visited window
    grid_cell_m            float           4.0        its cell (m)
    map_cell_m             float           2.0        cell of the visited map (m)
    visit_radius_m         float           6.0        a cell is visited within this (m)
    survey_margin_m        float           10.0       survey area = trees' box + this (m)
    info_weight            float           1.0        reward per nat gained
    collision_penalty      float           10.0       per step touching a tree
    time_cost              float           0.0        per second
    prior_sigma_m          float, None     None       sigma_0 (None: max_range_m / 2)
    entropy_floor_m        float           0.01       eps of the entropy (m)
    terminate_on_collision bool            False      end the episode on touching a tree
    estimator_config       dict, None      None       fields of the estimator's config
    **sensor_kwargs                                   ``LMKF/CarSensors-v0``'s arguments
    =====================  ==============  =========  =========================================

    ## Version History

    * v0: initial version.
    """

    def __init__(self, estimator="lmkf", scenario="random", noise: NoiseConfig | None = None, *,
                 time_limit_s: float = 120.0, k_landmarks: int = 8, grid_size: int = 16,
                 grid_cell_m: float = 4.0, map_cell_m: float = 2.0, visit_radius_m: float = 6.0,
                 survey_margin_m: float = 10.0, info_weight: float = 1.0, collision_penalty: float = 10.0,
                 time_cost: float = 0.0, prior_sigma_m: float | None = None, entropy_floor_m: float = 0.01,
                 terminate_on_collision: bool = False, estimator_config: dict | None = None,
                 timing_info: bool = False, max_position_var_m2: float = 1e6, **sensor_kwargs):
        super().__init__(scenario, noise, **sensor_kwargs)
        if isinstance(grid_size, bool) or not isinstance(grid_size, (int, np.integer)) or not 1 <= grid_size <= 64:
            raise ValueError(f"CarExploreEnv.grid_size must be an integer in [1, 64], got {grid_size!r}")
        for name, value in (("grid_cell_m", grid_cell_m), ("map_cell_m", map_cell_m),
                            ("visit_radius_m", visit_radius_m)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"CarExploreEnv.{name} must be a finite number > 0, got {value!r}")
        if isinstance(survey_margin_m, bool) or not isinstance(survey_margin_m, (int, float)) or not (
                math.isfinite(survey_margin_m) and survey_margin_m >= 0):
            raise ValueError(f"CarExploreEnv.survey_margin_m must be a finite number >= 0, got {survey_margin_m!r}")
        self.grid_size, self.grid_cell_m = int(grid_size), float(grid_cell_m)
        self.map_cell_m, self.visit_radius_m = float(map_cell_m), float(visit_radius_m)
        self.survey_margin_m = float(survey_margin_m)
        self.task = ExplorationTask(
            self.dt, time_limit_s=time_limit_s,
            prior_sigma_m=0.5 * self.noise.max_range_m if prior_sigma_m is None else prior_sigma_m,
            info_weight=info_weight, collision_penalty=collision_penalty, time_cost=time_cost,
            floor_m=entropy_floor_m, terminate_on_collision=terminate_on_collision)
        self.slam = SlamObserver(estimator, k_landmarks=k_landmarks, timing_info=timing_info,
                                 max_position_var_m2=max_position_var_m2, **(estimator_config or {}))
        self.slam.check(self._setup())  # bad config keywords: ValueError now
        G = self.grid_size
        off = (np.arange(G) - 0.5 * (G - 1)) * self.grid_cell_m
        self._win_u = np.repeat(off, G)   # forward, row i
        self._win_v = np.tile(off, G)     # left, column j
        obs = {k: v for k, v in self.slam.spaces.items() if k not in _ROUTE_KEYS}
        obs["visited"] = spaces.Box(-1.0, 1.0, (G * G,), np.float64)
        obs["time_left"] = spaces.Box(0.0, 1.0, (1,), np.float64)
        self.observation_space = spaces.Dict(obs)
        self.render_callbacks.append(self.slam.draw)
        self.render_callbacks.append(self._draw)
        self.est_grid = self.true_grid = None
        self.survey = None

    estimator = property(lambda self: self.slam.estimator, doc="the live estimator")
    time_limit_s = property(lambda self: self.task.time_limit_s)
    max_steps = property(lambda self: self.task.max_steps)

    def _setup(self):
        p = self.physics.reference_pose()
        return self.episode_setup(route=Route(np.array([[float(p[0]), float(p[1])]])))

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        raw, info = super().reset(seed=seed, options=options)
        setup = self._setup()
        obs, info = self.slam.reset(setup, raw, info)
        trees = np.asarray(setup.landmarks, dtype=float).reshape(-1, 2)
        pts = np.vstack([trees, np.asarray(setup.start_pose[:2])[None]])
        m = self.survey_margin_m
        lo, hi = pts.min(axis=0) - m, pts.max(axis=0) + m
        self.survey = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        r = self.visit_radius_m
        size = float(max(hi - lo)) + 2 * r
        self.est_grid = VisitedGrid(lo - r, size, self.map_cell_m, r)
        self.true_grid = VisitedGrid(lo - r, size, self.map_cell_m, r)
        self._true_landmarks = trees
        self._est_xy, self._true_xy = [], []
        self._track(obs, info)
        info = self.task.reset(self._entropy(obs), info["collision"], info)
        info["area_covered_m2"] = self.true_grid.area_m2
        return self._explore_obs(obs), info

    def step_end(self, physics_ok: bool):
        raw, _, _, unstable, info = super().step_end(physics_ok)
        obs, info = self.slam.step(raw, info)
        failed = self.slam.failed
        self._track(obs, info)
        reward, terminated, truncated, info = self.task.step(None if failed else self._entropy(obs),
                                                             info["collision"], unstable, failed, info)
        info["area_covered_m2"] = self.true_grid.area_m2
        if terminated or truncated:
            info.update(self.episode_metrics())
        return self._explore_obs(obs), reward, terminated, truncated, info

    # -- pieces ------------------------------------------------------------------------------
    def _entropy(self, obs) -> float:
        return self.task.entropy_of(obs["position_cov"], self.slam.map_estimate[2])

    def _track(self, obs, info) -> None:
        self._position_cov = obs["position_cov"]
        x, y, _ = self.slam.observed_pose
        tp = info["true_pose"]
        self.est_grid.mark(x, y)
        self.true_grid.mark(float(tp[0]), float(tp[1]))
        self._est_xy.append((x, y))
        self._true_xy.append((float(tp[0]), float(tp[1])))

    def _explore_obs(self, obs):
        out = {k: v for k, v in obs.items() if k not in _ROUTE_KEYS}
        x, y, th = self.slam.observed_pose
        c, s = math.cos(th), math.sin(th)
        wx = x + c * self._win_u - s * self._win_v
        wy = y + s * self._win_u + c * self._win_v
        x0, y0, x1, y1 = self.survey
        inside = (wx >= x0) & (wx <= x1) & (wy >= y0) & (wy <= y1)
        out["visited"] = np.where(inside, self.est_grid.visited_at(wx, wy).astype(np.float64), -1.0)
        out["time_left"] = np.array([max(0.0, 1.0 - self.task.steps / self.task.max_steps)])
        return out

    def episode_metrics(self) -> dict:
        """The metrics of the episode so far from the truth (:data:`METRIC_KEYS`)."""
        ids, means, _ = self.slam.map_estimate
        est = np.array(self._est_xy)
        tru = np.array(self._true_xy)
        cov = self._position_cov
        return exploration_metrics(true_landmarks=self._true_landmarks, map_ids=ids, map_means=means,
                                   by_id=self.slam.by_id, est_xy=est, true_xy=tru,
                                   area_m2=self.true_grid.area_m2, collisions=self.task.collisions,
                                   final_error=tuple(est[-1] - tru[-1]), final_cov=cov)

    def _draw(self, scene, env=None) -> None:
        """The survey box (white), the visited cells of the estimate (translucent yellow), the true
        trees with an estimate within 0.5 m (green) and the others (grey)."""
        if self.est_grid is None:
            return
        z = overlay_height_m() - 0.2
        g = self.est_grid
        half = 0.5 * g.cell_m
        for ix, iy in zip(*np.nonzero(g.cells)):
            _render.add_box(scene, (g.x0 + (ix + 0.5) * g.cell_m, g.y0 + (iy + 0.5) * g.cell_m), 0.0,
                            half, half, VISITED_RGBA, z, half_height=0.01)
        x0, y0, x1, y1 = self.survey
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
        for a, b in zip(corners, corners[1:]):
            _render.add_segment(scene, a, b, width=0.3, rgba=SURVEY_RGBA, z=z)
        _, means, _ = self.slam.map_estimate
        for t in self._true_landmarks:
            near = means.shape[0] and float(np.min(np.hypot(*(means - t).T))) <= 0.5
            _render.add_disc(scene, t, 1.5, MAPPED_RGBA if near else UNMAPPED_RGBA, z=z + 0.05)
        if env is not None:
            env.legend.update({"tree mapped (0.5 m)": MAPPED_RGBA, "tree not mapped": UNMAPPED_RGBA,
                               "visited (estimate)": VISITED_RGBA[:3] + (1.0,)})


def batched(num_envs: int = 1, **kwargs) -> BatchedEnv:
    """N CarExploreEnvs in one process (:class:`envs.vector.BatchedEnv`): the vector entry point of
    ``gym.make_vec("LMKF/CarExplore-v0", num_envs=N, vectorization_mode="vector_entry_point")``."""
    return make_batched(CarExploreEnv, num_envs, **kwargs)
