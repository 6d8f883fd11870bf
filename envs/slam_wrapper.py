"""The SLAM wrapper: run an estimator on a sensor env and observe its estimate instead.

:class:`SlamEstimate` feeds the raw readings of ``LMKF/CarSensors-v0`` (or an env built on it)
to a SLAM estimator of :data:`lmkf.ESTIMATORS` at every control step and gives the *estimate*
as observation keys; :class:`SlamObservation` is the Gymnasium wrapper that observes it (plus
the route keys of :class:`envs.route.RouteGuide` on the estimated pose), and
``LMKF/CarSlamNav-v0`` (:class:`envs.car_nav.CarSlamNavEnv`) the navigation env built on it.
An agent acting on it drives on what the filter believes, as a real robot would.

Call order (the same as :func:`lmkf.replay` over a sensor log, Algorithm 1 of the paper: data
update, then prediction). The raw observation o_k carries the compass theta_k at t_k, on an
observation epoch the detections z_k, and the odometry (mean speed v, mean steering G) of the
interval [t_{k-1}, t_k] that just ended. A log applies the odometry of [t_k, t_{k+1}] with
theta_k to go from step k to k + 1, so the wrapper does::

    reset:  build the estimator (initial pose = the true start pose), then
            if o_0 is an epoch: update(Detections(z_0, heading_rad=theta_0))
    step k: action -> env -> o_{k+1}
            predict(Control(v, G from o_{k+1}, theta_k from o_k), dt)
            if o_{k+1} is an epoch: update(Detections(z_{k+1}, heading_rad=theta_{k+1}))

and the observation returned with o_{k+1} is the posterior at t_{k+1}.
"""

from __future__ import annotations

import copy
import math
import time

import gymnasium as gym
import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator
from lmkf_gym.lmkf.metrics import landmark_errors, landmark_rmse_by_id, nees_2d
from lmkf_gym.lmkf.perception import lidar_detection_sigmas

from lmkf_gym.envs.route import Route, RouteGuide

#: maps of more landmarks than this are cut by np.argpartition before the sort (below, one
#: stable argsort is faster: 2 us at 100 landmarks, 11 us at 500, against 7 us cut first)
_PARTITION_FROM = 400
#: maps of at most this many landmarks are searched in Python floats (SlamEstimate._nearest_plain):
#: fewer numpy calls, each of which costs more inside the env loop than its own arithmetic
_PLAIN_UP_TO = 16

OVERLAY_POSE_RGBA = (0.0, 0.12, 0.75, 1.0)
OVERLAY_ELLIPSE_RGBA = (0.1, 0.3, 1.0, 0.4)
OVERLAY_MAP_RGBA = (0.9, 0.1, 0.1, 1.0)
OVERLAY_MAP_ELLIPSE_RGBA = (0.9, 0.1, 0.1, 0.5)

#: the observation keys of :class:`SlamEstimate` (the estimate; the route keys come from
#: :class:`envs.route.RouteGuide`)
ESTIMATE_KEYS = ("pose", "position_cov", "heading_var", "landmarks", "landmarks_cov", "landmarks_mask",
                 "speed", "steering")

#: keys of the raw CarSensors observation the wrapper reads
RAW_KEYS = ("speed", "steering", "heading", "det_range", "det_bearing", "det_id", "det_mask", "epoch")


def overlay_height_m() -> float:
    """Height of the estimate markers: above the tree tops (trunk and canopy of models.world)."""
    from lmkf_gym.models import world

    return float(world.TREE_HEIGHT_M + getattr(world, "CANOPY_RADIUS_M", 0.0) + 0.3)


class EstimatorFailure(RuntimeError):
    """The estimator raised or diverged; the episode is truncated with the reason."""


class SlamEstimate:
    """An estimator run on an env's raw readings; its estimate as observation keys.

    Parameters
    ----------
    base : the raw env (``env.unwrapped``): exposes ``scenario``, ``noise``, ``dt`` and
        ``wheelbase_m`` (read again at every :meth:`start`, so a new world per reset works).
    estimator : a name of :data:`lmkf.ESTIMATORS` (built at every start from the env's noise,
        wheelbase and true start pose: ``FilterConfig.matching(noise, wheelbase_m=...,
        initial_pose=..., **estimator_config)``), or an :class:`lmkf.Estimator` object (deep-copied
        at every start, so each episode starts from the object as given; its configuration is
        the caller's).
    k_landmarks : how many of the nearest estimated landmarks are observed (padded with a mask).
    max_position_var_m2 : the estimate counts as diverged when the trace of its position
        covariance exceeds this (m^2), or when any pose or covariance entry is not finite.
    timing_info : put the estimator's wall time of the step in ``info["estimator_ms"]`` (off by
        default: wall time differs between runs of the same seed, and ``check_env`` compares
        infos). Off, ``info["estimator_ms"]`` is 0.0; the time is always summed in
        :attr:`estimator_seconds`.
    **estimator_config : fields of the estimator's config class (e.g. ``use_steering=False``,
        ``n_particles=5``, ``known_association=False``); they override the matched noise.
        With an env whose ``landmark_source`` is ``"lidar"`` the defaults are
        ``known_association=False`` and the detection noise measured for the tree extractor
        (:func:`lmkf.perception.lidar_detection_sigmas`), not the oracle's sigma_r/sigma_phi.

    Keys (:data:`ESTIMATE_KEYS`, 1-D float64, fresh arrays every step; matrices row-major:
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
    ============== ========= ===================================================================

    Info (added to the env's): ``position_error_m`` (|estimated - true (x, y)|),
    ``landmark_rmse_m`` (RMSE of the mapped landmarks against the truth, by id; NaN before the
    first), ``landmarks_mapped``, ``nees`` (position NEES e^T P^-1 e on the (x, y) marginal),
    ``estimator_ms``, ``estimator_failed`` and ``estimator_failure`` (the reason, "" when fine).
    After a failure (:attr:`failed`) the keys stay at the last good estimate.
    """

    def __init__(self, base, estimator="lmkf", *, k_landmarks: int = 8,
                 max_position_var_m2: float = 1e6, timing_info: bool = False, **estimator_config):
        for attr in ("scenario", "noise", "dt", "wheelbase_m"):
            if not hasattr(base, attr):
                raise ValueError(f"SlamObservation needs an env exposing unwrapped.{attr} "
                                 f"(LMKF/CarSensors-v0 or an env built on it), got {base!r}")
        if isinstance(k_landmarks, bool) or int(k_landmarks) < 1:
            raise ValueError(f"SlamObservation.k_landmarks must be >= 1, got {k_landmarks!r}")
        if not max_position_var_m2 > 0:
            raise ValueError(f"SlamObservation.max_position_var_m2 must be > 0, got {max_position_var_m2!r}")
        self.base = base
        self.k_landmarks = int(k_landmarks)
        self.max_position_var_m2 = float(max_position_var_m2)
        self.timing_info = bool(timing_info)
        self.estimator_seconds = 0.0  # wall time in the estimator this episode
        self._estimator_config = dict(estimator_config)
        self._seed_rng = None  # the estimator's own seeds (reset(seed=...)), see _new_estimator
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
        self._dt = float(base.dt)
        self.estimator: Estimator | None = None
        self.observed_pose = None  # obs["pose"] of the last step as floats (x, y, theta)
        self._all_k = np.ones(self.k_landmarks)
        self._last_obs = None
        self._failure = ""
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
        }

    @property
    def failed(self) -> bool:
        return bool(self._failure)

    # -- estimator ---------------------------------------------------------------------------
    def _config(self, start_pose, **extra) -> FilterConfig:
        base = self.base
        fields = dict(wheelbase_m=float(base.wheelbase_m),
                      initial_pose=tuple(float(v) for v in np.asarray(start_pose)[:3]))
        if getattr(base, "landmark_source", "oracle") == "lidar":
            fields.update(known_association=False, **lidar_detection_sigmas(base.noise))
        fields.update(self._estimator_config)
        fields.update(extra)
        return self._estimator_class.config_class.matching(base.noise, **fields)

    def _new_estimator(self, start_pose, seed=None) -> Estimator:
        """A fresh estimator for an episode. An estimator with random draws of its own (a
        config field ``seed``: ``unfs``) gets one derived from ``reset(seed=...)`` unless
        ``estimator_config`` fixes it, so the same reset seed gives the same episode and
        different seeds different particle draws; later resets without a seed draw the next
        seed from that sequence (as Gymnasium's ``np_random``)."""
        if self._template is not None:
            return copy.deepcopy(self._template)
        if self._estimator_class.uses_rng and "seed" not in self._estimator_config:
            if seed is not None or self._seed_rng is None:
                self._seed_rng = np.random.default_rng(seed)
            return self._estimator_class(self._config(start_pose, seed=int(self._seed_rng.integers(2 ** 31))))
        return self._estimator_class(self._config(start_pose))

    @property
    def heading_var_assumed(self) -> float:
        cfg = getattr(self.estimator, "config", None)
        return float(getattr(cfg, "sigma_theta_rad", float("nan"))) ** 2

    # -- feeding -----------------------------------------------------------------------------
    def start(self, raw, info, seed=None):
        """A new episode from the reset's raw observation and info: (estimate keys, info)."""
        base = self.base
        true_pose = np.asarray(info["true_pose"], dtype=float)
        self._true_landmarks = np.asarray(base.scenario.landmarks, dtype=float).reshape(-1, 2)
        self.estimator = est = self._new_estimator(true_pose, seed)
        # what the estimator is read by, fixed for the episode: (x, y) covariance from
        # estimate_row() when it has one and no heading state (LMKF), and the heading variance
        self._row = None if est.has_heading_state else getattr(est, "estimate_row", None)
        self._heading_state = bool(est.has_heading_state)
        self._heading_var_cfg = self.heading_var_assumed
        self._lm_rmse = float("nan")
        self._failure = ""
        self._last_obs = None
        self._map_means = None
        self._map_xy = None

        self.estimator_seconds = 0.0
        self._seen = np.zeros(len(self._true_landmarks), dtype=bool)
        self._mark_seen(info)
        readings = self._readings(raw)
        t0 = time.perf_counter()
        try:
            self._fuse(raw, readings, predict=False)
        except EstimatorFailure as exc:
            self._failure = str(exc)
        ms = 1e3 * (time.perf_counter() - t0)
        self._pending = readings
        return self._observe(readings, info, ms)

    def advance(self, raw, info):
        """One step: predict with the interval's odometry, update on an epoch: (keys, info)."""
        self._mark_seen(info)
        readings = self._readings(raw)
        ms = 0.0
        if not self._failure:
            t0 = time.perf_counter()
            try:
                self._fuse(raw, readings, predict=True)
            except EstimatorFailure as exc:
                self._failure = str(exc)
            ms = 1e3 * (time.perf_counter() - t0)
        self._pending = readings
        return self._observe(readings, info, ms)

    def draw(self, scene, _env=None) -> None:
        """The estimate in a scene (a render callback): the estimated pose (blue) with its
        2-sigma position ellipse and the estimated map (red points with their 2-sigma
        ellipses), above the tree tops so the top-down view shows them."""
        from lmkf_gym.envs import render as draw

        if self.estimator is None or self._last_obs is None:
            return
        z = overlay_height_m()
        px = (draw.marker_scale(_env) if _env is not None else 10.0) / 100.0   # metres per pixel
        pose = self._last_obs["pose"]
        # sizes in pixels at least (default 60 m view, 480 px: 8 px a metre): a landmark dot of
        # radius 3.5 px with a 1 px white rim, ellipses no thinner than 2 px
        for m, c in zip(self._map_means, self._map_covs):
            draw.add_ellipse(scene, m, c, rgba=OVERLAY_MAP_ELLIPSE_RGBA, z=z, min_axis=2.0 * px)
            draw.add_disc(scene, m, max(0.3, 3.5 * px), OVERLAY_MAP_RGBA, z=z + 0.1, rim=1.0 * px)
        # the estimated pose above the true car (its box and nose reach z + 0.83), so it shows on
        # it, in flat layers (the camera looks straight down): its 2-sigma ellipse, a 14 px
        # heading bar, a 5 px dot with a 1.5 px white rim; all below z + 1.5 (lookahead points)
        z_pose = z + 0.9
        draw.add_ellipse(scene, pose[:2], self._last_obs["position_cov"].reshape(2, 2),
                         rgba=OVERLAY_ELLIPSE_RGBA, z=z_pose, min_axis=2.0 * px)
        x, y, th = (float(v) for v in pose[:3])
        r, half = max(0.35, 5.0 * px), 0.5 * max(1.5, 14.0 * px)
        draw.add_box(scene, (x + half * math.cos(th), y + half * math.sin(th)), th, half, 0.35 * r,
                     OVERLAY_POSE_RGBA, z_pose + 0.2, half_height=0.01)
        draw.add_disc(scene, (x, y), r, OVERLAY_POSE_RGBA, z=z_pose + 0.5, rim=1.5 * px)
        legend = getattr(_env, "legend", None)
        if legend is not None:
            legend.update({"estimate + 2-sigma": OVERLAY_POSE_RGBA, "map + 2-sigma": OVERLAY_MAP_RGBA})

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

    def _fuse(self, raw, readings, *, predict: bool) -> None:
        """predict(previous readings) then update(this epoch), guarded against failures.

        ``readings`` are the step's (speed, steering, heading) as floats. Reads back the pose,
        its covariance and the map: every step, or only after updates for an estimator whose
        ``map_fixed_in_predict`` capability says predict leaves the map as is.
        """
        est = self.estimator
        epoch = bool(raw["epoch"][0])
        try:
            if predict:
                theta = self._pending[2]  # compass at the start of the interval
                est.predict(Control(readings[0], readings[1], theta), self._dt)
            if epoch:
                mask = raw["det_mask"] > 0
                ids = raw["det_id"][mask].astype(np.int64)
                self._seen[ids[ids >= 0]] = True
                est.update(Detections(raw["det_range"][mask].astype(float),
                                      raw["det_bearing"][mask].astype(float), ids,
                                      heading_rad=readings[2]))
            pose = est.pose.tolist()  # reading the pose applies the estimator's pending prediction
            if self._row is not None:  # the same (x, y) covariance without the 2x2 array
                _, _, _, pxx, pxy, pyy = self._row()
                cov = (pxx, pxy, pxy, pyy)
            else:
                cov = tuple(est.position_cov.ravel().tolist())
            full = est.pose_cov if self._heading_state else None
            if epoch or self._map_means is None or not est.map_fixed_in_predict:
                self._map_ids = est.landmark_ids
                self._map_means = est.landmark_means
                self._map_covs = est.landmark_covs
                self._map_xy = None  # the means as Python floats, listed when first searched
        except Exception as exc:  # an estimator bug must end the episode, not the program
            raise EstimatorFailure(f"{self.estimator_name} raised {type(exc).__name__}: {exc}") from exc
        # one sum catches any NaN or inf (inf - inf is NaN too)
        if not math.isfinite(sum(pose) + sum(cov)):
            raise EstimatorFailure(f"{self.estimator_name} diverged: non-finite pose or covariance")
        trace = cov[0] + cov[3]
        if trace > self.max_position_var_m2:
            raise EstimatorFailure(f"{self.estimator_name} diverged: position variance "
                                   f"{trace:.3g} m^2 > {self.max_position_var_m2:.3g}")
        self._pose, self._cov = pose, cov  # Python floats: [x, y, theta], (P_xx, P_xy, P_yx, P_yy)
        self._heading_var = float(full[2, 2]) if full is not None else self._heading_var_cfg
        if epoch:
            if not math.isfinite(float(self._map_means.sum())):
                raise EstimatorFailure(f"{self.estimator_name} diverged: non-finite landmark estimate")
            self._lm_rmse = self._landmark_rmse(est)

    def _landmark_rmse(self, est) -> float:
        """RMSE of the map: :func:`lmkf.metrics.landmark_errors` (by id with known association,
        else each true landmark matched to its nearest estimate within 5 m). By id it is
        :func:`lmkf.metrics.landmark_rmse_by_id` (the same without the bookkeeping)."""
        ids, means = self._map_ids, self._map_means
        if len(ids) == 0:
            return float("nan")
        by_id = bool(getattr(getattr(est, "config", None), "known_association", True))
        if by_id:
            return landmark_rmse_by_id(ids, means, self._true_landmarks)
        seen = np.flatnonzero(self._seen)
        return landmark_errors(ids, means, self._true_landmarks, by_id=False, true_ids=seen).rmse_m

    def _observe(self, readings, info, ms):
        info = dict(info)
        true_pose = info["true_pose"]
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
            info.update(position_error_m=float("nan"), landmark_rmse_m=float("nan"),
                        landmarks_mapped=0, nees=float("nan"))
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
            R = np.array([[c, -s], [s, c]])
            rel = (d_near @ R).ravel()                                         # rows R^T (l - p)
            rel_cov = (R.T @ self._map_covs[near] @ R).ravel()                 # R^T C R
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
        self._last_obs = obs  # drawn by draw(), copied if the estimator fails next
        ex, ey = x - float(true_pose[0]), y - float(true_pose[1])
        info.update(position_error_m=math.hypot(ex, ey), landmark_rmse_m=self._lm_rmse,
                    landmarks_mapped=int(n), nees=nees_2d(ex, ey, (pcov[0:2], pcov[2:4])))
        return obs, info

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
        if self._map_xy is None:
            self._map_xy = self._map_means.tolist()
        d = [(mx - x, my - y) for mx, my in self._map_xy]
        dist2 = [dx * dx + dy * dy for dx, dy in d]
        if math.isnan(sum(dist2)):
            return None
        near = sorted(range(len(d)), key=dist2.__getitem__)[:k]
        return near, np.array([d[i] for i in near])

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


class SlamObservation(gym.Wrapper):
    """Observe a SLAM estimate of the car instead of its raw sensors (a Gymnasium wrapper).

    Parameters
    ----------
    env : an env with the raw CarSensors observation (``LMKF/CarSensors-v0``, ``LMKF/CarNav-v0``).
        Its ``unwrapped`` must expose ``scenario``, ``noise``, ``dt`` and ``wheelbase_m``; a
        ``route`` attribute (a :class:`envs.route.Route`), when present, is the route whose
        waypoints are observed (else the scenario's waypoints); both are read at every reset.
    estimator, k_landmarks, max_position_var_m2, timing_info, **estimator_config :
        as :class:`SlamEstimate`.
    at_waypoint_m, at_goal_m : Bailey's switching distances of the current waypoint on the
        *estimated* position (:class:`envs.route.RouteGuide`; ``at_goal_m`` defaults to
        ``at_waypoint_m``; a larger ``at_waypoint_m`` acts as a lookahead).

    Observation: a flat ``Dict`` of the :class:`SlamEstimate` keys and the
    :class:`envs.route.RouteGuide` keys on the estimated pose (``waypoint``, ``waypoints``,
    ``goal``, ``route_done``). A failing estimator truncates the episode; the observation is
    then the last good one. ``info["waypoint_index"]`` is the current waypoint.
    """

    def __init__(self, env: gym.Env, estimator="lmkf", *, k_landmarks: int = 8,
                 at_waypoint_m: float = 1.0, at_goal_m: float | None = None,
                 max_position_var_m2: float = 1e6, timing_info: bool = False, **estimator_config):
        super().__init__(env)
        self.slam = SlamEstimate(env.unwrapped, estimator, k_landmarks=k_landmarks,
                                 max_position_var_m2=max_position_var_m2, timing_info=timing_info,
                                 **estimator_config)
        self.guide = RouteGuide(self._route(), at_waypoint_m, at_goal_m)
        self.at_waypoint_m, self.at_goal_m = self.guide.at_waypoint_m, self.guide.at_goal_m
        self.k_landmarks = self.slam.k_landmarks
        self.estimator_name = self.slam.estimator_name
        self.observation_space = gym.spaces.Dict({**self.slam.spaces, **RouteGuide.spaces()})
        self._overlay_registered = False

    def _route(self) -> Route:
        base = self.env.unwrapped
        route = getattr(base, "route", None)
        return route if isinstance(route, Route) else Route(base.scenario.waypoints)

    estimator = property(lambda self: self.slam.estimator, doc="the live estimator")
    estimator_seconds = property(lambda self: self.slam.estimator_seconds)
    route = property(lambda self: self.guide.route)

    def reset(self, *, seed=None, options=None):
        raw, info = self.env.reset(seed=seed, options=options)
        if self.guide.route is not self._route():
            self.guide.set_route(self._route())
        self.guide.reset()
        obs, info = self.slam.start(raw, info, seed)
        return self._guided(obs, info)

    def step(self, action):
        raw, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self.slam.advance(raw, info)
        obs, info = self._guided(obs, info)
        return obs, reward, terminated, truncated or self.slam.failed, info

    def _guided(self, obs, info):
        obs.update(self.guide.observe(*self.slam.observed_pose))
        info["waypoint_index"] = self.guide.index
        return obs, info

    def render(self):
        """The env's frame with the estimate drawn in (:meth:`SlamEstimate.draw`)."""
        add_callback = getattr(self.env.unwrapped, "add_render_callback", None)
        if add_callback is not None and not self._overlay_registered:
            add_callback(self.slam.draw)
            self._overlay_registered = True
        return self.env.render()
