"""``LMKF/PolicyNav-v0``: the navigation task as the policy experiments see it.

:class:`PolicyNavEnv` is ``LMKF/CarSlamNav-v0`` with ``scenario="random"`` (a new world of the
difficulty level at every reset, from the ``train`` or ``test`` seed range of
:mod:`envs.worlds`; ``reset(seed=s)`` fixes the world and the noise), or ``LMKF/CarNav-v0``
observed through the truth (``estimator="truth"``, the upper bound), with

* one observation layout for every estimator and for the truth (:data:`OBS_KEYS`, flat 1-D
  boxes for SB3's ``MultiInputPolicy``):

  ============== ======= ==================================================================
  key            shape   meaning
  ============== ======= ==================================================================
  waypoints      (20,)   the env's ``waypoints`` (10 route points 2..20 m ahead, vehicle
                         frame of the estimate, or of the truth), row-major (10, 2)
  goal           (2,)    the goal in the same frame
  landmarks      (2k,)   the k = 8 nearest mapped landmarks (estimate), or the k nearest
                         true trees (truth), vehicle frame, nearest first
  landmarks_mask (k,)    1 for a real entry
  position_cov   (4,)    the estimate's (x, y) covariance (zeros for the truth)
  heading_var    (1,)    its heading variance (zero for the truth)
  speed          (1,)    measured speed (m/s)
  steering       (1,)    measured steering angle (rad)
  ============== ======= ==================================================================

* actions in [-1, 1]^2 mapped to a forward speed in [0, v_max] (the level's speed limit) and a
  steering angle in [-G_max, G_max]: no reversing, which a forest route never needs and which
  halves what PPO has to explore.

The reward, the episode end and the time limit (1.5 L / v_max + 20 s) are the env's
(:class:`envs.task.NavigationTask`): true route progress (1 per metre), +100 at the goal, -100
on a collision, no other shaping. Registered as ``LMKF/PolicyNav-v0`` (defaults: ``lmkf``,
level 0, train worlds); its batched form is ``gym.make_vec("LMKF/PolicyNav-v0", num_envs=N,
vectorization_mode="vector_entry_point", ...)`` (:mod:`envs.vector`).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.envs.worlds import WORLD_SPLITS
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import ESTIMATORS, check_names

K_LANDMARKS = 8
N_WAYPOINTS = 10
TRUTH = "truth"
OBS_KEYS = ("waypoints", "goal", "landmarks", "landmarks_mask", "position_cov", "heading_var", "speed", "steering")


def policy_spaces() -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """The policy's observation space (:data:`OBS_KEYS`, flat float64 boxes) and action space
    ([-1, 1]^2, float32), for one env."""
    k, inf = K_LANDMARKS, np.inf
    box = lambda n, lo=-inf, hi=inf: gym.spaces.Box(lo, hi, shape=(n,), dtype=np.float64)  # noqa: E731
    obs = gym.spaces.Dict({
        "waypoints": box(2 * N_WAYPOINTS), "goal": box(2), "landmarks": box(2 * k),
        "landmarks_mask": box(k, 0.0, 1.0), "position_cov": box(4), "heading_var": box(1, 0.0, inf),
        "speed": box(1), "steering": box(1),
    })
    return obs, gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def env_action(a, v_max: float, g_max: float) -> np.ndarray:
    """The env actions [speed, steering] of policy actions ``a`` in [-1, 1]^2 (shape (..., 2):
    one action or a batch): speed = (s + 1) / 2 * v_max, steering = g * G_max, with s and g
    clipped to [-1, 1] (a NaN stays NaN and the env rejects it)."""
    a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
    return np.stack([0.5 * (a[..., 0] + 1.0) * v_max, a[..., 1] * g_max], axis=-1)


def policy_observation(obs: dict) -> dict:
    """The policy layout (:data:`OBS_KEYS`) of a CarSlamNav observation built with
    ``k_landmarks=K_LANDMARKS``, one or a batch (leading axes kept): the waypoints flattened
    row-major, every key a new float64 array (the policy's arrays never alias the env's)."""
    lead = np.shape(obs["goal"])[:-1]
    out = {key: np.array(obs[key], dtype=np.float64) for key in OBS_KEYS}
    out["waypoints"] = out["waypoints"].reshape(*lead, 2 * N_WAYPOINTS)
    return out


def inner_env_kwargs(estimator: str = "lmkf", difficulty: int = 0, world_split: str = "train",
                     noise: NoiseConfig | None = None, render_mode: str | None = None, scenario: str = "random",
                     route_length_m: float | None = None, **env_kwargs) -> dict:
    """The keywords of the env under :class:`PolicyNavEnv` (``CarSlamNavEnv(estimator, **kw)``,
    or ``CarNavEnv(**kw)`` for the truth), for the same arguments; ValueError naming a bad
    estimator or split and the valid ones."""
    check_names([estimator], field="estimator", also=(TRUTH,))
    if world_split not in WORLD_SPLITS:
        raise ValueError(f"world_split must be one of {list(WORLD_SPLITS)}, got {world_split!r}")
    if scenario == "random":
        kw = dict(scenario="random", difficulty=difficulty, world_split=world_split)
    else:
        kw = dict(scenario=scenario, route_length_m=route_length_m)
    kw.update(noise=noise, render_mode=render_mode, **env_kwargs)
    if estimator != TRUTH:
        kw["k_landmarks"] = K_LANDMARKS
    return kw


class PolicyNavEnv(gym.Env):
    """A new random world at every reset, observed in the policy layout (module docstring).

    Parameters
    ----------
    estimator : a name of ``lmkf.ESTIMATORS``, or ``"truth"``.
    difficulty : 0, 1 or 2 (:data:`models.random_worlds.DIFFICULTY_LEVELS`).
    world_split : ``"train"``, ``"test"`` or ``"validation"`` (:data:`envs.worlds.WORLD_SPLITS`).
    noise : overrides the level's noise.
    scenario : ``"random"`` (default) or a stored scenario name (a fixed world: for tests).
    route_length_m : with a stored scenario, keep its first metres.
    render_mode : ``"rgb_array"`` for frames.
    **env_kwargs : passed to the env (e.g. ``time_limit_s``, ``max_speed_mps``, reward weights).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, estimator: str = "lmkf", difficulty: int = 0, world_split: str = "train",
                 noise: NoiseConfig | None = None, render_mode: str | None = None, scenario: str = "random",
                 route_length_m: float | None = None, **env_kwargs):
        kw = inner_env_kwargs(estimator, difficulty, world_split, noise, render_mode, scenario, route_length_m,
                              **env_kwargs)
        self.estimator_name = estimator
        self.difficulty = difficulty
        self.world_split = world_split
        self.env = CarNavEnv(**kw) if estimator == TRUTH else CarSlamNavEnv(estimator, **kw)
        self.v_max = float(self.env.action_space.high[0])
        self.g_max = float(self.env.action_space.high[1])
        self.render_mode = render_mode
        self.inner_obs = None
        self.observation_space, self.action_space = policy_spaces()

    @property
    def dt(self) -> float:
        return self.env.dt

    @property
    def route(self):
        return self.env.route

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, info = self.env.reset(seed=seed, options=options)
        self.inner_obs = obs
        return self._observe(obs, info), info

    def action(self, a) -> np.ndarray:
        """The env action [speed, steering] of a policy action in [-1, 1]^2."""
        return env_action(np.asarray(a).reshape(2), self.v_max, self.g_max)

    def step(self, action):
        self.step_begin(action)
        return self.step_end(self.step_physics())

    # the three phases of envs.car_sensors.CarSensorsEnv.step (for the batched driver)
    def step_begin(self, action) -> None:
        self.env.step_begin(self.action(action))

    def step_physics(self) -> bool:
        return self.env.step_physics()

    def step_end(self, physics_ok: bool):
        obs, reward, term, trunc, info = self.env.step_end(physics_ok)
        self.inner_obs = obs  # the env's own observation (the follower steers on its waypoint)
        return self._observe(obs, info), reward, term, trunc, info

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()

    def _observe(self, obs, info):
        if self.estimator_name == TRUTH:
            pose = np.asarray(info["true_pose"], dtype=float)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            trees = np.asarray(self.env.scenario.landmarks, dtype=float).reshape(-1, 2)
            d = trees - pose[:2]
            near = np.argsort(np.einsum("ij,ij->i", d, d), kind="stable")[:K_LANDMARKS]
            lm, mask = np.zeros(2 * K_LANDMARKS), np.zeros(K_LANDMARKS)
            lm[:2 * len(near)] = (d[near] @ np.array([[c, -s], [s, c]])).ravel()  # rows R^T (l - p)
            mask[:len(near)] = 1.0
            pcov, hvar = np.zeros(4), np.zeros(1)
            obs = dict(obs, landmarks=lm, landmarks_mask=mask, position_cov=pcov, heading_var=hvar)
        return policy_observation(obs)


__all__ = ["K_LANDMARKS", "N_WAYPOINTS", "OBS_KEYS", "PolicyNavEnv", "TRUTH", "env_action", "inner_env_kwargs",
           "policy_observation", "policy_spaces"]
