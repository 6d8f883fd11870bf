"""The navigation task as the policy experiments use it: a new random world at every reset.

:class:`PolicyNavEnv` wraps ``LMKF/CarSlamNav-v0`` (or ``LMKF/CarNav-v0`` observed through the
truth, ``estimator="truth"``, the upper bound) and gives a learning agent what it needs to drive
a forest it has never seen:

* a new world (route and trees) at every reset, drawn from ``models.random_scenario`` by the
  difficulty level, from two disjoint seed ranges (``world_split="train"`` / ``"test"``);
* an observation in one layout for every estimator and for the truth (:data:`OBS_KEYS`): the
  next route points and the goal in the *estimated* vehicle frame, the nearest mapped landmarks,
  the estimate's uncertainty and the measured speed and steering;
* actions in [-1, 1]^2 mapped to a forward speed in [0, v_max] and a steering angle in
  [-G_max, G_max] (no reversing: a forest route never needs it and it halves what PPO explores);
* a time limit of 1.5x the time to drive the route at v_max, plus 10 s.

The reward is the base env's, from the *true* state (see :class:`envs.car_nav.CarNavEnv`): the
true progress along the route (1 per metre, dense, so every step says whether the car went the
right way), +100 on reaching the goal (so that finishing beats dawdling near it), -100 on a
collision (a crash must cost more than the progress it could save). No other shaping.

World seeds: ``train`` worlds use seeds ``[0, TEST_WORLD_SEED0)``, ``test`` worlds
``[TEST_WORLD_SEED0, TEST_WORLD_SEED0 + 10**6)``. ``reset(seed=s)`` picks world
``base + s % 10**6`` of the split (the sensor noise is seeded with ``s`` as well); ``reset()``
without a seed draws the next world from ``self.np_random``.

This module is the policy experiments' own env factory until the base env offers random worlds
(``scenario="random"``) and these observation keys itself.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import models
from lmkf.noise import NoiseConfig
from models.scenarios import densify, distance_to_polyline, place_landmarks, rounded_route  # noqa: F401

TEST_WORLD_SEED0 = 10 ** 6
WORLD_SPLITS = ("train", "test")
N_WAYPOINTS = 10
WAYPOINT_SPACING_M = 2.0
K_LANDMARKS = 8
TRUTH = "truth"

#: difficulty -> (random_scenario kwargs, tree clearance range from the route (m), speed limit m/s,
#: sigma_theta = sigma_G (deg))
LEVELS = {
    0: dict(scenario=dict(kind="open", n_corners=4, size_m=60.0), clearance_m=(4.0, 4.0), v_max=3.0, sigma_deg=2.0),
    1: dict(scenario=dict(kind="loop", n_corners=6, size_m=110.0, landmarks_per_100m=16.0),
            clearance_m=(1.5, 2.5), v_max=3.0, sigma_deg=2.0),
    2: dict(scenario=dict(kind="loop", n_corners=6, size_m=110.0, landmarks_per_100m=16.0),
            clearance_m=(1.5, 2.5), v_max=3.0, sigma_deg=5.0),
}

OBS_KEYS = ("waypoints", "goal", "landmarks", "landmarks_mask", "position_cov", "heading_var", "speed", "steering")


def level_noise(difficulty: int) -> NoiseConfig:
    """The noise of a level: the paper's default with sigma_theta = sigma_G = the level's."""
    s = math.radians(LEVELS[difficulty]["sigma_deg"])
    return NoiseConfig(sigma_G_rad=s, sigma_theta_rad=s)


def world(difficulty: int, world_seed: int) -> models.Scenario:
    """The random world ``world_seed`` of a difficulty level (deterministic)."""
    lv = LEVELS[difficulty]
    sc = models.random_scenario(int(world_seed), **lv["scenario"])
    lo, hi = lv["clearance_m"]
    if lo == 4.0 and hi == 4.0:
        return sc
    # forest close to the route: re-place the trees with a clearance drawn per world
    rng = np.random.default_rng([int(world_seed), 1])
    clearance = float(rng.uniform(lo, hi))
    lm, rad = place_landmarks(sc.waypoints, len(sc.landmarks), rng, clearance_m=clearance, max_offset_m=10.0,
                              min_spacing_m=4.0)
    return models.Scenario(name=sc.name, waypoints=sc.waypoints, landmarks=lm, landmark_radii=rad,
                           start_pose=sc.start_pose, seed=sc.seed,
                           description=sc.description + f", trees {clearance:.1f} m from the route")


class PolicyNavEnv(gym.Env):
    """A new random world at every reset, observed in the policy layout (see the module docstring).

    Parameters
    ----------
    estimator : a name of ``lmkf.ESTIMATORS``, or ``"truth"`` (the observation computed from the
        true pose and the true trees: the upper bound).
    difficulty : 0, 1 or 2 (:data:`LEVELS`).
    world_split : ``"train"`` or ``"test"``.
    noise : overrides the level's noise.
    route_length_m : keep only the first metres of each world's route (short, easy tasks for tests).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, estimator: str = "lmkf", difficulty: int = 0, world_split: str = "train",
                 noise: NoiseConfig | None = None, render_mode: str | None = None,
                 route_length_m: float | None = None):
        import lmkf

        if estimator != TRUTH and estimator not in lmkf.ESTIMATORS:
            raise ValueError(f"estimator must be one of {', '.join(lmkf.ESTIMATORS)}, {TRUTH}; got {estimator!r}")
        if difficulty not in LEVELS:
            raise ValueError(f"difficulty must be one of {sorted(LEVELS)}, got {difficulty!r}")
        if world_split not in WORLD_SPLITS:
            raise ValueError(f"world_split must be one of {list(WORLD_SPLITS)}, got {world_split!r}")
        if route_length_m is not None and not (math.isfinite(route_length_m) and route_length_m > 0):
            raise ValueError(f"route_length_m must be a finite number > 0 or None, got {route_length_m!r}")
        self.route_length_m = route_length_m
        self.estimator_name = estimator
        self.difficulty = int(difficulty)
        self.world_split = world_split
        self.noise = noise if noise is not None else level_noise(self.difficulty)
        self.v_max = float(LEVELS[self.difficulty]["v_max"])
        self.render_mode = render_mode
        self.env = None
        self.inner_obs = None
        self.world_seed = None
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        k, inf = K_LANDMARKS, np.inf
        box = lambda n, lo=-inf, hi=inf: gym.spaces.Box(lo, hi, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = gym.spaces.Dict({
            "waypoints": box(2 * N_WAYPOINTS), "goal": box(2), "landmarks": box(2 * k),
            "landmarks_mask": box(k, 0.0, 1.0), "position_cov": box(4), "heading_var": box(1, 0.0, inf),
            "speed": box(1), "steering": box(1),
        })

    # -- world ---------------------------------------------------------------------------------
    def _world_seed(self, seed) -> int:
        base = 0 if self.world_split == "train" else TEST_WORLD_SEED0
        if seed is not None:
            return base + int(seed) % TEST_WORLD_SEED0
        return base + int(self.np_random.integers(TEST_WORLD_SEED0))

    def _build(self, sc):
        from envs.car_nav import CarNavEnv, CarSlamNavEnv

        L = float(np.sum(np.hypot(*np.diff(sc.waypoints, axis=0).T)))
        kw = dict(time_limit_s=1.5 * L / self.v_max + 10.0, max_speed_mps=self.v_max, render_mode=self.render_mode)
        if self.env is not None:
            self.env.close()
        if self.estimator_name == TRUTH:
            self.env = CarNavEnv(sc, self.noise, **kw)
        else:
            self.env = CarSlamNavEnv(self.estimator_name, sc, self.noise, k_landmarks=K_LANDMARKS,
                                     timing_info=False, **kw)
        from envs.route import Route, RouteTracker

        self.route = Route(sc.waypoints)
        self._tracker = RouteTracker(self.route)
        self._trees = np.asarray(sc.landmarks, dtype=float).reshape(-1, 2)
        self.scenario = sc

    @property
    def dt(self) -> float:
        return self.env.dt

    # -- gym API -------------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.world_seed = self._world_seed(seed)
        sc = world(self.difficulty, self.world_seed)
        if self.route_length_m is not None:
            from envs.car_nav import shortened_scenario

            sc = shortened_scenario(sc, self.route_length_m)
        self._build(sc)
        noise_seed = int(seed) if seed is not None else int(self.np_random.integers(2 ** 31))
        obs, info = self.env.reset(seed=noise_seed)
        self.inner_obs = obs
        self._tracker.reset(self._pose(obs, info)[:2])
        return self._observe(obs, info), self._info(info)

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        g_max = float(self.env.action_space.high[1])
        obs, reward, term, trunc, info = self.env.step(np.array([0.5 * (a[0] + 1.0) * self.v_max, a[1] * g_max]))
        self.inner_obs = obs  # the base env's observation (the follower drives on its pose)
        return self._observe(obs, info), reward, term, trunc, self._info(info)

    def _info(self, info):
        info = dict(info)
        info["world_seed"] = self.world_seed
        return info

    def render(self):
        return self.env.render()

    def close(self):
        if self.env is not None:
            self.env.close()
            self.env = None

    # -- observation ---------------------------------------------------------------------------
    def _pose(self, obs, info):
        if self.estimator_name == TRUTH:
            return np.asarray(info["true_pose"], dtype=float)[:3]
        return np.asarray(obs["pose"], dtype=float)

    def _observe(self, obs, info):
        pose = self._pose(obs, info)
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s], [s, c]])
        s0, _ = self._tracker.update((x, y))
        ahead = [self.route.point_at(s0 + WAYPOINT_SPACING_M * (i + 1)) for i in range(N_WAYPOINTS)]
        wps = ((np.asarray(ahead) - pose[:2]) @ R).ravel()
        goal = (self.route.goal - pose[:2]) @ R
        k = K_LANDMARKS
        if self.estimator_name == TRUTH:
            d = self._trees - pose[:2]
            near = np.argsort(np.einsum("ij,ij->i", d, d), kind="stable")[:k]
            lm = np.zeros(2 * k)
            mask = np.zeros(k)
            lm[:2 * len(near)] = (d[near] @ R).ravel()
            mask[:len(near)] = 1.0
            pcov, hvar = np.zeros(4), np.zeros(1)
        else:
            lm, mask = obs["landmarks"].copy(), obs["landmarks_mask"].copy()
            pcov, hvar = obs["position_cov"].copy(), obs["heading_var"].copy()
        return {"waypoints": wps, "goal": goal, "landmarks": lm, "landmarks_mask": mask, "position_cov": pcov,
                "heading_var": hvar, "speed": np.asarray(obs["speed"], dtype=np.float64).copy(),
                "steering": np.asarray(obs["steering"], dtype=np.float64).copy()}
