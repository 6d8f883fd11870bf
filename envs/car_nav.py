"""``LMKF/CarNav-v0`` and ``LMKF/CarSlamNav-v0``: drive a route to its goal among trees.

Composed the dm_control way: ``LMKF/CarSensors-v0`` (the car's physics, :class:`envs.physics.
CarPhysics`, and its raw sensors; :class:`CarNavEnv` is its subclass) + the navigation task
(:class:`envs.task.NavigationTask`: route, reward terms, termination, truncation, time limit) +
an observer (:mod:`envs.observers`). :class:`CarNavEnv` observes the raw sensors and the route
in the *true* vehicle frame (:class:`envs.observers.TruthObserver`); :class:`CarSlamNavEnv`
composes the SLAM observer instead (:class:`envs.slam_observer.SlamObserver`) and observes only
the estimate and the route in the *estimated* vehicle frame: a learned policy or the waypoint
follower then drives on what the filter believes. The batched env drives the same task and
observer classes.

The reward is always computed from the *true* state: the estimate may lie, the score does not.
"""

from __future__ import annotations

import dataclasses

from gymnasium import spaces

import lmkf_gym.models as models
from lmkf_gym.lmkf.noise import NoiseConfig

from lmkf_gym.envs.car_sensors import CarSensorsEnv
from lmkf_gym.envs.render import draw_navigation
from lmkf_gym.envs.observers import Observer, TruthObserver
from lmkf_gym.envs.route import Route
from lmkf_gym.envs.slam_observer import SlamObserver
from lmkf_gym.envs.task import RANDOM_WORLD_PACE, STORED_ROUTE_PACE, NavigationTask

#: the route keys of both navigation envs (:class:`envs.route.RouteGuide`)
ROUTE_KEYS = ("waypoint", "waypoints", "goal", "route_done")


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


class CarNavEnv(CarSensorsEnv):
    """Drive a MuJoCo car along a route to its goal, observing its raw noisy sensors.

    ## Description

    ``LMKF/CarSensors-v0`` (this class is its subclass: the car, the world, the sensors and the
    noise are the same, and every CarSensors argument applies) with a task: starting at the
    scenario's start pose, follow the route (the scenario's waypoints) to its last point, the
    goal, without touching a tree. With ``scenario="random"`` every reset draws a new world (a
    route and its forest) of the given ``difficulty`` from the seed (:mod:`envs.worlds`,
    :func:`models.random_worlds.random_world`).

    ## Action Space

    The CarSensors action, ``Box([-v_max, -G_max], [v_max, G_max])`` of ``[speed m/s, steering
    rad]`` (commanded speed of the front-axle point and bicycle steering angle G; G_max = 30 deg;
    v_max = ``max_speed_mps``: 5 m/s on the stored scenarios, the level's speed on random
    worlds; the steering rate is limited by the car, out-of-range actions are clipped, NaN
    raises ValueError). For learning, wrap it in ``gymnasium.wrappers.RescaleAction(env, -1, 1)``.

    ## Observation Space

    The CarSensors keys (``speed``, ``steering``, ``heading``, ``det_range``, ``det_bearing``,
    ``det_id``, ``det_mask``, ``epoch``, ``scan`` with ``lidar=True``) plus the route in the
    **true** vehicle frame (x forward, y left, m; :class:`envs.route.RouteGuide`):

    ==========  =======  ===========================================================
    key         shape    meaning
    ==========  =======  ===========================================================
    waypoint    (2,)     current waypoint [range m, bearing rad] (Bailey's switching
                         at ``at_waypoint_m``): what the waypoint follower steers on
    waypoints   (10, 2)  route points 2, 4, ..., 20 m of arc length ahead of the
                         position's projection on the route (clipped to the goal)
    goal        (2,)     the goal (last route point)
    route_done  (1,)     1 once the position reached the last waypoint
    ==========  =======  ===========================================================

    ``LMKF/CarSlamNav-v0`` observes a SLAM estimate instead, with these keys on the estimate.

    ## Rewards

    Every term is computed from the true state and reported in ``info``:

    * ``reward_progress`` = ``progress_weight * (s_{k+1} - s_k)``, the progress along the route
      of the true reference point (arc length of its projection, :class:`envs.route.RouteTracker`;
      negative when moving back). Dense: it tells the agent at every step whether it moves the
      right way, and sums to the route length for a complete drive, whatever the speed.
    * ``reward_goal`` = ``goal_bonus`` on reaching the goal: the task is to arrive, not only to
      move along (without it, stopping 1 m short loses almost nothing).
    * ``reward_collision`` = ``-collision_penalty`` on hitting a tree (the episode ends): larger
      than the progress of a whole level-0 route, so crashing early never pays.

    * ``reward_cross_track`` = ``-cross_track_weight * min(|e|, cross_track_cap_m) * dt``, with
      ``e`` the true cross-track error (m) of :class:`envs.route.RouteTracker`: optional shaping,
      off by default (weight 0). A policy that cuts corners on open routes hits trees on forest
      routes with trees 1.5-2.5 m from the centre line (level 1); this term prices the cut per
      second. The cap keeps it bounded: without it a car lost 30 m from the route pays more per
      second than a crash costs once, and ending the episode on a tree becomes the best move.

    No other shaping (no speed or heading term): an agent that drives faster collects the same
    progress sooner, and the time limit is what makes slowness cost.

    ## Starting State

    The scenario's start pose, at rest (deterministic for a stored scenario; the seed draws the
    sensor noise, and for ``scenario="random"`` first the world).

    ## Episode End

    Terminated when the goal is reached (true progress >= route length - ``goal_radius_m`` and
    the true position within ``goal_radius_m`` of the goal) or on a collision with a tree
    (``info["collision"]``). Truncated after ``time_limit_s`` of simulated time
    (``info["time_limit"]``) or when the simulation becomes unstable (``info["sim_unstable"]``).

    ## Info

    The CarSensors info, plus ``progress_m``, ``cross_track_m`` (true), ``route_length_m``,
    ``goal_reached``, ``time_s``, ``time_limit``, ``reward_progress``, ``reward_goal``,
    ``reward_collision``, ``reward_cross_track``, ``waypoint_index``. Every entry has a fixed shape (vector envs stack
    them).

    ## Arguments

    ===================  ==============  ===========  ==========================================
    name                 type            default      meaning
    ===================  ==============  ===========  ==========================================
    scenario             str, Scenario   closed_loop  a stored scenario name, a .json path, a
                                                      :class:`models.Scenario` or ``"random"``
    noise                NoiseConfig     see below    sensor noise (``lmkf.NoiseConfig``); the
                                                      paper's Table 1, or the level's on random
    difficulty           int, None       0            random worlds: the level (0, 1, 2; the
                                                      table of :func:`models.random_world`)
    world_split          str, None       "train"      random worlds: "train", "test" or "validation"
                                                      (:data:`envs.worlds.WORLD_SPLITS`)
    world_kwargs         dict, None      None         random worlds: ``route_length_m``,
                                                      ``n_corners``, ``tree_density``,
                                                      ``near_fraction``, ``kind``
    route_length_m       float, None     None         stored scenarios: keep only the first metres
    max_waypoints        int, None       None         stored scenarios: keep the first waypoints
    goal_radius_m        float           2.0          goal tolerance (m)
    goal_bonus           float           100.0        reward on reaching the goal
    collision_penalty    float           100.0        subtracted on hitting a tree
    progress_weight      float           1.0          reward per metre of route progress
    cross_track_weight   float           0.0          shaping: reward -w min(|e|, cap) per second
                                                      of true cross-track error e (m)
    cross_track_cap_m    float           2.0          the cap of that term (m)
    time_limit_s         float, None     None         simulated-time limit; None: 2 L / (1 m/s)
                                                      + 60 s for a stored route of length L,
                                                      1.5 L / v_max + 20 s for a random world
                                                      (:func:`envs.task.route_time_limit_s`)
    at_waypoint_m        float           1.0          Bailey's waypoint switching distance
    at_goal_m            float, None     None         the same for the last waypoint
    observer             Observer, None  None         what is observed (None: the truth,
                                                      :class:`envs.observers.TruthObserver`)
    **sensor_kwargs                                   ``LMKF/CarSensors-v0``'s arguments
    ===================  ==============  ===========  ==========================================

    ## Version History

    * v0: initial version.
    """

    def __init__(self, scenario="closed_loop", noise: NoiseConfig | None = None, *,
                 route_length_m: float | None = None, max_waypoints: int | None = None,
                 goal_radius_m: float = 2.0, goal_bonus: float = 100.0,
                 collision_penalty: float = 100.0, progress_weight: float = 1.0,
                 cross_track_weight: float = 0.0, cross_track_cap_m: float = 2.0,
                 time_limit_s: float | None = None, at_waypoint_m: float = 1.0,
                 at_goal_m: float | None = None, observer: Observer | None = None, **sensor_kwargs):
        random_worlds = isinstance(scenario, str) and scenario == "random"
        if random_worlds:
            if route_length_m is not None or max_waypoints is not None:
                raise ValueError("route_length_m and max_waypoints are for stored scenarios; with "
                                 "scenario='random' use world_kwargs={'route_length_m': ...}")
        else:
            scenario = shortened_scenario(scenario, route_length_m, max_waypoints)
        super().__init__(scenario, noise, **sensor_kwargs)
        pace = STORED_ROUTE_PACE if self.worlds is None else (RANDOM_WORLD_PACE[0], self.max_speed_mps,
                                                               RANDOM_WORLD_PACE[1])
        self.task = NavigationTask(self.dt, goal_radius_m=goal_radius_m, goal_bonus=goal_bonus,
                                   collision_penalty=collision_penalty, progress_weight=progress_weight,
                                   cross_track_weight=cross_track_weight, cross_track_cap_m=cross_track_cap_m,
                                   time_limit_s=time_limit_s, pace=pace)
        self.task.set_route(Route(self.scenario.waypoints))
        self.observer = TruthObserver(at_waypoint_m, at_goal_m) if observer is None else observer
        # an observer that keeps no raw key reads the raw arrays within the step only
        self.raw_private = not self.observer.keeps_raw
        spaces_ = dict(self.observation_space.spaces) if self.observer.keeps_raw else {}
        self.observation_space = spaces.Dict({**spaces_, **self.observer.spaces})
        self.render_callbacks.append(draw_navigation)

    # the task's values under the names the env always had
    route = property(lambda self: self.task.route, doc="the route of the episode (envs.route.Route)")
    tracker = property(lambda self: self.task.tracker, doc="the task's tracker of the true position")
    time_limit_s = property(lambda self: self.task.time_limit_s)
    max_steps = property(lambda self: self.task.max_steps)
    goal_radius_m = property(lambda self: self.task.goal_radius_m)
    goal_bonus = property(lambda self: self.task.goal_bonus)
    collision_penalty = property(lambda self: self.task.collision_penalty)
    progress_weight = property(lambda self: self.task.progress_weight)
    cross_track_weight = property(lambda self: self.task.cross_track_weight)
    cross_track_cap_m = property(lambda self: self.task.cross_track_cap_m)
    at_waypoint_m = property(lambda self: self.observer.at_waypoint_m)
    at_goal_m = property(lambda self: self.observer.at_goal_m)
    guide = property(lambda self: self.observer.guide, doc="the observer's route guide")

    def episode_setup(self, route=None):
        setup = super().episode_setup(self.task.route if route is None else route)
        return dataclasses.replace(setup, route_tracker=self.task.tracker)

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        raw, info = super().reset(seed=seed, options=options)
        if self.worlds is not None:  # a new world: its route
            self.task.set_route(Route(self.scenario.waypoints))
        info = self.task.reset(info["true_pose"], info)
        obs, info = self.observer.reset(self.episode_setup(), raw, info)
        return obs, info

    def step_end(self, physics_ok: bool):
        raw, _, _, unstable, info = super().step_end(physics_ok)
        task = self.task
        reward, terminated, truncated, info = task.step(info["true_pose"], info["collision"], unstable, info)
        obs, info = self.observer.step(raw, info)
        return obs, reward, terminated, task.truncated(terminated, truncated, self.observer.failed), info


class CarSlamNavEnv(CarNavEnv):
    """Drive the route on a SLAM estimate: ``LMKF/CarNav-v0`` observed through a live estimator.

    ## Description

    The navigation task of :class:`CarNavEnv` (this class is its subclass: same car, worlds,
    route, reward and episode end, all from the true state), but the agent observes only what a
    SLAM estimator (LMKF or a baseline, run live on the noisy sensors by
    :class:`envs.slam_observer.SlamObserver`) believes: its pose estimate and covariance, the route
    and the nearest mapped landmarks in the estimated vehicle frame. A worse estimator makes a
    car that drifts off its route, hits trees or misses its goal.

    ## Action Space

    As ``LMKF/CarNav-v0``: ``[speed m/s, steering rad]``.

    ## Observation Space

    A flat ``Dict`` of float64 ``Box`` es (fresh arrays every step), everything in the
    **estimated** vehicle frame (x forward, y left, m) of the estimated pose:

    ==============  =======  ====================================================================
    key             shape    meaning
    ==============  =======  ====================================================================
    pose            (3,)     estimated pose [x, y, theta] in the map frame (the start pose's
                             world frame); for LMKF theta is the compass reading
    position_cov    (4,)     its 2x2 (x, y) covariance, row-major
    heading_var     (1,)     variance of theta (rad^2)
    waypoint        (2,)     current waypoint [range m, bearing rad], Bailey's switching on the
                             estimate at ``at_waypoint_m``: what the waypoint follower steers on
    waypoints       (10, 2)  route points 2, 4, ..., 20 m of arc length ahead of the estimated
                             position's projection on the route (clipped to the goal)
    goal            (2,)     the goal
    route_done      (1,)     1 once the estimate has reached the last waypoint
    landmarks       (2k,)    the k nearest *mapped* landmarks (the estimator's map, nearest
                             first), row-major (k, 2); zeros where masked
    landmarks_cov   (4k,)    their 2x2 covariances in the vehicle frame, row-major (k, 2, 2)
    landmarks_mask  (k,)     1 for a mapped landmark, 0 for padding
    speed           (1,)     measured speed (m/s, raw odometry)
    steering        (1,)     measured steering angle G (rad, raw)
    ==============  =======  ====================================================================

    Obstacles are only the mapped landmarks: a tree becomes an obstacle the policy can know of
    once the estimator has mapped it (raw detections are not offered; trees behind the car or
    out of range are known only from the map). The true pose is in ``info["true_pose"]`` (for
    evaluation, not for the policy).

    ## Rewards

    As ``LMKF/CarNav-v0`` (true route progress + goal bonus - collision penalty; the terms in
    ``info``).

    ## Starting State

    The scenario's start pose at rest; the estimator starts there with zero covariance (the map
    frame is the start pose, as in the paper).

    ## Episode End

    As ``LMKF/CarNav-v0``, and truncated when the estimator raises or diverges
    (``info["estimator_failed"]`` with the reason in ``info["estimator_failure"]``).

    ## Info

    ``LMKF/CarNav-v0``'s and :class:`envs.slam_observer.SlamObserver`'s: ``position_error_m``,
    ``landmark_rmse_m``, ``landmarks_mapped``, ``nees``, ``estimator_ms`` (0.0 unless
    ``timing_info=True``), ``estimator_failed``, ``estimator_failure``.

    ## Arguments

    ===================  ==============  ===========  ==========================================
    name                 type            default      meaning
    ===================  ==============  ===========  ==========================================
    estimator            str, Estimator  "lmkf"       a name of ``lmkf.ESTIMATORS`` or an object
    k_landmarks          int             8            nearest landmarks observed
    at_waypoint_m        float           1.0          waypoint switching distance on the estimate
    at_goal_m            float, None     None         the same for the last waypoint (None: as
                                                      ``at_waypoint_m``)
    estimator_config     dict, None      None         fields of the estimator's config class
    timing_info          bool            False        ``info["estimator_ms"]`` = wall time of the
                                                      step's estimator calls (off: 0.0, so that
                                                      infos repeat exactly per seed)
    (others)                                          as ``LMKF/CarNav-v0`` (scenario, noise,
                                                      difficulty, world_split, world_kwargs,
                                                      goal and reward weights, time_limit_s,
                                                      ...) and ``LMKF/CarSensors-v0``
    ===================  ==============  ===========  ==========================================

    ## Version History

    * v0: initial version.
    """

    def __init__(self, estimator="lmkf", scenario="closed_loop", noise: NoiseConfig | None = None, *,
                 k_landmarks: int = 8, estimator_config: dict | None = None,
                 timing_info: bool = False, max_position_var_m2: float = 1e6,
                 at_waypoint_m: float = 1.0, at_goal_m: float | None = None, **nav_kwargs):
        slam = SlamObserver(estimator, k_landmarks=k_landmarks, at_waypoint_m=at_waypoint_m,
                            at_goal_m=at_goal_m, timing_info=timing_info,
                            max_position_var_m2=max_position_var_m2, **(estimator_config or {}))
        super().__init__(scenario, noise, observer=slam, **nav_kwargs)
        slam.check(self.episode_setup())  # bad config keywords: ValueError now
        self.slam = slam
        self.render_callbacks.append(slam.draw)

    estimator = property(lambda self: self.slam.estimator, doc="the live estimator")
    estimator_name = property(lambda self: self.slam.estimator_name)
    k_landmarks = property(lambda self: self.slam.k_landmarks)


__all__ = ["CarNavEnv", "CarSlamNavEnv", "ROUTE_KEYS", "shortened_scenario"]
