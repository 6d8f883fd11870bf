"""The SLAM wrapper: observe a SLAM estimate of any sensor env instead of its raw sensors.

:class:`SlamObservation` is the Gymnasium wrapper driver of :class:`envs.slam_observer.SlamObserver`
(the same observer ``LMKF/CarSlamNav-v0`` composes): it passes the wrapped env's reset value
(:meth:`envs.car_sensors.CarSensorsEnv.episode_setup`) and each step's raw observation to the
observer, and truncates the episode when the estimator fails. Reward and termination stay the
wrapped env's.
"""

from __future__ import annotations

import gymnasium as gym

from lmkf_gym.envs.car_sensors import CarSensorsEnv
from lmkf_gym.envs.slam_observer import ESTIMATE_KEYS, RAW_KEYS, EstimatorFailure, SlamObserver

__all__ = ["ESTIMATE_KEYS", "EstimatorFailure", "RAW_KEYS", "SlamObservation", "SlamObserver"]


class SlamObservation(gym.Wrapper):
    """Observe a SLAM estimate of the car instead of its raw sensors (a Gymnasium wrapper).

    Parameters
    ----------
    env : an env whose ``unwrapped`` is ``LMKF/CarSensors-v0`` or an env built on it
        (:class:`envs.car_sensors.CarSensorsEnv`): its ``episode_setup()`` gives the world,
        noise, car, route and seeds of each episode.
    estimator, k_landmarks, at_waypoint_m, at_goal_m, max_position_var_m2, timing_info,
    **estimator_config : as :class:`envs.slam_observer.SlamObserver`.

    Observation: the :class:`~envs.slam_observer.SlamObserver` keys (the estimate and the
    route on it). A failing estimator truncates the episode; the observation is then the last
    good one. ``info["waypoint_index"]`` is the current waypoint.
    """

    def __init__(self, env: gym.Env, estimator="lmkf", *, k_landmarks: int = 8,
                 at_waypoint_m: float = 1.0, at_goal_m: float | None = None,
                 max_position_var_m2: float = 1e6, timing_info: bool = False, **estimator_config):
        super().__init__(env)
        if not isinstance(env.unwrapped, CarSensorsEnv):
            raise ValueError(f"SlamObservation needs LMKF/CarSensors-v0 or an env built on it "
                             f"(envs.CarSensorsEnv), got {env.unwrapped!r}")
        self.slam = SlamObserver(estimator, k_landmarks=k_landmarks, at_waypoint_m=at_waypoint_m,
                                 at_goal_m=at_goal_m, max_position_var_m2=max_position_var_m2,
                                 timing_info=timing_info, **estimator_config)
        self.slam.check(env.unwrapped.episode_setup())  # bad config keywords: ValueError now
        self.at_waypoint_m, self.at_goal_m = self.slam.at_waypoint_m, self.slam.at_goal_m
        self.k_landmarks = self.slam.k_landmarks
        self.estimator_name = self.slam.estimator_name
        self.observation_space = gym.spaces.Dict(dict(self.slam.spaces))
        self._overlay_registered = False

    estimator = property(lambda self: self.slam.estimator, doc="the live estimator")
    estimator_seconds = property(lambda self: self.slam.estimator_seconds)
    route = property(lambda self: self.slam.route)

    def reset(self, *, seed=None, options=None):
        raw, info = self.env.reset(seed=seed, options=options)
        # the observer adds its keys to the info in place: the wrapped env's own dict stays as it was
        return self.slam.reset(self.env.unwrapped.episode_setup(), raw, dict(info))

    def step(self, action):
        raw, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self.slam.step(raw, dict(info))
        return obs, reward, terminated, truncated or self.slam.failed, info

    def render(self):
        """The env's frame with the estimate drawn in (:meth:`SlamObserver.draw`)."""
        if not self._overlay_registered:
            self.env.unwrapped.add_render_callback(self.slam.draw)
            self._overlay_registered = True
        return self.env.render()
