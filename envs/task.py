"""The navigation task: the route, the reward terms, termination, truncation and the time limit.

dm_control's Task (:mod:`envs.observers` for the observation, :class:`envs.physics.CarPhysics`
for what moves): given the *true* state after each control step, :class:`NavigationTask` says
what it was worth and whether the episode ends. The estimate never enters: it may lie, the
score does not. Every driver (``LMKF/CarNav-v0``, ``LMKF/CarSlamNav-v0``, the batched env, the
closed-loop episodes of :mod:`experiments.navigation.episode`) uses this one class and this one
time-limit formula.

Reward of step k -> k + 1 (terms reported in ``info``)::

    r = w_p (s_k+1 - s_k)                         progress of the true reference point along the
                                                  route (RouteTracker's arc length), dense
      + goal_bonus            on reaching the goal   (s >= L - r_goal and |p - goal| <= r_goal)
      - collision_penalty     on touching a tree
      - w_e min(|e|, e_cap) dt                    cross-track shaping (off by default, w_e = 0)

Terminated at the goal or on a collision; truncated (unless terminated) at the time limit, when
the simulation became unstable, or when the observer failed (a diverged estimator).
"""

from __future__ import annotations

import math

from lmkf_gym.envs.route import Route, RouteTracker

__all__ = ["NavigationTask", "route_time_limit_s", "STORED_ROUTE_PACE", "RANDOM_WORLD_PACE",
           "CLOSED_LOOP_MARGIN_S"]

#: (slack, speed m/s, margin s) of the default time limit on a stored scenario: 2 L / (1 m/s) + 60 s
STORED_ROUTE_PACE = (2.0, 1.0, 60.0)
#: (slack, margin s) on a random world, at the level's speed limit v_max: 1.5 L / v_max + 20 s
RANDOM_WORLD_PACE = (1.5, 20.0)
#: the margin of a closed-loop episode driven at a set speed v (``compare``, the nav sweeps):
#: 1.5 L / v + 60 s
CLOSED_LOOP_MARGIN_S = 60.0


def route_time_limit_s(route_length_m: float, speed_mps: float, *, slack: float = 1.5,
                       margin_s: float = 20.0) -> float:
    """The time limit of a route: T = slack * L / v + margin (s).

    The one formula of every time limit: ``slack`` times the time to drive the route's length
    L at speed v, plus a margin for the start and the turns. The defaults of the envs:
    :data:`STORED_ROUTE_PACE` (stored scenarios), :data:`RANDOM_WORLD_PACE` (random worlds, v
    the level's speed limit), :data:`CLOSED_LOOP_MARGIN_S` (a follower at a set speed).
    """
    return slack * float(route_length_m) / float(speed_mps) + margin_s


def checked_number(owner: str, name: str, value, positive: bool = False, *,
                   types: tuple = (int, float)) -> float:
    """``value`` as a float when it is a finite number of ``types`` (not a bool), >= 0 or, with
    ``positive``, > 0; else a ValueError naming ``owner.name``. The tasks' one parameter check."""
    if isinstance(value, bool) or not isinstance(value, types) or not (
            math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{owner}.{name} must be a finite number {'> 0' if positive else '>= 0'}, "
                         f"got {value!r}")
    return float(value)


def _weight(name: str, value, positive: bool = False) -> float:
    return checked_number("CarNavEnv", name, value, positive)


class NavigationTask:
    """Reward, termination and truncation of driving a route to its goal (module docstring).

    Parameters
    ----------
    dt : the control period (s).
    goal_radius_m, goal_bonus, collision_penalty, progress_weight, cross_track_weight,
    cross_track_cap_m : the terms above (``CarNavEnv``'s arguments of the same names).
    time_limit_s : a fixed limit, or None: :func:`route_time_limit_s` of each route at
        ``pace`` = (slack, speed m/s, margin s).
    """

    def __init__(self, dt: float, *, goal_radius_m: float = 2.0, goal_bonus: float = 100.0,
                 collision_penalty: float = 100.0, progress_weight: float = 1.0,
                 cross_track_weight: float = 0.0, cross_track_cap_m: float = 2.0,
                 time_limit_s: float | None = None, pace=STORED_ROUTE_PACE):
        self.goal_radius_m = _weight("goal_radius_m", goal_radius_m, positive=True)
        self.goal_bonus = _weight("goal_bonus", goal_bonus)
        self.collision_penalty = _weight("collision_penalty", collision_penalty)
        self.progress_weight = _weight("progress_weight", progress_weight)
        self.cross_track_weight = _weight("cross_track_weight", cross_track_weight)
        self.cross_track_cap_m = _weight("cross_track_cap_m", cross_track_cap_m)
        if time_limit_s is not None and not (isinstance(time_limit_s, (int, float)) and
                                             not isinstance(time_limit_s, bool) and
                                             math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(f"CarNavEnv.time_limit_s must be a finite number > 0 or None, got {time_limit_s!r}")
        self.fixed_time_limit_s = None if time_limit_s is None else float(time_limit_s)
        self.pace = tuple(float(v) for v in pace)
        self.dt = float(dt)
        self.route = None
        self.tracker = None
        self.steps = 0

    def set_route(self, route: Route) -> None:
        """Drive ``route`` from the next :meth:`reset` on (a new world: its route)."""
        self.route = route
        self.tracker = RouteTracker(route)
        L = route.length
        if self.fixed_time_limit_s is not None:
            self.time_limit_s = self.fixed_time_limit_s
        else:
            slack, speed, margin = self.pace
            self.time_limit_s = route_time_limit_s(L, speed, slack=slack, margin_s=margin)
        self.max_steps = int(math.ceil(self.time_limit_s / self.dt - 1e-9))
        self._goal = tuple(float(v) for v in route.goal)
        self._goal_progress = L - self.goal_radius_m
        self._length = L

    def reset(self, true_pose, info: dict) -> dict:
        """A new episode at the true start pose; the task's keys added to ``info``."""
        self.tracker.reset((float(true_pose[0]), float(true_pose[1])))
        self.steps = 0
        return self._info(info, False, (0.0, 0.0, 0.0, 0.0), False)

    def step(self, true_pose, collision: bool, unstable: bool, info: dict):
        """After a control step: (reward, terminated, truncated, info with the task's keys);
        the observer's failure is added by :meth:`truncated`."""
        self.steps = steps = self.steps + 1
        tr = self.tracker
        before = tr.progress_m
        x, y = float(true_pose[0]), float(true_pose[1])
        progress, cross = tr.update_xy(x, y)
        r_progress = self.progress_weight * (progress - before)
        goal = bool(progress >= self._goal_progress
                    and math.hypot(x - self._goal[0], y - self._goal[1]) <= self.goal_radius_m)
        collision = bool(collision)
        r_goal = self.goal_bonus if goal else 0.0
        r_collision = -self.collision_penalty if collision else 0.0
        r_cross = -self.cross_track_weight * min(abs(cross), self.cross_track_cap_m) * self.dt
        terminated = goal or collision
        time_limit = steps >= self.max_steps
        truncated = bool(unstable or time_limit) and not terminated
        info = self._info(info, goal, (r_progress, r_goal, r_collision, r_cross), time_limit)
        return float(r_progress + r_goal + r_collision + r_cross), terminated, truncated, info

    @staticmethod
    def truncated(terminated: bool, truncated: bool, observer_failed: bool) -> bool:
        """The step's truncation with the observer's failure (a diverged estimator) added."""
        return bool(truncated or observer_failed) and not terminated

    def _info(self, info, goal, terms, time_limit):
        tr = self.tracker
        info.update(progress_m=float(tr.progress_m), cross_track_m=float(tr.cross_track_m),
                    route_length_m=self._length, goal_reached=bool(goal), time_s=self.steps * self.dt,
                    time_limit=bool(time_limit), reward_progress=float(terms[0]),
                    reward_goal=float(terms[1]), reward_collision=float(terms[2]),
                    reward_cross_track=float(terms[3]))
        return info
