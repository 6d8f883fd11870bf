"""The navigation task: drive the scenario's route to its goal without hitting a tree.

Two envs, one task:

* ``LMKF/CarNav-v0`` (:class:`CarNavEnv`): observes the raw noisy sensors (the CarSensors
  observation);
* ``LMKF/CarSlamNav-v0`` (:class:`CarSlamNavEnv`): observes a SLAM estimate
  (:class:`envs.SlamObservation` over CarNav), so the agent drives on what the filter believes.

The reward is always computed from the *true* state: the estimate may lie, the score does not.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import models
from lmkf.noise import NoiseConfig

from envs.route import Route, RouteTracker
from envs.slam_wrapper import SlamObservation

SENSORS_ID = "LMKF/CarSensors-v0"


def _make_sensors(**kwargs) -> gym.Env:
    """The raw CarSensors env itself (no gym.make wrappers)."""
    from envs.car_sensors import CarSensorsEnv

    return CarSensorsEnv(**kwargs)


def shortened_scenario(scenario, route_length_m=None, max_waypoints=None):
    """The scenario (a name or :class:`models.Scenario`) with its route cut short.

    ``route_length_m`` keeps the first metres of the route (last point interpolated);
    ``max_waypoints`` keeps the first waypoints. The landmarks stay (the world is the same).
    """
    sc = models.load_scenario(scenario)
    if route_length_m is None and max_waypoints is None:
        return sc
    route = Route(sc.waypoints)
    if max_waypoints is not None:
        if int(max_waypoints) < 2:
            raise ValueError(f"max_waypoints must be >= 2, got {max_waypoints!r}")
        route = Route(route.waypoints[: int(max_waypoints)])
    if route_length_m is not None:
        route = route.truncated(float(route_length_m))
    return models.Scenario(name=f"{sc.name}[{route.length:.0f}m]", waypoints=route.waypoints,
                           landmarks=sc.landmarks, landmark_radii=sc.landmark_radii,
                           start_pose=sc.start_pose, description=sc.description, seed=sc.seed)


class CarNavEnv(gym.Env):
    """Drive a MuJoCo car along a scenario's route, observing its raw noisy sensors.

    Description
    -----------
    A car-like robot (front-axle reference point, Ackermann steering, rear drive; see
    ``LMKF/CarSensors-v0``) starts at the scenario's start pose. The task is to follow the
    route (the scenario's waypoints) to its last point, the goal, without touching a tree.

    Action Space
    ------------
    The CarSensors action, ``Box([-v_max, -G_max], [v_max, G_max])`` of ``[speed m/s, steering
    rad]`` (commanded speed of the front-axle point and bicycle steering angle G; v_max = 5 m/s
    and G_max = 30 deg by default; the steering rate is limited by the car, out-of-range actions
    are clipped, NaN raises ValueError). For learning, wrap it in
    ``gymnasium.wrappers.RescaleAction(env, -1, 1)``.

    Observation Space
    -----------------
    The CarSensors observation: a flat ``Dict`` of ``Box`` es with the measured speed, steering,
    compass heading, the fixed-size detection arrays (range, bearing, id) with their mask and the
    observation-epoch flag. ``LMKF/CarSlamNav-v0`` observes a SLAM estimate instead.

    Rewards
    -------
    ``progress_weight * (s_{k+1} - s_k)``: the progress along the route of the *true* reference
    point (arc length of its projection, :class:`envs.route.RouteTracker`; negative when moving
    back), plus ``goal_bonus`` on reaching the goal, minus ``collision_penalty`` on hitting a tree.

    Starting State
    --------------
    The scenario's start pose, at rest (deterministic; the seed draws the sensor noise).

    Episode End
    -----------
    Terminated when the goal is reached (true progress >= route length - ``goal_radius_m`` and
    the true position within ``goal_radius_m`` of the last waypoint) or on a collision with a tree
    (``info["collision"]``). Truncated after ``time_limit_s`` of simulated time, or when the
    simulation becomes unstable (``info["sim_unstable"]``); ``gym.make(...,
    max_episode_steps=N)`` adds a step limit.

    Arguments
    ---------
    ===================  ==============  ===========  ==========================================
    name                 type            default      meaning
    ===================  ==============  ===========  ==========================================
    scenario             str, Scenario   closed_loop  a stored scenario name, a .json path or a
                                                      :class:`models.Scenario`
    noise                NoiseConfig     paper's      sensor noise (``lmkf.NoiseConfig``)
    route_length_m       float, None     None         keep only the first metres of the route
    max_waypoints        int, None       None         keep only the first waypoints
    goal_radius_m        float           2.0          goal tolerance (m)
    goal_bonus           float           100.0        reward on reaching the goal
    collision_penalty    float           100.0        subtracted on hitting a tree
    progress_weight      float           1.0          reward per metre of route progress
    time_limit_s         float, None     None         simulated-time limit; None: 2 L / (1 m/s)
                                                      + 60 s for a route of length L
    render_mode          str, None       None         ``"rgb_array"`` for top-down frames
    **sensor_kwargs                                   passed to ``LMKF/CarSensors-v0``
    ===================  ==============  ===========  ==========================================

    Version History
    ---------------
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario="closed_loop", noise: NoiseConfig | None = None, *,
                 route_length_m: float | None = None, max_waypoints: int | None = None,
                 goal_radius_m: float = 2.0, goal_bonus: float = 100.0,
                 collision_penalty: float = 100.0, progress_weight: float = 1.0,
                 time_limit_s: float | None = None, render_mode: str | None = None, **sensor_kwargs):
        for name, value in (("goal_radius_m", goal_radius_m), ("goal_bonus", goal_bonus),
                            ("collision_penalty", collision_penalty), ("progress_weight", progress_weight)):
            if not (math.isfinite(value) and value >= 0) or (name == "goal_radius_m" and value <= 0):
                raise ValueError(f"CarNavEnv.{name} must be a finite number "
                                 f"{'> 0' if name == 'goal_radius_m' else '>= 0'}, got {value!r}")
        sc = shortened_scenario(scenario, route_length_m, max_waypoints)
        self.sim = _make_sensors(scenario=sc, noise=noise if noise is not None else NoiseConfig(),
                                 render_mode=render_mode, **sensor_kwargs)
        self.render_mode = render_mode
        self.route = Route(sc.waypoints)
        self.goal_radius_m = float(goal_radius_m)
        self.goal_bonus = float(goal_bonus)
        self.collision_penalty = float(collision_penalty)
        self.progress_weight = float(progress_weight)
        if time_limit_s is None:
            time_limit_s = 2.0 * self.route.length / 1.0 + 60.0
        if not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(f"CarNavEnv.time_limit_s must be a finite number > 0, got {time_limit_s!r}")
        self.time_limit_s = float(time_limit_s)
        self.max_steps = int(math.ceil(self.time_limit_s / self.dt - 1e-9))
        self.action_space = self.sim.action_space
        self.observation_space = self.sim.observation_space
        self.tracker = RouteTracker(self.route)
        self._goal = tuple(float(v) for v in self.route.goal)
        self._goal_progress = self.route.length - self.goal_radius_m
        self._steps = 0

    # the attributes SlamObservation and the experiments read
    @property
    def scenario(self):
        return self.sim.unwrapped.scenario

    @property
    def noise(self) -> NoiseConfig:
        return self.sim.unwrapped.noise

    @property
    def dt(self) -> float:
        return float(self.sim.unwrapped.dt)

    @property
    def wheelbase_m(self) -> float:
        return float(self.sim.unwrapped.wheelbase_m)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        raw, info = self.sim.reset(seed=seed, options=options)
        self.tracker.reset(np.asarray(info["true_pose"])[:2])
        self._steps = 0
        return raw, self._info(info, goal=False)

    def step(self, action):
        raw, _, terminated, truncated, info = self.sim.step(action)
        self._steps += 1
        before = self.tracker.progress_m
        x, y = float(info["true_pose"][0]), float(info["true_pose"][1])
        progress, _ = self.tracker.update((x, y))
        reward = self.progress_weight * (progress - before)
        goal = bool(progress >= self._goal_progress
                    and math.hypot(x - self._goal[0], y - self._goal[1]) <= self.goal_radius_m)
        collision = bool(info.get("collision", False))
        if goal:
            reward += self.goal_bonus
        if collision:
            reward -= self.collision_penalty
        terminated = bool(terminated or goal or collision)
        truncated = bool(truncated or info.get("sim_unstable", False) or self._steps >= self.max_steps)
        return raw, float(reward), terminated, truncated and not terminated, self._info(info, goal)

    def _info(self, info, goal):
        info = dict(info)
        info.update(progress_m=float(self.tracker.progress_m), cross_track_m=float(self.tracker.cross_track_m),
                    route_length_m=self.route.length, goal_reached=bool(goal),
                    collision=bool(info.get("collision", False)), time_s=self._steps * self.dt)
        return info

    def render(self):
        return self.sim.render()

    def set_overlay(self, **markers) -> None:
        """Markers drawn on every frame (``LMKF/CarSensors-v0``'s overlay hook)."""
        self.sim.set_overlay(**markers)

    def add_render_callback(self, fn) -> None:
        """``fn(scene, env)`` before each frame (``LMKF/CarSensors-v0``'s render hook)."""
        self.sim.add_render_callback(fn)

    def close(self):
        self.sim.close()
        super().close()


class CarSlamNavEnv(gym.Env):
    """Drive the route on a SLAM estimate: ``LMKF/CarNav-v0`` observed through
    :class:`envs.SlamObservation`.

    Description
    -----------
    The navigation task of :class:`CarNavEnv` (same car, route, reward and episode end, all
    from the true state), but the agent observes only what a SLAM estimator (LMKF or a
    baseline, run live on the noisy sensors) believes: its pose estimate and covariance, the
    current waypoint and the nearest mapped landmarks in the estimated vehicle frame. A worse
    estimator makes a car that drifts off its route, hits trees or misses its goal.

    Action Space
    ------------
    As ``LMKF/CarNav-v0``: ``[speed m/s, steering rad]``.

    Observation Space
    -----------------
    :class:`envs.SlamObservation`'s flat ``Dict`` of 1-D ``Box`` es (float64): ``pose`` (3,),
    ``position_cov`` (4,) (the 2x2 (x, y) covariance, row-major), ``heading_var`` (1,),
    ``waypoint`` (2,) [range, bearing] in the estimated vehicle frame, ``route_done`` (1,),
    ``landmarks`` (2k,) (k nearest, vehicle frame, row-major (k, 2)), ``landmarks_cov`` (4k,)
    (row-major (k, 2, 2)), ``landmarks_mask`` (k,), ``speed`` (1,), ``steering`` (1,).

    Rewards
    -------
    As ``LMKF/CarNav-v0`` (true route progress + goal bonus - collision penalty).

    Starting State
    --------------
    The scenario's start pose at rest; the estimator starts there with zero covariance (the map
    frame is the start pose, as in the paper).

    Episode End
    -----------
    As ``LMKF/CarNav-v0``, and truncated when the estimator raises or diverges
    (``info["estimator_failed"]`` with the reason in ``info["estimator_failure"]``).

    Arguments
    ---------
    ===================  ==============  ===========  ==========================================
    name                 type            default      meaning
    ===================  ==============  ===========  ==========================================
    estimator            str, Estimator  "lmkf"       a name of ``lmkf.ESTIMATORS`` or an object
    k_landmarks          int             8            nearest landmarks observed
    at_waypoint_m        float           1.0          waypoint switching distance on the estimate
    at_goal_m            float, None     None         the same for the last waypoint (None: as
                                                      ``at_waypoint_m``)
    estimator_config     dict, None      None         fields of the estimator's config class
    timing_info          bool            True         ``info["estimator_ms"]`` = wall time of the
                                                      step's estimator calls (False: 0.0, for
                                                      infos that must repeat exactly per seed)
    (others)                                          as ``LMKF/CarNav-v0``: scenario, noise,
                                                      route_length_m, max_waypoints, goal and
                                                      reward weights, time_limit_s, render_mode
    ===================  ==============  ===========  ==========================================

    Version History
    ---------------
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, estimator="lmkf", scenario="closed_loop", noise: NoiseConfig | None = None, *,
                 k_landmarks: int = 8, at_waypoint_m: float = 1.0, at_goal_m: float | None = None,
                 estimator_config: dict | None = None,
                 timing_info: bool = True, render_mode: str | None = None, **nav_kwargs):
        self.nav = CarNavEnv(scenario, noise, render_mode=render_mode, **nav_kwargs)
        self.slam = SlamObservation(self.nav, estimator, k_landmarks=k_landmarks,
                                    at_waypoint_m=at_waypoint_m, at_goal_m=at_goal_m,
                                    timing_info=timing_info,
                                    **(estimator_config or {}))
        self.render_mode = render_mode
        self.action_space = self.nav.action_space
        self.observation_space = self.slam.observation_space

    scenario = property(lambda self: self.nav.scenario)
    noise = property(lambda self: self.nav.noise)
    dt = property(lambda self: self.nav.dt)
    wheelbase_m = property(lambda self: self.nav.wheelbase_m)
    route = property(lambda self: self.nav.route)
    estimator = property(lambda self: self.slam.estimator, doc="the live estimator")
    estimator_name = property(lambda self: self.slam.estimator_name)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.slam.reset(seed=seed, options=options)

    def step(self, action):
        return self.slam.step(action)

    def render(self):
        return self.slam.render()

    def close(self):
        self.slam.close()
        super().close()
