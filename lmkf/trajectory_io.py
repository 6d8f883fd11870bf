"""Trajectories and maps out in the field's formats: TUM trajectory files and a map CSV.

TUM format (Sturm et al., IROS 2012; read by ``evo``: ``evo.tools.file_interface.
read_tum_trajectory_file``): one pose a line, ``timestamp tx ty tz qx qy qz qw``, here planar:
z = 0 and the quaternion of a rotation by the yaw theta about z,
q = (0, 0, sin(theta / 2), cos(theta / 2)) (w last). Lines starting with ``#`` are comments
(evo skips them); the files written here start with comments saying what the file holds and
which heading it carries: an estimator without a heading state (LMKF, LMKF-corr keep only
(x, y)) reports the compass reading it last used as theta, and that is what is written.

Map CSV: header ``id,x,y,cov_xx,cov_xy,cov_yy``, one landmark a line (metres, m^2).

:func:`prepare_directory` checks an output directory *before* a command does any work: it
must exist or be creatable inside an existing parent, and be writable; otherwise a
:class:`TrajectoryDirError` (a ValueError) names the path and the problem.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


class TrajectoryDirError(ValueError):
    """An output directory for trajectories that does not exist or cannot be written."""


def yaw_to_quaternion(yaw) -> np.ndarray:
    """Quaternions (..., 4) as (qx, qy, qz, qw) of rotations by ``yaw`` (rad) about z."""
    h = 0.5 * np.asarray(yaw, dtype=float)
    q = np.zeros(np.shape(h) + (4,))
    q[..., 2] = np.sin(h)
    q[..., 3] = np.cos(h)
    return q


def quaternion_to_yaw(q) -> np.ndarray:
    """Yaw (rad) of quaternions (..., 4) (qx, qy, qz, qw): atan2(2(w z + x y), 1 - 2(y^2 + z^2))."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def write_tum(path, t, pose, *, comments=()) -> Path:
    """Write poses (K, 3) [x, y, theta] at times ``t`` (K,) as a TUM file; rows with a
    non-finite value are left out (a TUM file has no way to say 'unknown'). Returns the path."""
    t = np.asarray(t, dtype=float).reshape(-1)
    pose = np.asarray(pose, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != 3 or pose.shape[0] != t.shape[0]:
        raise ValueError(f"write_tum: pose must be (K, 3) with K = len(t) = {t.shape[0]}, got {pose.shape}")
    ok = np.isfinite(t) & np.all(np.isfinite(pose), axis=1)
    q = yaw_to_quaternion(pose[ok, 2])
    rows = np.column_stack([t[ok], pose[ok, 0], pose[ok, 1], np.zeros(int(ok.sum())), q])
    path = Path(path)
    header = "".join(f"# {c}\n" for c in comments) + "# timestamp tx ty tz qx qy qz qw\n"
    with open(path, "w") as f:
        f.write(header)
        np.savetxt(f, rows, fmt="%.9f", delimiter=" ")
    return path


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a planar TUM file: (t (K,), pose (K, 3) with theta from the quaternion)."""
    rows = np.loadtxt(path, comments="#", ndmin=2)
    if rows.shape[1] != 8:
        raise ValueError(f"{path}: a TUM file has 8 columns a line, found {rows.shape[1]}")
    return rows[:, 0], np.column_stack([rows[:, 1], rows[:, 2], quaternion_to_yaw(rows[:, 4:8])])


MAP_HEADER = "id,x,y,cov_xx,cov_xy,cov_yy"


def write_map_csv(path, ids, means, covs) -> Path:
    """Write the map: ids (n,), means (n, 2), covariances (n, 2, 2) as CSV (:data:`MAP_HEADER`)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    covs = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    if not (ids.shape[0] == means.shape[0] == covs.shape[0]):
        raise ValueError(f"write_map_csv: {ids.shape[0]} ids, {means.shape[0]} means, {covs.shape[0]} covariances")
    path = Path(path)
    with open(path, "w") as f:
        f.write(MAP_HEADER + "\n")
        for i, m, c in zip(ids.tolist(), means, covs):
            f.write(f"{i},{m[0]:.9f},{m[1]:.9f},{c[0, 0]:.12g},{0.5 * (c[0, 1] + c[1, 0]):.12g},{c[1, 1]:.12g}\n")
    return path


def read_map_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a map CSV written by :func:`write_map_csv`: (ids, means (n, 2), covs (n, 2, 2))."""
    with open(path) as f:
        head = f.readline().strip()
        body = f.read()
    if head != MAP_HEADER:
        raise ValueError(f"{path}: expected the header {MAP_HEADER!r}, found {head!r}")
    if not body.strip():
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2))
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    covs = np.stack([a[:, 3], a[:, 4], a[:, 4], a[:, 5]], axis=1).reshape(-1, 2, 2)
    return a[:, 0].astype(np.int64), a[:, 1:3], covs


def prepare_directory(path, option: str = "--trajectories") -> Path:
    """Check (and create, if its parent exists) an output directory; return it as a Path.

    Raises :class:`TrajectoryDirError` naming ``option`` and the path when the parent does not
    exist, the path is a file, or the directory cannot be written.
    """
    if path is None or str(path).strip() == "":
        raise TrajectoryDirError(f"{option}: no directory given")
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise TrajectoryDirError(f"{option} {str(path)!r}: exists and is not a directory")
    if not p.exists():
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            raise TrajectoryDirError(f"{option} {str(path)!r}: the parent directory {str(parent)!r} does not exist")
        try:
            p.mkdir()
        except OSError as exc:
            raise TrajectoryDirError(f"{option} {str(path)!r}: cannot create it ({exc.strerror})") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise TrajectoryDirError(f"{option} {str(path)!r}: the directory is not writable ({exc.strerror})") from None
    return p


def heading_comment(has_heading_state: bool | None, name: str) -> str:
    """The TUM comment line saying which heading an estimator's file carries."""
    if has_heading_state is False:
        return (f"heading: {name} has no heading state; theta is the compass reading it last used "
                f"(its pose()[2]), not an estimate")
    return f"heading: {name}'s heading estimate"


def write_run(directory, stem: str, *, t, pose, true_pose, map_ids, map_means, map_covs,
              estimator: str, has_heading_state: bool | None = None, comments=()) -> dict:
    """Write one run: ``{stem}_est.tum`` (estimate), ``{stem}_gt.tum`` (truth, rows where it is
    known) and ``{stem}_map.csv`` (final map) in ``directory``. Returns {kind: path}."""
    d = Path(directory)
    est_path = write_tum(d / f"{stem}_est.tum", t, pose, comments=(
        f"{estimator}: estimated pose at each step (after the step's update, before the prediction)",
        heading_comment(has_heading_state, estimator), *comments))
    out = {"estimate": est_path}
    true_pose = np.asarray(true_pose, dtype=float)
    if np.any(np.all(np.isfinite(true_pose), axis=1)):
        out["truth"] = write_tum(d / f"{stem}_gt.tum", t, true_pose,
                                 comments=("ground truth pose of the reference point", *comments))
    out["map"] = write_map_csv(d / f"{stem}_map.csv", map_ids, map_means, map_covs)
    return out
