"""The SLAM observer: run an estimator on the raw sensors and observe its estimate.

:class:`SlamObserver` (an :mod:`envs.observers` observer) feeds the raw readings of
``LMKF/CarSensors-v0`` to a SLAM estimator of :data:`lmkf.ESTIMATORS` at every control step
and gives its *estimate* and the route in the estimated vehicle frame as the observation. The
env ``LMKF/CarSlamNav-v0`` (:class:`envs.car_nav.CarSlamNavEnv`), the wrapper
:class:`envs.slam_wrapper.SlamObservation` and the batched env all drive this one class. An
agent acting on it drives on what the filter believes, as a real robot would.

Call order: the one feeding loop :class:`lmkf.feeding.Feeder` (Algorithm 1 of the paper, the
same calls as :func:`lmkf.replay` over a sensor log). The raw observation o_k carries the
compass theta_k at t_k, on an observation epoch the detections z_k, and the odometry (mean
speed v, mean steering G) of the interval [t_k-1, t_k] that just ended::

    reset:  build the estimator (lmkf.build; initial pose = the true start pose), then
            feeder.data(theta_0, z_0 on an epoch)          -> observation 0
    step k: feeder.motion(v, G of o_k+1, theta_k of o_k, dt)
            feeder.data(theta_k+1, z_k+1 on an epoch)       -> observation k + 1

so the observation returned with o_k+1 is the posterior at t_k+1 holding all of step k+1's
data (for ``ekf_compass`` also its compass reading on steps without detections).

Everything the observer reads of the estimator is checked (shapes, finiteness, symmetry and
positive semi-definiteness of the covariances within :data:`PSD_TOL`); a violation, like a
raising estimator, ends the episode (``info["estimator_failed"]``) with the reason naming the
attribute.
"""

from __future__ import annotations

import copy
import math
import time

import gymnasium as gym
import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.envs import render as _render
from lmkf_gym.envs.observers import EpisodeSetup, Observer
from lmkf_gym.envs.route import Route, RouteGuide
from lmkf_gym.envs.seeding import estimator_seed
from lmkf_gym.lmkf.estimator import Detections, Estimator
from lmkf_gym.lmkf.feeding import Feeder
from lmkf_gym.lmkf.metrics import landmark_errors, landmark_rmse_by_id, nees_2d
from lmkf_gym.lmkf.perception import lidar_detection_sigmas
from lmkf_gym.models.world import CANOPY_RADIUS_M, TREE_HEIGHT_M

#: maps of more landmarks than this are cut by np.argpartition before the sort (below, one
#: stable argsort is faster: 2 us at 100 landmarks, 11 us at 500, against 7 us cut first)
_PARTITION_FROM = 400
#: maps of at most this many landmarks are searched in Python floats (SlamObserver._nearest_plain):
#: fewer numpy calls, each of which costs more inside the env loop than its own arithmetic
_PLAIN_UP_TO = 16

_dot = np.dot   # 2-D float64 products: the BLAS gemm, without matmul's ufunc machinery
_sum = np.add.reduce   # what ndarray.sum() calls

#: tolerance of the output checks: a covariance C passes when it is symmetric to
#: PSD_TOL * max(1, |C|) and its smallest eigenvalue is >= -PSD_TOL * max(1, trace C)
PSD_TOL = 1e-9

OVERLAY_POSE_RGBA = (0.0, 0.12, 0.75, 1.0)
OVERLAY_ELLIPSE_RGBA = (0.1, 0.3, 1.0, 0.4)
OVERLAY_MAP_RGBA = (0.9, 0.1, 0.1, 1.0)
OVERLAY_MAP_ELLIPSE_RGBA = (0.9, 0.1, 0.1, 0.5)

#: the observation keys of the estimate (the route keys come from :class:`envs.route.RouteGuide`)
ESTIMATE_KEYS = ("pose", "position_cov", "heading_var", "landmarks", "landmarks_cov", "landmarks_mask",
                 "speed", "steering")

#: keys of the raw CarSensors observation the observer reads
RAW_KEYS = ("speed", "steering", "heading", "det_range", "det_bearing", "det_id", "det_mask", "epoch")


def overlay_height_m() -> float:
    """Height of the estimate markers: above the tree tops (trunk and canopy of models.world)."""
    return float(TREE_HEIGHT_M + CANOPY_RADIUS_M + 0.3)


class EstimatorFailure(RuntimeError):
    """The estimator raised, diverged or gave a malformed output; the episode is truncated."""


def _psd2_violation(a: float, b: float, c: float, d: float) -> str:
    """'' if [[a, b], [c, d]] is finite, symmetric and PSD within PSD_TOL, else what is wrong."""
    if not math.isfinite(a + b + c + d):
        return "is not finite"
    if b != c and abs(b - c) > PSD_TOL * max(1.0, abs(a), abs(d), abs(b)):   # b == c: 0 > tol is False
        return f"is not symmetric ({b!r} != {c!r})"
    tr = a + d
    lam = 0.5 * tr - math.hypot(0.5 * (a - d), b)
    if lam < -PSD_TOL * max(1.0, tr):
        return f"is not positive semi-definite (eigenvalue {lam:.3g})"
    return ""


def _checked_pose_cov(name: str, full) -> float:
    """Check a 3x3 pose covariance (finite, symmetric within PSD_TOL of its largest entry,
    smallest eigenvalue of its lower triangle >= -PSD_TOL * max(1, trace)); its heading variance.

    In Python floats, with the decisions of the numpy checks: a finite sum means finite entries,
    max and abs are exact. ``np.linalg.eigvalsh`` (O(10 us)) runs only when an LDL^T
    factorisation of the lower triangle has a pivot <= 0: positive pivots make the matrix
    positive definite up to the factorisation's backward error, O(eps) of its largest entry,
    so the eigenvalue LAPACK computes (with an error of the same order) is far above
    -PSD_TOL * max(1, trace), and the check passes as it would have.
    """
    if type(full) is not np.ndarray or full.shape != (3, 3) or full.dtype.char != "d":
        full = _shaped(name, "pose_cov", full, (3, 3))
    flat = full.ravel().tolist()
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = flat
    if not math.isfinite(sum(flat)) and not all(map(math.isfinite, flat)):
        raise EstimatorFailure(f"{name}.pose_cov is not finite")
    scale = max(1.0, max(map(abs, flat)))
    if max(abs(a01 - a10), abs(a02 - a20), abs(a12 - a21)) > PSD_TOL * scale:
        raise EstimatorFailure(f"{name}.pose_cov is not symmetric")
    positive = False
    if a00 > 0.0:
        m10, m20 = a10 / a00, a20 / a00
        d1 = a11 - m10 * a10
        if d1 > 0.0:
            e21 = a21 - m20 * a10
            positive = a22 - m20 * a20 - e21 * e21 / d1 > 0.0
    if not positive:
        full = np.asarray(full, dtype=float)
        lam = float(np.linalg.eigvalsh(full)[0])
        if lam < -PSD_TOL * max(1.0, float(np.trace(full))):
            raise EstimatorFailure(f"{name}.pose_cov is not positive semi-definite (eigenvalue {lam:.3g})")
    return a22


def _shaped(est_name: str, attr: str, value, shape) -> np.ndarray:
    """``value`` as a float array of ``shape`` (None: any length on that axis), else failure."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise EstimatorFailure(f"{est_name}.{attr} is not a float array: {exc}") from None
    if a.shape == shape:   # the usual case, without the general test's generator
        return a
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise EstimatorFailure(f"{est_name}.{attr} has shape {a.shape}, expected {want}")
    return a


class SlamObserver(Observer):
    """An estimator run on the raw readings; its estimate and the route on it as the observation.

    Parameters
    ----------
    estimator : a name of :data:`lmkf.ESTIMATORS` (built at every reset by :func:`lmkf.build`
        from the episode's noise, wheelbase and true start pose, and with ``landmark_source=
        "lidar"`` the defaults ``known_association=False`` and the detection noise measured for
        the tree extractor, :func:`lmkf.perception.lidar_detection_sigmas`), or an
        :class:`lmkf.Estimator` object (deep-copied at every reset, so each episode starts from
        the object as given; its configuration is the caller's).
    k_landmarks : how many of the nearest estimated landmarks are observed (padded with a mask).
    at_waypoint_m, at_goal_m : Bailey's switching distances of the current waypoint on the
        *estimated* position (:class:`envs.route.RouteGuide`; ``at_goal_m`` defaults to
        ``at_waypoint_m``; a larger ``at_waypoint_m`` acts as a lookahead).
    max_position_var_m2 : the estimate counts as diverged when the trace of its position
        covariance exceeds this (m^2).
    timing_info : put the estimator's wall time of the step in ``info["estimator_ms"]`` (off by
        default: wall time differs between runs of the same seed, and ``check_env`` compares
        infos). Off, ``info["estimator_ms"]`` is 0.0; the time is always summed in
        :attr:`estimator_seconds`.
    **estimator_config : fields of the estimator's config class (e.g. ``use_steering=False``,
        ``n_particles=5``, ``known_association=False``, ``seed``); they override the defaults.
        An estimator with random draws of its own (``uses_rng``: UnFS) is seeded from the
        episode's estimator stream (:mod:`envs.seeding`) unless ``seed`` is given here.

    Keys (1-D float64, fresh arrays every step; matrices row-major:
    ``obs["position_cov"].reshape(2, 2)``, ``obs["landmarks"].reshape(k, 2)``,
    ``obs["landmarks_cov"].reshape(k, 2, 2)``)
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
    landmarks      (2k,)     the k nearest estimated landmarks, in the estimated vehicle frame
                             (x forward, y left, m), nearest first; zeros where masked
    landmarks_cov  (4k,)     their 2x2 covariances rotated into the vehicle frame (m^2)
    landmarks_mask (k,)      1 for a real landmark, 0 for padding
    speed          (1,)      measured speed (m/s), the raw reading
    steering       (1,)      measured steering angle G (rad), the raw reading
    waypoint, waypoints, goal, route_done: the route on the estimated pose (RouteGuide)
    ============== ========= ===================================================================

    Info (added to the env's): ``position_error_m`` (|estimated - true (x, y)|),
    ``landmark_rmse_m`` (RMSE of the mapped landmarks against the truth, by id or by nearest
    estimate; 0.0 while nothing is mapped, ``landmarks_mapped`` = 0), ``landmarks_mapped``,
    ``nees`` (position NEES e^T P^+ e on the (x, y) marginal, P^+ the pseudo-inverse: 0.0 for
    the exact known start with its zero covariance, inf for a nonzero error on a singular P),
    ``estimator_ms``, ``estimator_failed``, ``estimator_failure`` (the reason, "" when fine),
    ``waypoint_index``. After a failure (:attr:`failed`) the keys stay at the last good
    estimate and the error metrics are NaN.
    """

    def __init__(self, estimator="lmkf", *, k_landmarks: int = 8, at_waypoint_m: float = 1.0,
                 at_goal_m: float | None = None, max_position_var_m2: float = 1e6,
                 timing_info: bool = False, **estimator_config):
        if isinstance(k_landmarks, bool) or not isinstance(k_landmarks, (int, np.integer)) or k_landmarks < 1:
            raise ValueError(f"SlamObservation.k_landmarks must be an integer >= 1, got {k_landmarks!r}")
        if not (isinstance(max_position_var_m2, (int, float)) and max_position_var_m2 > 0):
            raise ValueError(f"SlamObservation.max_position_var_m2 must be > 0, got {max_position_var_m2!r}")
        self.k_landmarks = int(k_landmarks)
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
        else:
            raise ValueError(f"estimator must be one of {', '.join(lmkf.ESTIMATORS)} or an "
                             f"lmkf.Estimator object, got {estimator!r}")
        self.guide = RouteGuide(Route(np.zeros((1, 2))), at_waypoint_m, at_goal_m)
        self.at_waypoint_m, self.at_goal_m = self.guide.at_waypoint_m, self.guide.at_goal_m
        self.estimator: Estimator | None = None
        self.observed_pose = None  # obs["pose"] of the last step as floats (x, y, theta)
        self._all_k = np.ones(self.k_landmarks)
        self._last_obs = None
        self._failure = ""
        self._map_means = None
        self._by_id = True
        k = self.k_landmarks
        inf = np.inf
        box = lambda shape, lo=-inf, hi=inf: gym.spaces.Box(lo, hi, shape=shape, dtype=np.float64)  # noqa: E731
        self.spaces = {
            "pose": box((3,)),
            "position_cov": box((4,)),
            "heading_var": box((1,), 0.0, inf),
            "landmarks": box((2 * k,)),
            "landmarks_cov": box((4 * k,)),
            "landmarks_mask": box((k,), 0.0, 1.0),
            "speed": box((1,)),
            "steering": box((1,)),
            **RouteGuide.spaces(),
        }

    @property
    def failed(self) -> bool:
        return bool(self._failure)

    route = property(lambda self: self.guide.route, doc="the route observed")

    @property
    def map_estimate(self):
        """The last checked map: (ids (n,), means (n, 2), covariances (n, 2, 2)) in the map frame
        (empty before the first reset); the arrays are the observer's, do not modify them."""
        if self._map_means is None:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2))
        return self._map_ids, self._map_means, self._map_covs

    @property
    def by_id(self) -> bool:
        """The estimator's map carries the true ids (known association), so its errors are by id."""
        return self._by_id

    # -- estimator ---------------------------------------------------------------------------
    def _build(self, setup: EpisodeSetup, start_pose) -> Estimator:
        """The estimator of an episode: :func:`lmkf.build` for a name (module docstring)."""
        if self._template is not None:
            return copy.deepcopy(self._template)
        overrides = {}
        if setup.landmark_source == "lidar":
            overrides.update(known_association=False, **lidar_detection_sigmas(setup.noise))
        overrides.update(self._estimator_config)
        seed = None
        if self._estimator_class.uses_rng:
            if "seed" in overrides:              # an explicit seed of the estimator's own draws wins
                seed = overrides.pop("seed")
            elif setup.estimator_seq is not None:
                seed = estimator_seed(setup.estimator_seq)
        return lmkf.build(self.estimator_name, setup.noise, wheelbase_m=float(setup.wheelbase_m),
                          initial_pose=tuple(float(v) for v in np.asarray(start_pose)[:3]),
                          seed=seed, **overrides)

    def check(self, setup: EpisodeSetup) -> None:
        """Build the estimator of ``setup`` once: bad config keywords raise ValueError now."""
        self._build(setup, setup.start_pose)

    @property
    def heading_var_assumed(self) -> float:
        cfg = getattr(self.estimator, "config", None)
        return float(getattr(cfg, "sigma_theta_rad", float("nan"))) ** 2

    # -- the observer API ----------------------------------------------------------------------
    def reset(self, setup: EpisodeSetup, raw: dict, info: dict):
        """A new episode from the reset's raw observation and info: (observation, info)."""
        true_pose = np.asarray(info["true_pose"], dtype=float)
        self._true_landmarks = np.asarray(setup.landmarks, dtype=float).reshape(-1, 2)
        self._dt = float(setup.dt)
        self.guide.set_route(setup.route)
        self.estimator = est = self._build(setup, true_pose)
        self._feeder = Feeder(est)
        cls = type(est)
        # what the estimator is read by, fixed for the episode: (x, y) covariance from
        # estimate_row() when it has one and no heading state (LMKF), and the heading variance
        self._row = None if cls.has_heading_state or not cls.has_estimate_row else est.estimate_row
        self._heading_state = bool(cls.has_heading_state)
        self._map_fixed = bool(cls.map_fixed_in_predict)
        self._by_id = bool(getattr(getattr(est, "config", None), "known_association", True))
        self._heading_var_cfg = self.heading_var_assumed
        self._lm_rmse = 0.0
        self._failure = ""
        self._last_obs = None
        self._map_means = None
        self._map_xy = None
        self._map_covs_t = None
        self.estimator_seconds = 0.0
        self._seen = np.zeros(len(self._true_landmarks), dtype=bool)
        self._mark_seen(info)
        readings = self._readings(raw)
        ms = self._timed_fuse(raw, readings, False)
        self._pending = readings
        return self._observe(readings, info, ms)

    def step(self, raw: dict, info: dict):
        """One step: predict with the interval's odometry, then the step's data: (obs, info)."""
        if info.get("n_detections") != 0:
            self._mark_seen(info)
        readings = (float(raw["speed"][0]), float(raw["steering"][0]), float(raw["heading"][0]))
        ms = 0.0 if self._failure else self._timed_fuse(raw, readings, True)
        self._pending = readings
        return self._observe(readings, info, ms)

    def _timed_fuse(self, raw, readings, predict: bool) -> float:
        """:meth:`_fuse`, a failure kept as the reason; returns the estimator's time (ms)."""
        clock = time.perf_counter
        t0 = clock()
        try:
            self._fuse(raw, readings, predict)
        except EstimatorFailure as exc:
            self._failure = str(exc)
        return 1e3 * (clock() - t0)

    def draw(self, scene, _env=None) -> None:
        """The estimate in a scene (a render callback): the estimated pose (blue) with its
        2-sigma position ellipse and the estimated map (red points with their 2-sigma
        ellipses), above the tree tops so the top-down view shows them."""
        if self.estimator is None or self._last_obs is None:
            return
        z = overlay_height_m()
        px = (_render.marker_scale(_env) if _env is not None else 10.0) / 100.0   # metres per pixel
        pose = self._last_obs["pose"]
        # sizes in pixels at least (default 60 m view, 480 px: 8 px a metre): a landmark dot of
        # radius 3.5 px with a 1 px white rim, ellipses no thinner than 2 px
        for m, c in zip(self._map_means, self._map_covs):
            _render.add_ellipse(scene, m, c, rgba=OVERLAY_MAP_ELLIPSE_RGBA, z=z, min_axis=2.0 * px)
            _render.add_disc(scene, m, max(0.3, 3.5 * px), OVERLAY_MAP_RGBA, z=z + 0.1, rim=1.0 * px)
        # the estimated pose above the true car (its box and nose reach z + 0.83), so it shows on
        # it, in flat layers (the camera looks straight down): its 2-sigma ellipse, a 14 px
        # heading bar, a 5 px dot with a 1.5 px white rim; all below z + 1.5 (lookahead points)
        z_pose = z + 0.9
        _render.add_ellipse(scene, pose[:2], self._last_obs["position_cov"].reshape(2, 2),
                         rgba=OVERLAY_ELLIPSE_RGBA, z=z_pose, min_axis=2.0 * px)
        x, y, th = (float(v) for v in pose[:3])
        r, half = max(0.35, 5.0 * px), 0.5 * max(1.5, 14.0 * px)
        _render.add_box(scene, (x + half * math.cos(th), y + half * math.sin(th)), th, half, 0.35 * r,
                     OVERLAY_POSE_RGBA, z_pose + 0.2, half_height=0.01)
        _render.add_disc(scene, (x, y), r, OVERLAY_POSE_RGBA, z=z_pose + 0.5, rim=1.5 * px)
        if _env is not None:  # a CarSensorsEnv's frame: its legend
            _env.legend.update({"estimate + 2-sigma": OVERLAY_POSE_RGBA, "map + 2-sigma": OVERLAY_MAP_RGBA})

    # -- internals ---------------------------------------------------------------------------
    def _mark_seen(self, info) -> None:
        """True landmarks detected so far (the env's ``true_ids``: with unknown ids, as from the
        lidar, the raw ids are -1), for the landmark RMSE by nearest estimate."""
        n = info.get("n_detections")
        tid = info.get("true_ids")
        if tid is None or n == 0:
            return
        tid = np.asarray(tid)[:n] if n is not None else np.asarray(tid)
        self._seen[tid[(tid >= 0) & (tid < len(self._seen))]] = True

    @staticmethod
    def _readings(raw):
        return (float(raw["speed"][0]), float(raw["steering"][0]), float(raw["heading"][0]))

    def _fuse(self, raw, readings, predict: bool) -> None:
        """The feeding loop's step (module docstring), then the estimate read and checked.

        ``readings`` are the step's (speed, steering, heading) as floats. Reads back the pose,
        its covariance and the map: every step, or only after updates for an estimator whose
        ``map_fixed_in_predict`` capability says predict leaves the map as is.
        """
        est = self.estimator
        epoch = bool(raw["epoch"][0])
        try:
            if predict:
                self._feeder.motion(readings[0], readings[1], self._pending[2], self._dt)  # theta_k
            if epoch:
                mask = raw["det_mask"] > 0
                ids = raw["det_id"][mask].astype(np.int64)
                self._seen[ids[ids >= 0]] = True
                self._feeder.data(readings[2], Detections(raw["det_range"][mask].astype(float),
                                                          raw["det_bearing"][mask].astype(float), ids,
                                                          heading_rad=readings[2]))
            else:
                self._feeder.data(readings[2])
            pose = est.pose     # reading the pose applies the estimator's pending prediction
            if self._row is not None:  # the same (x, y) covariance without the 2x2 array
                _, _, _, pxx, pxy, pyy = self._row()
                cov = (pxx, pxy, pxy, pyy)
            else:
                cov = est.position_cov
            full = est.pose_cov if self._heading_state else None
            read_map = epoch or self._map_means is None or not self._map_fixed
            if read_map:
                lm = (est.landmark_ids, est.landmark_means, est.landmark_covs)
        except Exception as exc:  # an estimator bug must end the episode, not the program
            raise EstimatorFailure(f"{self.estimator_name} raised {type(exc).__name__}: {exc}") from exc
        pose = self._checked_pose(pose, cov, full)
        if read_map:
            self._map_ids, self._map_means, self._map_covs = self._checked_map(*lm)
            self._map_xy = None  # the means as Python floats, listed when first searched
            self._map_covs_t = None  # the covariances transposed and stacked, when first rotated
        if epoch:
            self._lm_rmse = self._landmark_rmse()

    def _checked_pose(self, pose, cov, full):
        """The pose and (x, y) covariance as floats, checked (module docstring)."""
        name = self.estimator_name
        if type(pose) is not np.ndarray or pose.shape != (3,):
            pose = _shaped(name, "pose", pose, (3,))
        pose = pose.tolist()
        if type(cov) is not tuple:
            cov = tuple(_shaped(name, "position_cov", cov, (2, 2)).ravel().tolist())
        # one sum catches any NaN or inf (inf - inf is NaN too)
        if not math.isfinite(sum(pose)):
            raise EstimatorFailure(f"{name} diverged: non-finite pose {pose}")
        bad = _psd2_violation(*cov)
        if bad:
            raise EstimatorFailure(f"{name}.position_cov {bad}: {list(cov)}")
        trace = cov[0] + cov[3]
        if trace > self.max_position_var_m2:
            raise EstimatorFailure(f"{name} diverged: position variance "
                                   f"{trace:.3g} m^2 > {self.max_position_var_m2:.3g}")
        if full is not None:
            self._heading_var = _checked_pose_cov(name, full)
        else:
            self._heading_var = self._heading_var_cfg
        self._pose, self._cov = pose, cov  # Python floats: [x, y, theta], (P_xx, P_xy, P_yx, P_yy)
        return pose

    def _checked_map(self, ids, means, covs):
        """The map (ids (n,), means (n, 2), covariances (n, 2, 2)), checked."""
        name = self.estimator_name
        ids = np.asarray(ids)
        if ids.ndim != 1 or ids.dtype.kind not in "iu":
            raise EstimatorFailure(f"{name}.landmark_ids must be a 1-D integer array, got shape "
                                   f"{ids.shape} dtype {ids.dtype}")
        n = ids.shape[0]
        means = _shaped(name, "landmark_means", means, (n, 2))
        covs = _shaped(name, "landmark_covs", covs, (n, 2, 2))
        if n:   # (the ufuncs and reductions called directly: .sum() and np.any add a Python layer)
            if not math.isfinite(float(_sum(means, None))):
                raise EstimatorFailure(f"{name} diverged: non-finite landmark_means")
            a, b, c, d = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 0], covs[:, 1, 1]
            if not math.isfinite(float(_sum(covs, None))):
                raise EstimatorFailure(f"{name}.landmark_covs is not finite")
            scale = np.maximum(1.0, np.maximum(np.abs(a), np.abs(d)))
            if (np.abs(b - c) > PSD_TOL * np.maximum(scale, np.abs(b))).any():
                raise EstimatorFailure(f"{name}.landmark_covs is not symmetric (landmark "
                                       f"{int(np.argmax(np.abs(b - c)))})")
            lam = 0.5 * (a + d) - np.hypot(0.5 * (a - d), b)
            low = lam < -PSD_TOL * np.maximum(1.0, a + d)
            if low.any():
                j = int(np.flatnonzero(low)[0])
                raise EstimatorFailure(f"{name}.landmark_covs is not positive semi-definite (landmark {j}, "
                                       f"eigenvalue {lam[j]:.3g})")
        return ids, means, covs

    def _landmark_rmse(self) -> float:
        """RMSE of the map: :func:`lmkf.metrics.landmark_errors` (by id with known association,
        else each true landmark matched to its nearest estimate within 5 m). By id it is
        :func:`lmkf.metrics.landmark_rmse_by_id` (the same without the bookkeeping). 0.0 while
        nothing is mapped (no landmark error yet; ``landmarks_mapped`` says 0)."""
        ids, means = self._map_ids, self._map_means
        if len(ids) == 0:
            return 0.0
        if self._by_id:
            return landmark_rmse_by_id(ids, means, self._true_landmarks)
        seen = np.flatnonzero(self._seen)
        return landmark_errors(ids, means, self._true_landmarks, by_id=False, true_ids=seen).rmse_m

    def _observe(self, readings, info, ms):
        true_pose = info["true_pose"]   # the step's info, fresh from the env: its keys added in place
        info["estimator_failed"] = bool(self._failure)
        info["estimator_failure"] = self._failure
        self.estimator_seconds += 1e-3 * ms
        info["estimator_ms"] = float(ms) if self.timing_info else 0.0
        speed, steering, heading = readings
        if self._failure:
            if self._last_obs is None:  # failed at reset: a neutral observation at the start pose
                self._last_obs = self._zero_obs(readings, true_pose)
            obs = {k: v.copy() for k, v in self._last_obs.items()}
            self.observed_pose = tuple(obs["pose"].tolist())
            obs.update(self.guide.observe(*self.observed_pose))
            info.update(position_error_m=float("nan"), landmark_rmse_m=float("nan"),
                        landmarks_mapped=0, nees=float("nan"), waypoint_index=self.guide.index)
            return obs, info

        x, y, th = self._pose
        if not self._heading_state:  # no heading state (LMKF): the compass is the heading estimate
            th = heading
        self.observed_pose = (x, y, th)
        pose = np.array(self.observed_pose)
        pcov = self._cov

        k = self.k_landmarks
        means = self._map_means
        n = means.shape[0]
        if n:
            c, s = math.cos(th), math.sin(th)
            found = self._nearest_plain(x, y, k) if n <= _PLAIN_UP_TO else None
            if found is not None:
                near, d_near = found
            else:
                d = means - pose[:2]
                dist2 = np.einsum("ij,ij->i", d, d)
                near = dist2.argsort(kind="stable")[:k] if n <= max(_PARTITION_FROM, k) else self._nearest(dist2, k)
                d_near = d[near]
            m = len(near)
            rel, rel_cov = self._rotated(near, d_near, np.array((c, -s, s, c)).reshape(2, 2))
        if n >= k:  # k landmarks mapped: the products are the (fresh) keys
            lm, lm_cov, mask = rel, rel_cov, self._all_k.copy()
        else:
            lm, lm_cov, mask = np.zeros(2 * k), np.zeros(4 * k), np.zeros(k)
            if n:
                lm[:2 * m] = rel
                lm_cov[:4 * m] = rel_cov
                mask[:m] = 1.0

        obs = {
            "pose": pose,
            "position_cov": np.array(pcov),
            "heading_var": np.array([self._heading_var]),
            "landmarks": lm,
            "landmarks_cov": lm_cov,
            "landmarks_mask": mask,
            "speed": np.array([speed]),
            "steering": np.array([steering]),
        }
        obs.update(self.guide.observe(x, y, th))
        self._last_obs = obs  # drawn by draw(), copied if the estimator fails next
        ex, ey = x - float(true_pose[0]), y - float(true_pose[1])
        info.update(position_error_m=math.hypot(ex, ey), landmark_rmse_m=self._lm_rmse,
                    landmarks_mapped=int(n), nees=position_nees(ex, ey, pcov),
                    waypoint_index=self.guide.index)
        return obs, info

    def _rotated(self, near, d_near, R):
        """The landmarks ``near`` in the vehicle frame: their offsets ``d_near`` (m, 2) = l - p
        rotated, rows R^T (l - p) = (l - p)^T R, and their covariances R^T C_i R, both flat
        ((2m,), (4m,)): three matrix products in all, not two per landmark.

        The same numbers as ``(d_near @ R).ravel()`` and ``(R.T @ C[near] @ R).ravel()``, bit
        for bit: each entry of these products is one length-2 dot product, which the BLAS gemm
        kernel accumulates in the same order whatever the number of rows (tested against the
        per-landmark form, tests/envs/test_fast_paths.py). First the rows of every C_i^T
        times R (C_i^T R = (R^T C_i)^T, the same two products per entry), from C^T stacked once
        per map read; then the offsets and the rows of the chosen R^T C_i, stacked, times R. A
        single offset row goes alone: numpy takes its vector-matrix product (gemv), which can
        round otherwise.
        """
        ct = self._map_covs_t
        if ct is None:
            covs = self._map_covs
            ct = self._map_covs_t = np.ascontiguousarray(covs.transpose(0, 2, 1)).reshape(-1, 2)
        a = _dot(ct, R).reshape(-1, 2, 2).transpose(0, 2, 1).take(near, axis=0).reshape(-1, 2)  # R^T C_i
        m = d_near.shape[0]
        if m == 1:
            return _dot(d_near, R).ravel(), _dot(a, R).ravel()
        both = _dot(np.concatenate((d_near, a)), R)
        return both[:m].ravel(), both[m:].ravel()

    def _nearest_plain(self, x, y, k):
        """The ``k`` mapped landmarks nearest to (x, y) of a small map, in Python floats: their
        indices (a list, nearest first) and their offsets l - p as an (m, 2) array, or None
        when a squared distance is NaN (then the caller's numpy search decides).

        The same numbers as the numpy search: the offsets are the same float subtractions,
        the squared distances dx * dx + dy * dy are what ``np.einsum("ij,ij->i", d, d)``
        computes (a multiply and an add per term, no fused multiply-add), and Python's sort is
        stable like ``argsort(kind="stable")`` (ties in map order). Only NaN would order
        differently (numpy sorts it last), hence the fallback; a NaN term makes the sum of
        these non-negative terms NaN.
        """
        xy = self._map_xy
        if xy is None:
            xy = self._map_xy = self._map_means.tolist()
        dist2 = [(mx - x) * (mx - x) + (my - y) * (my - y) for mx, my in xy]
        if math.isnan(sum(dist2)):
            return None
        near = sorted(range(len(dist2)), key=dist2.__getitem__)[:k]
        flat = []
        for i in near:
            mx, my = xy[i]
            flat.append(mx - x)
            flat.append(my - y)
        return near, np.array(flat).reshape(len(near), 2)

    @staticmethod
    def _nearest(dist2, k):
        """Indices of the ``k`` smallest ``dist2``, nearest first, ties in index order: exactly
        ``np.argsort(dist2, kind="stable")[:k]``, in O(n) for a large map: first cut to the
        candidates within the k-th smallest distance (``np.argpartition``), which the stable
        sort then orders the same way (they are in index order)."""
        if dist2.shape[0] <= k:
            return dist2.argsort(kind="stable")
        kth = dist2[np.argpartition(dist2, k - 1)[k - 1]]
        cand = np.flatnonzero(dist2 <= kth)
        return cand[dist2[cand].argsort(kind="stable")[:k]]

    def _zero_obs(self, readings, true_pose):
        obs = {k: np.zeros(sp.shape) for k, sp in self.spaces.items()}
        obs["pose"] = np.asarray(true_pose, dtype=np.float64)[:3].copy()
        obs["speed"] = np.array([readings[0]])
        obs["steering"] = np.array([readings[1]])
        return obs


def position_nees(ex: float, ey: float, cov) -> float:
    """NEES e^T P^+ e of a position error on the (x, y) covariance ``cov`` (P_xx, P_xy, P_yx,
    P_yy): :func:`lmkf.metrics.nees_2d`, and 0.0 for a zero error (the known start pose, whose
    covariance is zero: e = 0 lies in the range of any P)."""
    if ex == 0.0 and ey == 0.0:
        return 0.0
    return nees_2d(ex, ey, (cov[0:2], cov[2:4]))


__all__ = ["ESTIMATE_KEYS", "EstimatorFailure", "PSD_TOL", "RAW_KEYS", "SlamObserver", "position_nees"]
