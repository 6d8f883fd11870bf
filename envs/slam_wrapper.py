"""The SLAM wrapper: run an estimator on a sensor env and observe its estimate instead.

:class:`SlamObservation` wraps ``LMKF/CarSensors-v0`` (or the navigation env built on it). At
every control step it feeds the raw readings to a SLAM estimator of :data:`lmkf.ESTIMATORS` and
returns the *estimate* as the observation, so an agent acting on it drives on what the filter
believes, as a real robot would.

Call order (the same as :func:`lmkf.replay` over a sensor log, Algorithm 1 of the paper: data
update, then prediction). The raw observation o_k carries the readings at t_k: measured speed
v_k, steering G_k, compass theta_k and, on an observation epoch, the detections z_k. A log
applies (v_k, G_k) over dt to go from step k to k + 1, so the wrapper does::

    reset:  build the estimator (initial pose = the true start pose), then
            if o_0 is an epoch: update(Detections(z_0, heading_rad=theta_0))
    step k: action -> env -> o_{k+1}
            predict(Control(v_k, G_k, theta_k), dt)            # readings kept from o_k
            if o_{k+1} is an epoch: update(Detections(z_{k+1}, heading_rad=theta_{k+1}))

and the observation returned with o_{k+1} is the posterior at t_{k+1}.
"""

from __future__ import annotations

import copy
import math
import time

import gymnasium as gym
import numpy as np

import lmkf
from lmkf.angles import wrap_angle
from lmkf.config import FilterConfig
from lmkf.estimator import Control, Detections, Estimator
from lmkf.metrics import landmark_errors, nees as nees_of

from envs.route import Route

OVERLAY_POSE_RGBA = (0.1, 0.3, 1.0, 1.0)
OVERLAY_ELLIPSE_RGBA = (0.1, 0.3, 1.0, 0.35)
OVERLAY_MAP_RGBA = (0.9, 0.1, 0.1, 1.0)
OVERLAY_MAP_ELLIPSE_RGBA = (0.9, 0.1, 0.1, 0.3)

#: keys of the raw CarSensors observation the wrapper reads
RAW_KEYS = ("speed", "steering", "heading", "det_range", "det_bearing", "det_id", "det_mask", "epoch")


def overlay_height_m() -> float:
    """Height of the estimate markers: above the tree tops (trunk and canopy of models.world)."""
    from models import world

    return float(world.TREE_HEIGHT_M + getattr(world, "CANOPY_RADIUS_M", 0.0) + 0.3)


class EstimatorFailure(RuntimeError):
    """The estimator raised or diverged; the episode is truncated with the reason."""


class SlamObservation(gym.Wrapper):
    """Observe a SLAM estimate of the car instead of its raw sensors.

    Parameters
    ----------
    env : an env with the raw CarSensors observation (``LMKF/CarSensors-v0``, ``LMKF/CarNav-v0``).
        Its ``unwrapped`` must expose ``scenario``, ``noise``, ``dt`` and ``wheelbase_m``; a
        ``route`` attribute (a :class:`envs.route.Route`), when present, is the route whose
        current waypoint is observed (else the scenario's waypoints).
    estimator : a name of :data:`lmkf.ESTIMATORS` (built at every reset from the env's noise,
        wheelbase and true start pose: ``FilterConfig.matching(noise, wheelbase_m=...,
        initial_pose=..., **estimator_config)``), or an :class:`lmkf.Estimator` object (deep-copied
        at every reset, so each episode starts from the object as given; its configuration is
        the caller's).
    k_landmarks : how many of the nearest estimated landmarks are observed (padded with a mask).
    at_waypoint_m : the current waypoint switches to the next one once the *estimated* position
        is within this distance (Bailey's AT_WAYPOINT, 1 m).
    max_position_var_m2 : the estimate counts as diverged when the trace of its position
        covariance exceeds this (m^2), or when any pose or covariance entry is not finite.
    timing_info : put the estimator's wall time of the step in ``info["estimator_ms"]``. Wall time
        is not deterministic, so an info that must repeat exactly for the same seed (gymnasium's
        ``check_env`` compares them) needs ``False``: then ``info["estimator_ms"]`` is 0.0 and the
        time is only summed in :attr:`estimator_seconds`.
    **estimator_config : fields of the estimator's config class (e.g. ``use_steering=False``,
        ``n_particles=5``, ``known_association=False``); they override the matched noise.

    Observation space (a flat ``Dict`` of 1-D ``Box`` es, float64, fresh arrays every step;
    matrices are stored row-major: ``obs["position_cov"].reshape(2, 2)``,
    ``obs["landmarks"].reshape(k, 2)``, ``obs["landmarks_cov"].reshape(k, 2, 2)``; 1-D keeps
    stable-baselines3's ``MultiInputPolicy`` and env checker happy)
    -------------------------------------------------------------------------------
    ============== ========= ===================================================================
    key            shape     meaning
    ============== ========= ===================================================================
    pose           (3,)      estimated pose [x, y, theta] (m, m, rad). For filters without a
                             heading state (LMKF) theta is the compass reading of this step
                             (the heading input the filter uses next; ``estimator.pose[2]`` is
                             the previous one, a step old, which lags by v sin(G) dt / D)
    position_cov   (4,)      2x2 covariance of the estimated (x, y): the same marginal for every filter
    heading_var    (1,)      variance of theta (rad^2): ``pose_cov[2, 2]`` for filters with a
                             heading state; for LMKF (no heading state) the compass variance its
                             configuration assumes, sigma_theta^2
    waypoint       (2,)      current waypoint in the estimated vehicle frame: [range m, bearing rad]
    route_done     (1,)      1 once the estimate has reached the last waypoint, else 0
    landmarks      (2k,)     the k nearest estimated landmarks, in the estimated vehicle frame
                             (x forward, y left, m), nearest first; zeros where masked
    landmarks_cov  (4k,)     their 2x2 covariances rotated into the vehicle frame (m^2)
    landmarks_mask (k,)      1 for a real landmark, 0 for padding
    speed          (1,)      measured speed (m/s), the raw reading
    steering       (1,)      measured steering angle G (rad), the raw reading
    ============== ========= ===================================================================

    Info (added to the env's): ``true_pose``, ``position_error_m`` (|estimated - true (x, y)|),
    ``landmark_rmse_m`` (RMSE of the mapped landmarks against the truth, by id; NaN before the
    first), ``landmarks_mapped``, ``nees`` (position NEES e^T P^-1 e on the (x, y) marginal),
    ``estimator_ms`` (wall time of this step's estimator calls), ``estimator_failed`` and
    ``estimator_failure`` (the reason, "" when fine). A failing estimator truncates the episode;
    the observation is then the last good one.
    """

    def __init__(self, env: gym.Env, estimator="lmkf", *, k_landmarks: int = 8,
                 at_waypoint_m: float = 1.0, max_position_var_m2: float = 1e6,
                 timing_info: bool = True, **estimator_config):
        super().__init__(env)
        base = env.unwrapped
        for attr in ("scenario", "noise", "dt", "wheelbase_m"):
            if not hasattr(base, attr):
                raise ValueError(f"SlamObservation needs an env exposing unwrapped.{attr} "
                                 f"(LMKF/CarSensors-v0 or an env built on it), got {base!r}")
        if int(k_landmarks) < 1:
            raise ValueError(f"SlamObservation.k_landmarks must be >= 1, got {k_landmarks!r}")
        if not (math.isfinite(at_waypoint_m) and at_waypoint_m > 0):
            raise ValueError(f"SlamObservation.at_waypoint_m must be > 0, got {at_waypoint_m!r}")
        if not max_position_var_m2 > 0:
            raise ValueError(f"SlamObservation.max_position_var_m2 must be > 0, got {max_position_var_m2!r}")
        self.k_landmarks = int(k_landmarks)
        self.at_waypoint_m = float(at_waypoint_m)
        self.max_position_var_m2 = float(max_position_var_m2)
        self.timing_info = bool(timing_info)
        self.estimator_seconds = 0.0  # wall time in the estimator this episode
        self._estimator_config = dict(estimator_config)

        if isinstance(estimator, Estimator):
            if estimator_config:
                raise ValueError("estimator_config is only for an estimator given by name; "
                                 f"got an Estimator object and {sorted(estimator_config)}")
            self._template = copy.deepcopy(estimator)
            self._estimator_class = type(estimator)
            self.estimator_name = getattr(estimator, "name", type(estimator).__name__)
        elif isinstance(estimator, str):
            self._template = None
            self._estimator_class = lmkf.estimator_class(estimator)  # unknown -> ValueError with names
            self.estimator_name = estimator
            self._config(base.scenario.start_pose)  # validate the config keywords now
        else:
            raise ValueError(f"estimator must be one of {', '.join(lmkf.ESTIMATORS)} or an "
                             f"lmkf.Estimator object, got {estimator!r}")

        route = getattr(base, "route", None)
        self.route = route if isinstance(route, Route) else Route(base.scenario.waypoints)
        self._true_landmarks = np.asarray(base.scenario.landmarks, dtype=float).reshape(-1, 2)
        self.estimator: Estimator | None = None
        self._last_obs = None
        self._overlay_registered = False
        k = self.k_landmarks
        inf = np.inf
        box = lambda shape, lo=-inf, hi=inf: gym.spaces.Box(lo, hi, shape=shape, dtype=np.float64)  # noqa: E731
        self.observation_space = gym.spaces.Dict({
            "pose": box((3,)),
            "position_cov": box((4,)),
            "heading_var": box((1,), 0.0, inf),
            "waypoint": box((2,)),
            "route_done": box((1,), 0.0, 1.0),
            "landmarks": box((2 * k,)),
            "landmarks_cov": box((4 * k,)),
            "landmarks_mask": box((k,), 0.0, 1.0),
            "speed": box((1,)),
            "steering": box((1,)),
        })

    # -- estimator ---------------------------------------------------------------------------
    def _config(self, start_pose, **extra) -> FilterConfig:
        base = self.env.unwrapped
        fields = dict(wheelbase_m=float(base.wheelbase_m),
                      initial_pose=tuple(float(v) for v in np.asarray(start_pose)[:3]))
        fields.update(self._estimator_config)
        fields.update(extra)
        return self._estimator_class.config_class.matching(base.noise, **fields)

    def _new_estimator(self, start_pose) -> Estimator:
        if self._template is not None:
            return copy.deepcopy(self._template)
        return self._estimator_class(self._config(start_pose))

    @property
    def heading_var_assumed(self) -> float:
        cfg = getattr(self.estimator, "config", None)
        return float(getattr(cfg, "sigma_theta_rad", float("nan"))) ** 2

    # -- gym API -----------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        raw, info = self.env.reset(seed=seed, options=options)
        true_pose = np.asarray(info["true_pose"], dtype=float)
        self.estimator = self._new_estimator(true_pose)
        self._waypoint = 0
        self._route_done = False
        self._lm_rmse = float("nan")
        self._failure = ""
        self._last_obs = None
        self.estimator_seconds = 0.0
        self._seen = np.zeros(len(self._true_landmarks), dtype=bool)
        t0 = time.perf_counter()
        try:
            self._fuse(raw, predict=False)
        except EstimatorFailure as exc:
            self._failure = str(exc)
        ms = 1e3 * (time.perf_counter() - t0)
        self._pending = self._readings(raw)
        return self._observe(raw, info, ms)

    def step(self, action):
        raw, reward, terminated, truncated, info = self.env.step(action)
        ms = 0.0
        if not self._failure:
            t0 = time.perf_counter()
            try:
                self._fuse(raw, predict=True)
            except EstimatorFailure as exc:
                self._failure = str(exc)
            ms = 1e3 * (time.perf_counter() - t0)
        self._pending = self._readings(raw)
        obs, info = self._observe(raw, info, ms)
        if self._failure:
            truncated = True
        return obs, reward, terminated, truncated, info

    def render(self):
        """The env's frame with the estimate drawn in the scene (the simulator's render hook):
        the estimated pose (blue) with its 2-sigma position ellipse, and the estimated map (red
        points with their 2-sigma ellipses), above the tree tops so the top-down view shows them."""
        add_callback = getattr(self.env.unwrapped, "add_render_callback", None)
        if add_callback is not None and not self._overlay_registered:
            add_callback(self._draw_estimate)
            self._overlay_registered = True
        return self.env.render()

    def _draw_estimate(self, scene, _env=None) -> None:
        from envs import render as draw

        if self.estimator is None or self._last_obs is None:
            return
        z = overlay_height_m()
        pose = self._last_obs["pose"]
        draw.add_ellipse(scene, pose[:2], self._last_obs["position_cov"].reshape(2, 2),
                         rgba=OVERLAY_ELLIPSE_RGBA, z=z)
        draw.add_pose(scene, pose, rgba=OVERLAY_POSE_RGBA, z=z + 0.2)
        for m, c in zip(self.estimator.landmark_means, self.estimator.landmark_covs):
            draw.add_ellipse(scene, m, c, rgba=OVERLAY_MAP_ELLIPSE_RGBA, z=z)
            draw.add_sphere(scene, m, 0.3, OVERLAY_MAP_RGBA, z=z + 0.1)

    # -- internals ---------------------------------------------------------------------------
    @staticmethod
    def _readings(raw):
        return (float(raw["speed"][0]), float(raw["steering"][0]), float(raw["heading"][0]))

    def _fuse(self, raw, *, predict: bool) -> None:
        """predict(previous readings) then update(this epoch), guarded against failures."""
        est = self.estimator
        try:
            if predict:
                v, G, theta = self._pending
                est.predict(Control(v, G, theta), float(self.env.unwrapped.dt))
            epoch = bool(raw["epoch"][0] > 0.5)
            if epoch:
                mask = np.asarray(raw["det_mask"]) > 0.5
                ids = np.asarray(raw["det_id"])[mask].astype(np.int64)
                self._seen[ids[ids >= 0]] = True
                est.update(Detections(np.asarray(raw["det_range"], dtype=float)[mask],
                                      np.asarray(raw["det_bearing"], dtype=float)[mask], ids,
                                      heading_rad=float(raw["heading"][0])))
        except Exception as exc:  # an estimator bug must end the episode, not the program
            raise EstimatorFailure(f"{self.estimator_name} raised {type(exc).__name__}: {exc}") from exc
        pose = est.pose
        cov = est.position_cov
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(cov))):
            raise EstimatorFailure(f"{self.estimator_name} diverged: non-finite pose or covariance")
        if float(np.trace(cov)) > self.max_position_var_m2:
            raise EstimatorFailure(f"{self.estimator_name} diverged: position variance "
                                   f"{float(np.trace(cov)):.3g} m^2 > {self.max_position_var_m2:.3g}")
        if epoch:
            self._lm_rmse = self._landmark_rmse(est)

    def _landmark_rmse(self, est) -> float:
        """RMSE of the map (:func:`lmkf.metrics.landmark_errors`: by id with known association,
        else each true landmark matched to its nearest estimate within 5 m)."""
        ids = est.landmark_ids
        if len(ids) == 0:
            return float("nan")
        means = est.landmark_means
        if not np.all(np.isfinite(means)):
            raise EstimatorFailure(f"{self.estimator_name} diverged: non-finite landmark estimate")
        by_id = bool(getattr(getattr(est, "config", None), "known_association", True))
        seen = None if by_id else np.flatnonzero(self._seen)
        return landmark_errors(ids, means, self._true_landmarks, by_id=by_id, true_ids=seen).rmse_m

    def _observe(self, raw, info, ms):
        est = self.estimator
        info = dict(info)
        true_pose = np.asarray(info["true_pose"], dtype=float)
        info["estimator_failed"] = bool(self._failure)
        info["estimator_failure"] = self._failure
        self.estimator_seconds += 1e-3 * ms
        info["estimator_ms"] = float(ms) if self.timing_info else 0.0
        if self._failure:
            if self._last_obs is None:  # failed at reset: a neutral observation at the start pose
                self._last_obs = self._zero_obs(raw, true_pose)
            obs = {k: v.copy() for k, v in self._last_obs.items()}
            info.update(position_error_m=float("nan"), landmark_rmse_m=float("nan"),
                        landmarks_mapped=0, nees=float("nan"))
            return obs, info

        pose = np.array(est.pose, dtype=np.float64)
        pcov = np.asarray(est.position_cov, dtype=np.float64)
        full = est.pose_cov
        if full.shape == (3, 3):
            heading_var = float(full[2, 2])
        else:  # no heading state (LMKF): the compass is the heading estimate, use the newest one
            pose[2] = float(raw["heading"][0])
            heading_var = self.heading_var_assumed
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s], [s, c]])

        # current waypoint: Bailey's switching rule on the estimated position
        wps = self.route.waypoints
        while True:
            w = wps[self._waypoint]
            dx, dy = w[0] - x, w[1] - y
            if dx * dx + dy * dy < self.at_waypoint_m ** 2 and not self._route_done:
                if self._waypoint + 1 < len(wps):
                    self._waypoint += 1
                    continue
                self._route_done = True
            break
        waypoint = np.array([math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - th)])

        k = self.k_landmarks
        lm = np.zeros((k, 2))
        lm_cov = np.zeros((k, 2, 2))
        mask = np.zeros(k)
        means = est.landmark_means
        n = means.shape[0]
        if n:
            rel = (means - pose[:2]) @ R          # rows: R^T (m - p)
            d2 = np.einsum("ij,ij->i", rel, rel)
            m = min(k, n)
            near = np.argpartition(d2, m - 1)[:m] if n > m else np.arange(n)
            near = near[np.argsort(d2[near], kind="stable")]
            covs = est.landmark_covs[near]
            lm[:m] = rel[near]
            lm_cov[:m] = R.T @ covs @ R
            mask[:m] = 1.0

        obs = {
            "pose": pose.copy(),
            "position_cov": pcov.reshape(4).copy(),
            "heading_var": np.array([heading_var]),
            "waypoint": waypoint,
            "route_done": np.array([1.0 if self._route_done else 0.0]),
            "landmarks": lm.reshape(2 * k),
            "landmarks_cov": lm_cov.reshape(4 * k),
            "landmarks_mask": mask,
            "speed": np.array([float(raw["speed"][0])]),
            "steering": np.array([float(raw["steering"][0])]),
        }
        self._last_obs = {kk: v.copy() for kk, v in obs.items()}
        e = pose[:2] - true_pose[:2]
        nees = float(nees_of(e, pcov))
        info.update(position_error_m=float(math.hypot(e[0], e[1])), landmark_rmse_m=self._lm_rmse,
                    landmarks_mapped=int(n), nees=nees, waypoint_index=int(self._waypoint))
        return obs, info

    def _zero_obs(self, raw, true_pose):
        obs = {k: np.zeros(sp.shape) for k, sp in self.observation_space.spaces.items()}
        obs["pose"] = np.asarray(true_pose, dtype=np.float64)[:3].copy()
        obs["speed"] = np.array([float(raw["speed"][0])])
        obs["steering"] = np.array([float(raw["steering"][0])])
        return obs
