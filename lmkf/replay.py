"""Replay a :class:`~lmkf.log.SensorLog` through an estimator: ``lmkf.replay(log, est, ...)``.

Per control step k, through the one feeding loop :class:`lmkf.feeding.Feeder` (the order of
:mod:`lmkf.estimator`)::

    feeder.data(heading[k], Detections(r, b, ids, heading_rad=heading[k]) on an epoch, else None)
    record est.pose, est.position_cov          # the estimate at t[k]: every datum of step k
                                               # (or est.estimate_row(), if it has one)
    feeder.motion(speed[k], steering[k], heading[k], dt[k])

The recorded estimate of step k is compared with ``log.true_pose[k]``. The log is replayed as
it is: a noise-free recording gets its sensor noise from the simulators' generator first
(:func:`envs.sensor_noise.with_noise`), so the same (log, noise, seed, estimator) gives the
same result bit for bit.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from lmkf_gym.lmkf import metrics as M, trajectory_io
from lmkf_gym.lmkf.estimator import Detections, Estimator
from lmkf_gym.lmkf.feeding import Feeder
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.progress import progress_bar
from lmkf_gym.lmkf.registry import build, estimator_class
from lmkf_gym.lmkf.validation import check_seed


@dataclass
class RunResult:
    """Everything one replay produced.

    Attributes
    ----------
    estimator : registered name (or class name) of the estimator.
    pose : (K, 3) estimated pose per step (after the epoch's update, before the prediction).
    position_cov : (K, 2, 2) covariance of the (x, y) estimate per step.
    true_pose : (K, 3) true pose (NaN rows where unknown).
    position_error : (K,) Euclidean position error (NaN where the truth is unknown).
    nees : (K,) NEES of the (x, y) marginal per step.
    map_ids, map_means, map_covs : the final map.
    metrics : rmse_position_m, max_position_error_m (the paper's "MAE"), rmse_landmarks_m,
        nees_mean, ms_per_step, landmarks (mapped), landmarks_matched, landmarks_unmatched,
        landmarks_spurious; the trajectory errors of :func:`lmkf.metrics.trajectory_metrics`
        (ate_none_m, ate_se2_m, rpe_10m_m, rpe_10m_heading_rad, rpe_frame_m,
        rpe_frame_heading_rad) where the truth is known; with an external reference (GPS):
        rmse_ref_m, max_ref_error_m.
    stats : the estimator's :class:`~lmkf.estimator.EstimatorStats` as a dict.
    runtime_s : wall time of the estimator loop (s).
    seed : the noise seed (None when the log was used as is).
    t : (K,) time of each step (s).
    has_heading_state : whether pose[:, 2] is an estimate (False: LMKF's compass reading).
    smoothed_pose, smoothed_map_means : for a smoother (an estimator with ``batch_solve``,
        e.g. ``isam2``), the batch optimum of the whole run after the last step (K, 3) and its
        map; the metrics then also hold ``batch_rmse_position_m``, ``batch_max_position_error_m``,
        ``batch_rmse_landmarks_m``, ``batch_ate_se2_m`` and ``batch_runtime_s`` (no NEES: the
        batch solve computes no covariance). ``pose`` stays the causal estimate.
    """

    estimator: str
    pose: np.ndarray
    position_cov: np.ndarray
    true_pose: np.ndarray
    position_error: np.ndarray
    nees: np.ndarray
    map_ids: np.ndarray
    map_means: np.ndarray
    map_covs: np.ndarray
    metrics: dict
    stats: dict
    runtime_s: float
    seed: int | None = None
    config: dict = field(default_factory=dict)
    t: np.ndarray | None = None
    has_heading_state: bool | None = None
    smoothed_pose: np.ndarray | None = None
    smoothed_map_means: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(self.pose.shape[0])

    def summary(self) -> dict:
        """Flat dict of floats (metrics, runtime, counters) for JSON or SQLite."""
        out = {k: float(v) for k, v in self.metrics.items()}
        out["runtime_s"] = float(self.runtime_s)
        out["n_steps"] = float(self.n_steps)
        for k, v in self.stats.items():
            out[f"stats_{k}"] = float(v)
        return out

    def write_trajectories(self, directory, stem: str | None = None) -> dict:
        """Write the estimate and the truth as TUM files and the final map as CSV
        (:func:`lmkf.trajectory_io.write_run`) in ``directory`` (checked by
        :func:`lmkf.trajectory_io.prepare_directory`); ``stem`` defaults to
        ``{estimator}_seed{seed}``. Returns {"estimate" | "truth" | "map": path}."""
        d = trajectory_io.prepare_directory(directory, "directory")
        stem = stem or f"{self.estimator}_seed{self.seed if self.seed is not None else 'none'}"
        t = self.t if self.t is not None else np.arange(self.n_steps, dtype=float)
        out = trajectory_io.write_run(d, stem, t=t, pose=self.pose, true_pose=self.true_pose,
                                      map_ids=self.map_ids, map_means=self.map_means,
                                      map_covs=self.map_covs, estimator=self.estimator,
                                      has_heading_state=self.has_heading_state)
        if self.smoothed_pose is not None:
            out["smoothed"] = trajectory_io.write_tum(d / f"{stem}_smoothed.tum", t, self.smoothed_pose, comments=(
                f"{self.estimator}: batch optimum of the whole run (Levenberg-Marquardt after the last step)",))
        return out


def _noise_of(log: SensorLog, noise: NoiseConfig | None) -> NoiseConfig:
    if noise is not None:
        return noise
    for key in ("noise", "recorded_noise"):
        d = log.meta.get(key)
        if isinstance(d, dict):
            return NoiseConfig(**d)
    return NoiseConfig()


def build_estimator(name: str, log: SensorLog, noise: NoiseConfig | None = None,
                    estimator_config: dict | None = None, model_error=None, seed: int | None = None) -> Estimator:
    """The estimator ``name`` configured for ``log``.

    Its FilterConfig assumes the noise of ``noise`` (else the noise recorded in ``log.meta``,
    else :class:`NoiseConfig` defaults), the log's wheelbase and sensor offset, and the true
    initial pose where it is known; ``estimator_config`` overrides any field; ``model_error``
    (a :class:`lmkf.model_error.ModelError`, None: off) adds the measured departure from eq. (1)
    as process noise (:meth:`lmkf.config.FilterConfig.matching`); ``seed`` (the run's noise
    seed) also seeds the estimator's own draws when it has any (``uses_rng``: UnFS).
    """
    p0 = log.true_pose[0]
    if np.all(np.isfinite(p0)):
        initial_pose = tuple(float(v) for v in p0)
    elif "initial_pose" in log.meta:
        initial_pose = tuple(float(v) for v in log.meta["initial_pose"])
    else:
        initial_pose = None
    overrides = dict(estimator_config or {})
    if "seed" in overrides and estimator_class(name).uses_rng:
        seed = overrides.pop("seed")   # an explicit seed of the estimator's own draws wins
    return build(name, _noise_of(log, noise), wheelbase_m=log.wheelbase_m,
                 sensor_offset_m=tuple(log.sensor_offset_m), initial_pose=initial_pose,
                 model_error=model_error, seed=seed, **overrides)


def _reraise_with_step(exc: Exception, k: int, t: float, name: str):
    msg = f"{name} failed at step {k} (t = {t:.3f} s): {exc}"
    try:
        new = type(exc)(msg)
    except Exception:
        exc.add_note(msg)
        raise exc
    raise new from exc


def replay(log: SensorLog, estimator, *, seed: int | None = None, estimator_config: dict | None = None, progress: bool = False,
           landmark_gate_m: float = 5.0, model_error=None) -> RunResult:
    """Run ``estimator`` over ``log`` and compute the metrics of :mod:`lmkf.metrics`.

    Parameters
    ----------
    log : the sensor log, replayed as it is (noise is drawn before, by
        :func:`envs.sensor_noise.with_noise`; the filter assumes the noise the log records).
    estimator : an :class:`~lmkf.estimator.Estimator` instance (used as is, consumed), or a
        registered name (built by :func:`build_estimator`).
    seed : the run's seed (the one the log's noise was drawn with): it seeds the estimator's own
        draws when it has any (``uses_rng``: UnFS) and is stored in the result.
    estimator_config : field overrides when ``estimator`` is a name.
    model_error : None (default), or a :class:`lmkf.model_error.ModelError` added as process
        noise when ``estimator`` is a name (:func:`build_estimator`).
    progress : show a tqdm progress bar over the steps.
    landmark_gate_m : gate of the nearest-estimate landmark matching (unknown ids).

    Errors raised by the estimator propagate, with the step in the message.
    """
    if seed is not None:
        seed = check_seed("replay", seed)
    if isinstance(estimator, str):
        name = estimator
        est = build_estimator(estimator, log, None, estimator_config, model_error, seed=seed)
    elif isinstance(estimator, Estimator):
        if estimator_config or model_error is not None:
            raise ValueError("replay: estimator_config and model_error apply only when the estimator is "
                             "given by name")
        est = estimator
        name = getattr(est, "name", type(est).__name__)
    else:
        raise TypeError(f"estimator must be a name or an Estimator, got {type(estimator).__name__}")

    K = log.n_steps
    pose = np.empty((K, 3))
    cov = np.empty((K, 2, 2))
    epoch_of = np.full(K, -1, dtype=np.int64)
    epoch_of[log.obs_steps] = np.arange(log.obs_steps.shape[0])
    epoch_of = epoch_of.tolist()
    slices = log._epoch_slices
    speed, steer, head, dts, ts = (log.speed.tolist(), log.steering.tolist(), log.heading.tolist(),
                                   log.dt.tolist(), log.t.tolist())
    det_r, det_b, det_i = log.det_range, log.det_bearing, log.det_id
    steps = range(K)
    if progress:
        steps = progress_bar(steps, desc=f"replay {name}", unit="step", leave=False)
    feeder = Feeder(est)
    data, motion = feeder.data, feeder.motion
    row = est.estimate_row if est.has_estimate_row else None   # allocation-free recording
    rows = []
    record = rows.append
    slices = slices.tolist()
    k = 0
    t0 = time.perf_counter()
    try:
        for k in steps:
            j = epoch_of[k]
            if j >= 0:
                a, b = slices[j]
                data(head[k], Detections(det_r[a:b], det_b[a:b], det_i[a:b], head[k]))
            else:
                data(head[k])
            if row is not None:
                record(row())
            else:
                pose[k] = est.pose
                cov[k] = est.position_cov
            motion(speed[k], steer[k], head[k], dts[k])
    except Exception as exc:  # noqa: BLE001 - re-raised with the step
        _reraise_with_step(exc, k, ts[k], name)
    if row is not None:
        arr = np.array(rows, dtype=float).reshape(K, 6)
        pose[:] = arr[:, 0:3]
        cov[:, 0, 0] = arr[:, 3]
        cov[:, 0, 1] = cov[:, 1, 0] = arr[:, 4]
        cov[:, 1, 1] = arr[:, 5]
    runtime = time.perf_counter() - t0

    true_pose = log.true_pose
    err_xy = pose[:, :2] - true_pose[:, :2]
    err = np.hypot(err_xy[:, 0], err_xy[:, 1])
    eps = M.nees(err_xy, cov)
    ids, means, covs = est.landmark_ids, est.landmark_means, est.landmark_covs
    cfg = getattr(est, "config", None)
    by_id = bool(getattr(cfg, "known_association", True)) and bool(np.all(ids >= 0))
    seen = log.det_id[log.det_id >= 0]
    lm = (M.landmark_errors(ids, means, log.landmarks, by_id=by_id, gate_m=landmark_gate_m,
                            true_ids=np.unique(seen))
          if log.landmarks.shape[0] else M.LandmarkMatch(float("nan"), 0, 0, int(ids.shape[0])))
    finite_eps = eps[~np.isnan(eps)]   # inf (singular covariance, nonzero error) is kept
    metrics = dict(
        rmse_position_m=M.rmse(err), max_position_error_m=M.max_abs_error(err),
        rmse_landmarks_m=lm.rmse_m,
        nees_mean=float(finite_eps.mean()) if finite_eps.size else float("nan"),
        ms_per_step=1e3 * runtime / K, landmarks=int(ids.shape[0]),
        landmarks_matched=lm.matched, landmarks_unmatched=lm.unmatched_true,
        landmarks_spurious=lm.spurious)
    if np.any(np.all(np.isfinite(true_pose), axis=1)):
        metrics.update(M.trajectory_metrics(pose, true_pose))
    if log.ref_step.shape[0]:
        ref_err = M.position_errors(pose[log.ref_step], log.ref_xy)
        metrics["rmse_ref_m"] = M.rmse(ref_err)
        metrics["max_ref_error_m"] = M.max_abs_error(ref_err)
    smoothed = smoothed_map = None
    if est.is_smoother:
        t1 = time.perf_counter()
        smoothed, s_ids, smoothed_map = est.batch_solve()
        smoothed = smoothed[:K]
        metrics["batch_runtime_s"] = time.perf_counter() - t1
        s_err = M.position_errors(smoothed, true_pose)
        s_lm = (M.landmark_errors(s_ids, smoothed_map, log.landmarks, by_id=by_id, gate_m=landmark_gate_m,
                                  true_ids=np.unique(seen)).rmse_m if log.landmarks.shape[0] else float("nan"))
        metrics.update(batch_rmse_position_m=M.rmse(s_err), batch_max_position_error_m=M.max_abs_error(s_err),
                       batch_rmse_landmarks_m=s_lm)
        if np.any(np.all(np.isfinite(true_pose), axis=1)):
            metrics["batch_ate_se2_m"] = M.trajectory_metrics(smoothed, true_pose)["ate_se2_m"]
        if log.ref_step.shape[0]:
            ref_err = M.position_errors(smoothed[log.ref_step], log.ref_xy)
            metrics["batch_rmse_ref_m"] = M.rmse(ref_err)
    config = {}
    if cfg is not None and hasattr(cfg, "__dataclass_fields__"):
        config = json.loads(json.dumps({f: getattr(cfg, f) for f in cfg.__dataclass_fields__},
                                       default=list))
    return RunResult(estimator=name, pose=pose, position_cov=cov, true_pose=true_pose.copy(),
                     position_error=err, nees=eps, map_ids=ids, map_means=means, map_covs=covs,
                     metrics=metrics, stats=est.stats.as_dict(), runtime_s=runtime,
                     seed=None if seed is None else int(seed), config=config,
                     t=log.t.copy(), has_heading_state=bool(est.has_heading_state),
                     smoothed_pose=smoothed, smoothed_map_means=smoothed_map)
