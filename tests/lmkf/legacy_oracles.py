"""Reference trajectories of the implementations that UnFS's speed rewrite (issue 11 sec. 3) and
the Gaussian filters' lazy prediction replaced, stored as compressed npz files
(``tests/lmkf/data/legacy_*.npz``) instead of frozen copies of the old code (issue 23 sec. 2).

The cases (logs, configurations) are defined here once; :func:`record_unfs` and
:func:`record_gaussian` run the *old* code on them and return the arrays the tests compare the
current code against (``test_unfs_equals_previous.py``, ``test_gaussian_slam_common.py``).

Regenerating the files (the old code lives only in the tag's tree)::

    python tests/lmkf/legacy_oracles.py            # from the tag oracle-legacy-v1 (annotated),
                                                  # or its commit 3306da9 where a clone lacks it

checks the tag out into a temporary git worktree, runs this file there (``--record DIR``) with
the tag's ``lmkf_gym`` and its frozen copies ``tests/lmkf/legacy_unfs.py`` and
``tests/lmkf/legacy_gaussian/`` on ``sys.path``, and writes the files into ``tests/lmkf/data``.
The logs themselves are stored beside them (``tests/lmkf/data/legacy_logs/*.npz``, the tag's
``SensorLog.save``), and the tests replay those: a log drawn again on another CPU differs in the
last bits (numpy's float64 sin/cos/arctan2 run through SVML on AVX-512 and through libm
elsewhere), which is not what these tests are about. Each reference file also holds the digest
of every log it was recorded on (:func:`log_digest`); a test checks that the stored log is that
one, and that today's generator still draws it to round-off (a changed generator is reported as
such, not as an estimator that changed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

from lmkf_gym.lmkf.log import SensorLog

if hasattr(SensorLog, "with_noise"):   # the tag's tree (recording): its SensorLog draws the noise
    def with_noise(log, noise, seed):
        return log.with_noise(noise, seed=seed)
else:
    from lmkf_gym.envs.sensor_noise import with_noise

TAG = "oracle-legacy-v1"
#: the commit the tag names (on main's history): used where a clone lacks the tag
TAG_COMMIT = "3306da9590c2f332e409d33d600c868af20a6e1e"
DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
UNFS_FILE = os.path.join(DATA_DIR, "legacy_unfs.npz")
GAUSSIAN_FILE = os.path.join(DATA_DIR, "legacy_gaussian.npz")
LOG_DIR = os.path.join(DATA_DIR, "legacy_logs")
#: the log fields the replays read: hashed in this order by log_digest, compared by same_log_to_round_off
LOG_FIELDS = ("dt", "speed", "steering", "heading", "obs_steps", "det_step", "det_range", "det_bearing", "det_id")

#: UnFS lock-step cases: name -> config changes on the log's own configuration
UNFS_CASES = {
    "default": {},
    "unknown-offset": {"known_association": False, "sensor_offset_m": (0.5, -0.2)},
    "batch-systematic": {"proposal": "batch", "resampling": "systematic"},
    "one-particle": {"n_particles": 1, "lambda_shift_code": False},
    "negative-wc0": {"alpha": 0.3, "lambda_shift_code": False},   # W_c^0 = -7.2
    # heading spreads near pi (sigma_G = 0.8 rad, vague bearings): the wrapped-angle branches
    "large-noise": {"sigma_G_rad": 0.8, "sigma_phi_rad": 0.6, "sigma_v_mps": 1.0},
}
#: the spreads-beyond-pi cases (injected particle states): name -> sensor offset
UNFS_SPREADS = {"spread-no-offset": (0.0, 0.0), "spread-offset": (0.7, 0.3)}
#: the Gaussian filters' replays: (estimator, case) -> config
GAUSSIAN_CASES = {(name, case): cfg for name in ("ekf", "ckf", "ickf")
                  for case, cfg in (("known", {}),
                                    ("unknown-offset", {"known_association": False, "sensor_offset_m": (0.5, -0.2)}))}


# -- the logs -----------------------------------------------------------------------------------
def unfs_log(case: str):
    """The noisy log of an UnFS case: two laps of the square (800 steps, 40 epochs), or 400
    steps with noise seed 2 for ``large-noise``."""
    from lmkf_gym.lmkf.noise import NoiseConfig
    from lmkf_scenes import square_log
    if case == "large-noise":
        return with_noise(square_log(400), NoiseConfig(), seed=2)
    return with_noise(square_log(800, loops=2), NoiseConfig(), seed=4)


def gaussian_log():
    from gaussian_slam_helpers import loop_log
    return loop_log(n_landmarks=15, n_steps=600, seed=21)


def unfs_log_name(case: str) -> str:
    """The stored log of an UnFS case: every case but ``large-noise`` drives the same one."""
    return "unfs_large_noise" if case == "large-noise" else "unfs_square"


def log_file(name: str, directory: str = LOG_DIR) -> str:
    """A stored log: :func:`unfs_log_name` or ``gaussian`` (the Gaussian replays')."""
    return os.path.join(directory, f"{name}.npz")


def stored_log(name: str):
    """The log a reference was recorded on, as stored (:func:`log_file`)."""
    return SensorLog.load(log_file(name))


def same_log_to_round_off(a, b) -> str | None:
    """None when logs ``a`` and ``b`` have the same epochs, ids and steps and their values agree
    to 1e-9 (a log drawn again on another CPU); else which field differs."""
    for name in LOG_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if x.shape != y.shape:
            return name
        if not (np.array_equal(x, y) if x.dtype.kind in "iu" else np.allclose(x, y, rtol=0, atol=1e-9)):
            return name
    return None


def log_digest(log) -> str:
    """SHA-256 (16 hex digits) of the log's controls, epochs and detections."""
    h = hashlib.sha256()
    for name in LOG_FIELDS:
        h.update(np.ascontiguousarray(getattr(log, name)).tobytes())
    return h.hexdigest()[:16]


def unfs_config(log, case: str):
    """The UnFS configuration of a case: the log's noise and geometry, then the case's changes."""
    from lmkf_gym.lmkf.replay import build_estimator
    base = build_estimator("unfs", log, seed=0).config
    return dataclasses.replace(base, **UNFS_CASES[case])


def spread_config(case: str) -> dict:
    return dict(n_particles=4, sigma_G_rad=0.5, sigma_phi_rad=0.9, sigma_r_m=0.5, sensor_offset_m=UNFS_SPREADS[case])


def spread_inputs():
    """The detections and the six injected particle states (xv, Pv) of the spreads cases."""
    from lmkf_gym.lmkf.estimator import Detections
    rng = np.random.default_rng(8)
    dets = Detections(np.array([1.5, 2.0, 4.0]), np.array([3.0, -2.9, 0.4]), np.array([0, 1, 2]))
    states = []
    for _ in range(6):
        A = rng.standard_normal((4, 3, 3))
        Pv = A @ np.swapaxes(A, 1, 2) * 0.8 + np.diag([0.1, 0.1, 2.5])
        xv = np.column_stack([rng.normal(0, 0.3, (4, 2)), rng.uniform(-3.1, 3.1, 4)])
        states.append((xv, Pv))
    return dets, states


# -- what is stored ---------------------------------------------------------------------------
def particles(est) -> dict:
    """Every particle's pose, pose covariance, log-weight, landmark count, and the landmark
    means, covariances and ids up to the largest count."""
    n = int(est.nlm.max()) if est.nlm.size else 0
    return dict(xv=est.xv.copy(), Pv=est.Pv.copy(), logw=est.logw.copy(), nlm=est.nlm.copy(),
                lm=est.lm[:, :n].copy(), lP=est.lP[:, :n].copy(), slot_id=est.slot_id[:, :n].copy())


def views(est) -> dict:
    return dict(pose=est.pose, pose_cov=est.pose_cov, landmark_ids=est.landmark_ids,
                landmark_means=est.landmark_means, landmark_covs=est.landmark_covs)


def old_estimate(est) -> np.ndarray:
    """What the replay records at a step (``estimate_row``): pose and (P_xx, P_xy, P_yy)."""
    return np.concatenate([est.pose, est.position_cov.reshape(4)[[0, 1, 3]]])


def stats_json(est) -> str:
    return json.dumps(dataclasses.asdict(est.stats), sort_keys=True)


def _put(out: dict, prefix: str, snapshots: list[dict]) -> None:
    """Stack per-call snapshots: fixed shapes as (T, ...) arrays, the landmark arrays (whose
    length varies) concatenated along axis 1 with their lengths in ``{prefix}n``."""
    out[f"{prefix}n"] = np.array([s["lm"].shape[1] for s in snapshots], dtype=np.int64)
    for key in ("xv", "Pv", "logw", "nlm"):
        out[prefix + key] = np.stack([s[key] for s in snapshots])
    for key in ("lm", "lP", "slot_id"):
        out[prefix + key] = np.concatenate([s[key] for s in snapshots], axis=1)


def take(data, prefix: str, t: int) -> dict:
    """Snapshot ``t`` stored by :func:`_put`."""
    n = data[f"{prefix}n"]
    a, b = int(n[:t].sum()), int(n[:t + 1].sum())
    snap = {key: data[prefix + key][t] for key in ("xv", "Pv", "logw", "nlm")}
    snap.update({key: data[prefix + key][:, a:b] for key in ("lm", "lP", "slot_id")})
    return snap


# -- recording (runs the old code: only in the tag's tree) ---------------------------------------
def record_unfs() -> dict:
    """Run the old UnFS on every case; after every update every particle, at every step the
    recorded estimate, at the end the map views and counters."""
    import legacy_unfs
    from lmkf_gym.lmkf.estimator import Control, Detections
    out: dict = {}
    for case in UNFS_CASES:
        log = unfs_log(case)
        old = legacy_unfs.UnscentedFastSLAM(legacy_unfs.UnFSConfig(**dataclasses.asdict(unfs_config(log, case))))
        epochs = {int(k): j for j, k in enumerate(log.obs_steps)}
        snaps, est, prelogw = [], [], []
        for k in range(log.n_steps):
            if k in epochs:
                _, r, b, i = log.epoch(epochs[k])
                prelogw.append(old.logw.copy())
                old.update(Detections(r, b, i, heading_rad=log.heading[k]))
                snaps.append(particles(old))
            est.append(old_estimate(old))
            old.predict(Control(float(log.speed[k]), float(log.steering[k]), float(log.heading[k])), float(log.dt[k]))
        p = f"{case}/"
        _put(out, p + "epoch_", snaps)
        out[p + "prelogw"] = np.stack(prelogw)
        out[p + "estimate"] = np.stack(est)
        out[p + "final_xv"], out[p + "final_Pv"] = old.xv.copy(), old.Pv.copy()
        out[p + "final_logw"] = old.logw.copy()
        for key, value in views(old).items():
            out[p + key] = value
        out[p + "stats"] = np.array(stats_json(old))
        out[p + "log_digest"] = np.array(log_digest(log))
    dets, states = spread_inputs()
    for case in UNFS_SPREADS:
        old = legacy_unfs.UnscentedFastSLAM(legacy_unfs.UnFSConfig(**spread_config(case)))
        old.update(dets)
        snaps, est = [], []
        for xv, Pv in states:
            old.xv, old.Pv = xv.copy(), Pv.copy()
            old.predict(Control(2.0, 0.4), 0.5)
            snaps.append(particles(old))
            old.Pv = Pv.copy()
            old.update(dets)
            snaps.append(particles(old))
            est.append(old_estimate(old))
        p = f"{case}/"
        _put(out, p + "call_", snaps)
        out[p + "estimate"] = np.stack(est)
        out[p + "stats"] = np.array(stats_json(old))
    return out


def legacy_gaussian(name: str, **cfg):
    from legacy_gaussian.cubature import CKF, ICKF, CKFConfig, ICKFConfig
    from legacy_gaussian.ekf import EKF, EKFConfig
    cls, config = {"ekf": (EKF, EKFConfig), "ckf": (CKF, CKFConfig), "ickf": (ICKF, ICKFConfig)}[name]
    return cls(config(**cfg))


def record_gaussian() -> dict:
    """The old step-by-step Gaussian filters' replays of :func:`gaussian_log`."""
    from lmkf_gym.lmkf.replay import replay
    log = gaussian_log()
    out = {"log_digest": np.array(log_digest(log))}
    for (name, case), cfg in GAUSSIAN_CASES.items():
        res = replay(log, legacy_gaussian(name, capacity_landmarks=4, **cfg))
        p = f"{name}/{case}/"
        out[p + "stats"] = np.array(json.dumps(res.stats, sort_keys=True))
        for key in ("pose", "position_cov", "map_ids", "map_means", "map_covs"):
            out[p + key] = getattr(res, key)
    return out


def _record(directory: str) -> None:
    logs = os.path.join(directory, "legacy_logs")
    os.makedirs(logs, exist_ok=True)
    for case in UNFS_CASES:
        unfs_log(case).save(log_file(unfs_log_name(case), logs))
    gaussian_log().save(log_file("gaussian", logs))
    np.savez_compressed(os.path.join(directory, "legacy_unfs.npz"), **record_unfs())
    np.savez_compressed(os.path.join(directory, "legacy_gaussian.npz"), **record_gaussian())


def regenerate(tag: str = TAG, out_dir: str = DATA_DIR) -> None:
    """Check ``tag`` out into a temporary worktree and record the files there (module docstring)."""
    repo = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=os.path.dirname(os.path.abspath(__file__)),
                          check=True, capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        tree = os.path.join(tmp, "tree")
        known = subprocess.run(["git", "-C", repo, "rev-parse", "--verify", "--quiet", f"{tag}^{{commit}}"],
                               capture_output=True).returncode == 0
        if not known and tag == TAG:
            tag = TAG_COMMIT  # a clone without tags: the same tree by its commit
        subprocess.run(["git", "-C", repo, "worktree", "add", "--detach", tree, tag], check=True)
        try:
            # run a copy from outside any checkout: a script's own folder comes first on sys.path,
            # and this one's would shadow the tag's test helpers (lmkf_scenes, ...)
            script = shutil.copy(os.path.abspath(__file__), os.path.join(tmp, "record_legacy_oracles.py"))
            env = dict(os.environ, PYTHONPATH=os.pathsep.join(
                [os.path.join(tree, "tests", "checkout"), os.path.join(tree, "tests", "lmkf")]))
            subprocess.run([sys.executable, script, "--record", os.path.abspath(out_dir)],
                           cwd=tree, env=env, check=True)
        finally:
            subprocess.run(["git", "-C", repo, "worktree", "remove", "--force", tree], check=True)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--record":
        _record(sys.argv[2])
    elif len(sys.argv) in (1, 3) and (len(sys.argv) == 1 or sys.argv[1] == "--tag"):
        regenerate(TAG if len(sys.argv) == 1 else sys.argv[2])
    else:
        sys.exit("usage: python tests/lmkf/legacy_oracles.py [--tag TAG]")
