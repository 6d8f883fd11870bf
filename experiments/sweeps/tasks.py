"""One task of a sweep: (log, noise configuration, estimator, seed) -> one row of metrics.

A task replays a recorded log through one estimator (``lmkf.replay``), with the noise of
``NoiseConfig`` drawn from ``seed`` (:func:`envs.sensor_noise.with_noise`): the same log,
configuration and seed give every estimator the same noisy data (paired runs). The filter
assumes the true noise (``FilterConfig.matching(noise)``), the log's wheelbase and sensor
offset, and the true initial pose (the map frame, as in Bailey's simulator).

Estimator names are those of ``lmkf.ESTIMATORS`` (``lmkf_nosteer``, the paper's LMKF with G
ignored, is a registered estimator); by default a sweep runs every estimator that builds a map
(:func:`lmkf.registry.slam_estimators`). An estimator with random draws of its own
(``uses_rng``: UnFS) is seeded with the run's seed, so its draws vary with the run as the noise
does.

Workers run several tasks on one log (:func:`experiments.sweeps.worker.run_chunk`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.navigation.episode import episode_metrics, run_episode
from lmkf_gym.lmkf import registry, trajectory_io as T
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.lmkf.registry import estimator_class
from lmkf_gym.lmkf.replay import replay

TASK_KINDS = ("replay", "synthetic")


# -- configurations ------------------------------------------------------------------------
def config_record(log_key, digest: str, n_steps: int, noise: NoiseConfig) -> dict:
    """The columns of the ``configs`` table (and what the configuration hash is taken of)."""
    return dict(
        scenario=log_key.scenario, speed_mps=float(log_key.speed_mps), wheelbase_m=float(log_key.wheelbase_m),
        log_source=log_key.source, log_digest=digest, n_steps=int(n_steps),
        sigma_v_mps=noise.sigma_v_mps, sigma_G_deg=round(math.degrees(noise.sigma_G_rad), 9),
        sigma_theta_deg=round(math.degrees(noise.sigma_theta_rad), 9), sigma_r_m=noise.sigma_r_m,
        sigma_phi_deg=round(math.degrees(noise.sigma_phi_rad), 9),
        compass_bias_deg=round(math.degrees(noise.compass_bias_rad), 9),
        hard_iron_x=noise.hard_iron[0], hard_iron_y=noise.hard_iron[1], p_miss=noise.p_miss,
        clutter_per_epoch=noise.clutter_per_epoch, noise=noise.to_dict())


def with_perception_mode(record: dict, landmarks: str = "oracle", known_association: bool = True) -> dict:
    """``record`` of a cell whose perception is not the default (oracle, known ids): its
    ``log_source`` becomes ``<source>/<landmarks>[-unknown-ids]`` (e.g.
    ``mujoco/lidar-unknown-ids``, ``nav/oracle-unknown-ids``), so it hashes apart from the
    default cell on the same log and noise, and it gets ``landmarks`` and ``known_association``
    keys (config_json). A default cell's record is returned unchanged (its hash as before)."""
    if (landmarks, bool(known_association)) == ("oracle", True):
        return record
    source = f"{record['log_source']}/{landmarks}" + ("" if known_association else "-unknown-ids")
    return dict(record, log_source=source, landmarks=landmarks, known_association=bool(known_association))


def config_hash(record: dict) -> str:
    """Hash (16 hex digits) of a configuration: the log (by content digest) and the noise.

    A scenario file enters by its file name only, not by where it lies: its contents are in the
    log digest (a replay's recording; a nav cell's digest carries the file's own digest), so the
    same file in another checkout is the same configuration and a changed file another one."""
    # the lidar fields enter the hash only when they differ from their defaults, so the hashes
    # of configurations stored before NoiseConfig had them stay the same
    defaults = {f.name: f.default for f in dataclasses.fields(NoiseConfig) if f.name.startswith("lidar_")}
    noise = {k: v for k, v in record["noise"].items() if not (k in defaults and v == defaults[k])}
    scenario = str(record["scenario"])
    if scenario.endswith(".json"):
        scenario = os.path.basename(scenario)
    ident = dict(log=[record["log_source"], scenario, record["speed_mps"], record["wheelbase_m"],
                      record["log_digest"]], noise=noise)
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One run: configuration (hash and noise), estimator name, seed, whether to keep the curve."""

    config_hash: str
    noise: NoiseConfig
    estimator: str
    seed: int
    curve: bool = False
    nees_curve: bool = False  # also keep the per-step NEES of the (x, y) estimate
    kind: str = "replay"  # or "nav": a closed-loop episode, no log
    scenario: str = ""  # nav only
    speed_mps: float = 0.0  # nav only
    route_length_m: float = 0.0  # nav only
    landmarks: str = "oracle"  # or "lidar" (experiments.sweeps.perception_cells)
    known_association: bool = True

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.config_hash, self.estimator, int(self.seed))


# -- estimators ----------------------------------------------------------------------------
_VERSIONS: dict[str, str] = {}


def estimator_sources(name: str) -> tuple[str, ...]:
    """The lmkf modules (file stems, sorted) an estimator runs: its module, the lmkf modules they
    import at their top (``from lmkf_gym.lmkf.X import`` or ``from lmkf_gym.lmkf import X``),
    transitively, and the replay and metrics."""
    pkg = Path(registry.__file__).resolve().parent
    todo = [estimator_class(name).__module__.rsplit(".", 1)[-1], "replay", "metrics"]
    seen: set[str] = set()
    while todo:
        mod = todo.pop()
        f = pkg / f"{mod}.py"
        if mod in seen or not f.exists():
            continue
        seen.add(mod)
        text = f.read_text()
        todo += re.findall(r"^from lmkf_gym\.lmkf\.(\w+) import", text, flags=re.M)
        for names in re.findall(r"^from lmkf_gym\.lmkf import ([\w, ]+)", text, flags=re.M):
            todo += [n.split(" as ")[0].strip() for n in names.split(",")]
    return tuple(sorted(seen))


def estimator_version(name: str) -> str:
    """Hash (12 hex digits) of the source of :func:`estimator_sources`. Stored with every row, so
    a report can tell results of changed code from current ones."""
    if name not in _VERSIONS:
        pkg = Path(registry.__file__).resolve().parent
        h = hashlib.sha256()
        for mod in estimator_sources(name):
            h.update(mod.encode() + (pkg / f"{mod}.py").read_bytes())
        _VERSIONS[name] = h.hexdigest()[:12]
    return _VERSIONS[name]


def run_spec(task: "Task") -> tuple[str, dict]:
    """(registered estimator, config overrides) of one closed-loop run: the run's seed for an
    estimator with random draws of its own (``uses_rng``), so those draws vary with the run."""
    if estimator_class(task.estimator).uses_rng:
        return task.estimator, {"seed": int(task.seed)}
    return task.estimator, {}


# -- task functions ------------------------------------------------------------------------
def _trajectory_stem(task: Task, trajectories, trajectory_seed_below):
    """The file stem of a run whose trajectories are asked for, else None."""
    if not trajectories or (trajectory_seed_below is not None and int(task.seed) >= trajectory_seed_below):
        return None
    return f"{task.config_hash}_{task.estimator}_seed{int(task.seed)}"


def replay_task(log, task: Task, *, trajectories=None, trajectory_seed_below=None) -> dict:
    """Replay ``log`` through ``task.estimator`` with the task's noise and seed (a row); with
    ``trajectories`` (a directory) also write the run's TUM files and map
    (:meth:`lmkf.replay.RunResult.write_trajectories`) for seeds below ``trajectory_seed_below``."""
    # deferred: the envs package loads gymnasium and mujoco, kept out of the command's parser
    from lmkf_gym.envs.sensor_noise import with_noise
    t0 = time.perf_counter()
    # replay builds the filter with FilterConfig.matching(noise), the log's wheelbase and
    # sensor offset, the true initial pose and (uses_rng) the run's seed (lmkf.registry.build)
    result = replay(with_noise(log, task.noise, int(task.seed)), task.estimator, seed=int(task.seed))
    runtime = time.perf_counter() - t0
    return replay_row(log, task, result, dict(result.summary()), runtime, trajectories=trajectories,
                      trajectory_seed_below=trajectory_seed_below)


def replay_row(log, task: Task, result, metrics: dict, runtime_s: float, *, trajectories=None,
               trajectory_seed_below=None) -> dict:
    """The row of a finished replay (:class:`lmkf.replay.RunResult`): the metrics and, as the task
    asks, the per-step position error and NEES curves; writes the trajectories if asked."""
    stem = _trajectory_stem(task, trajectories, trajectory_seed_below)
    if stem:
        result.write_trajectories(trajectories, stem)
    row = dict(metrics=metrics, runtime_s=runtime_s)
    if task.curve:
        row["curve"] = np.asarray(result.position_error, dtype=np.float32)
        row["curve_dt_s"] = float(np.median(log.dt))
    if task.nees_curve:
        row["nees_curve"] = np.asarray(result.nees, dtype=np.float32)
    return row


def nav_task(log, task: Task, *, trajectories=None, trajectory_seed_below=None) -> dict:
    """One closed-loop episode of ``LMKF/CarSlamNav-v0``: the waypoint follower acts on the
    estimate of ``task.estimator`` (:func:`experiments.navigation.episode.run_episode`); the metrics are the
    outcome (success, collision, time to goal) and the errors measured in true coordinates.
    ``task.landmarks`` is the env's ``landmark_source``; ``task.known_association`` False makes
    the filter associate by gated nearest neighbour (as ``lmkf-gym compare``)."""
    base, overrides = run_spec(task)
    if not task.known_association:
        overrides = dict(overrides, known_association=False)
    t0 = time.perf_counter()
    # with lidar the SLAM wrapper also assumes the extractor's measured detection noise (as compare)
    ep = run_episode(base, task.scenario, task.noise, int(task.seed), task.speed_mps,
                     route_length_m=task.route_length_m or None, estimator_config=overrides or None,
                     sensor_kwargs={"landmark_source": task.landmarks} if task.landmarks != "oracle" else None)
    runtime = time.perf_counter() - t0
    stem = _trajectory_stem(task, trajectories, trajectory_seed_below)
    if stem:
        T.write_run(trajectories, stem, t=ep["t"], pose=ep["est_pose"], true_pose=ep["true_pose"],
                    map_ids=ep["map_ids"], map_means=ep["map_means"], map_covs=ep["map_covs"],
                    estimator=task.estimator, has_heading_state=estimator_class(base).has_heading_state)
    return dict(metrics=episode_metrics(ep), runtime_s=runtime)


def synthetic_task(log, task: Task, *, sleep_s: float = 0.0, fail: str = "") -> dict:
    """A stand-in task for testing the store and the schedulers (never used for results).

    Deterministic fake metrics from (log, estimator, seed); sleeps ``sleep_s``; raises for
    the estimator named ``fail``.
    """
    # deferred: the envs package loads gymnasium and mujoco, kept out of the command's parser
    from lmkf_gym.envs.sensor_noise import with_noise
    if task.estimator == fail:
        raise RuntimeError(f"synthetic failure of {fail}")
    h = int(hashlib.sha256(f"{task.config_hash}/{task.estimator}".encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng([h, int(task.seed)])
    if log is None:  # a navigation task has no log
        # deferred: the envs package loads gymnasium and mujoco, kept out of the command's parser
        from lmkf_gym.envs.kinematic import simulate_log
        log = simulate_log(np.zeros((0, 2)), lambda pose, dt: (1.0, 0.0), 50)
    noisy = with_noise(log, task.noise, int(task.seed))
    err = np.abs(noisy.speed - log.speed).mean() + rng.random()
    if sleep_s:
        time.sleep(sleep_s)
    row = dict(metrics=dict(rmse_position_m=float(err), max_position_error_m=float(err) / 2,
                            nees_mean=float(rng.random() * 3), ms_per_step=0.0,
                            omp_num_threads=os.environ.get("OMP_NUM_THREADS")),
               runtime_s=0.0)
    if task.curve:
        row["curve"] = np.abs(noisy.speed - log.speed).astype(np.float32)
        row["curve_dt_s"] = float(np.median(log.dt))
    if task.nees_curve:
        row["nees_curve"] = rng.chisquare(2, log.n_steps).astype(np.float32)
    return row


def parse_task_kind(spec: str):
    """'replay' or 'synthetic[:sleep=S,fail=NAME]' -> (kind, options); ValueError otherwise."""
    kind, _, opts = spec.partition(":")
    if kind not in TASK_KINDS:
        raise ValueError(f"unknown task kind {kind!r}; valid choices: {', '.join(TASK_KINDS)}")
    options = {}
    for item in filter(None, opts.split(",")):
        k, _, v = item.partition("=")
        if kind != "synthetic" or k not in ("sleep", "fail"):
            raise ValueError(f"unknown option {k!r} for task kind {kind!r}")
        options["sleep_s" if k == "sleep" else "fail"] = float(v) if k == "sleep" else v
    return kind, options
