"""Observers: what an agent sees of an episode, composed with the physics and the task.

dm_control's split (:mod:`envs.physics` is what moves, :mod:`envs.task` what is rewarded and
when an episode ends, an observer what is observed). An observer turns the step's raw sensor
observation (the keys of ``LMKF/CarSensors-v0``) and info into the agent's observation:

* :class:`TruthObserver`: the raw sensors plus the route in the *true* vehicle frame
  (``LMKF/CarNav-v0``);
* :class:`envs.slam_observer.SlamObserver`: a SLAM estimator run on the raw sensors; its
  estimate and the route in the *estimated* vehicle frame (``LMKF/CarSlamNav-v0``, the
  :class:`envs.slam_wrapper.SlamObservation` wrapper).

An observer gets what it needs of an episode at reset as a value, :class:`EpisodeSetup`, never a
reference to the env; every driver (the single env, the wrapper, the batched env) builds that
value and calls the same two methods::

    obs, info = observer.reset(setup, raw, info)      # raw, info: of the reset
    obs, info = observer.step(raw, info)              # every step

``info`` is the step's own dict, fresh from the env: an observer adds its keys to it in place
and returns it. ``observer.failed`` (a class or instance attribute) tells the task to truncate
the episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmkf_gym.envs.route import Route, RouteGuide, RouteTracker
from lmkf_gym.lmkf.noise import NoiseConfig

__all__ = ["EpisodeSetup", "Observer", "TruthObserver"]


@dataclass(frozen=True)
class EpisodeSetup:
    """One episode as an observer needs it (built by the driver after the physics reset).

    Attributes
    ----------
    landmarks : (n, 2) true tree centres of the world (m): for the map's error, never observed.
    start_pose : the true start pose (x, y, theta) of the reference point: the estimator's
        initial pose (the map frame).
    noise : the sensor noise (:class:`lmkf.NoiseConfig`) the estimator assumes by default.
    wheelbase_m, dt : the car's wheelbase D (m) and the control period (s).
    landmark_source : ``"oracle"`` or ``"lidar"`` (the detections' origin; lidar: ids unknown).
    route : the :class:`envs.route.Route` observed.
    estimator_seq : the estimator's own random stream (:mod:`envs.seeding`), or None.
    route_tracker : a tracker of ``route`` that the driver updates at the true position every
        step (the task's), for an observer on the truth to read instead of tracking twice.
    """

    landmarks: np.ndarray
    start_pose: tuple
    noise: NoiseConfig
    wheelbase_m: float
    dt: float
    landmark_source: str
    route: Route
    estimator_seq: np.random.SeedSequence | None = None
    route_tracker: RouteTracker | None = None


class Observer:
    """The interface of the observers (module docstring)."""

    #: the observation keys the observer adds or replaces: name -> gymnasium Box
    spaces: dict
    #: the episode is to be truncated (the observer cannot go on: a failed estimator)
    failed: bool = False
    #: the observer keeps the raw sensor keys in its observation; one that does not must not
    #: keep the raw arrays past the step (``LMKF/CarNav-v0`` then hands it shared read-only
    #: arrays on steps without detections: ``CarSensorsEnv.raw_private``)
    keeps_raw: bool = False

    def reset(self, setup: EpisodeSetup, raw: dict, info: dict):
        raise NotImplementedError

    def step(self, raw: dict, info: dict):
        raise NotImplementedError

    def draw(self, scene, env=None) -> None:
        """Draw what the observer knows into a render scene (optional)."""


class TruthObserver(Observer):
    """The raw sensors plus the route in the true vehicle frame (:class:`envs.route.RouteGuide`
    at ``info["true_pose"]``; Bailey's switching at ``at_waypoint_m`` / ``at_goal_m``)."""

    keeps_raw = True

    def __init__(self, at_waypoint_m: float = 1.0, at_goal_m: float | None = None):
        self.guide = RouteGuide(Route(np.zeros((1, 2))), at_waypoint_m, at_goal_m)
        self.at_waypoint_m, self.at_goal_m = self.guide.at_waypoint_m, self.guide.at_goal_m
        self.spaces = RouteGuide.spaces()

    def reset(self, setup: EpisodeSetup, raw: dict, info: dict):
        self.guide.set_route(setup.route, tracker=setup.route_tracker)
        return self.step(raw, info)

    def step(self, raw: dict, info: dict):
        x, y, th = info["true_pose"].tolist()
        raw.update(self.guide.observe(x, y, th))
        info["waypoint_index"] = self.guide.index
        return raw, info
