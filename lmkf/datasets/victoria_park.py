"""The Sydney Victoria Park dataset (Guivant and Nebot 2001) as a :class:`lmkf.log.SensorLog`.

The data is read from a folder (never copied into the repository): the argument ``data_dir``,
else the environment variable ``LMKF_VICTORIA_PARK``, else ``../shared/data/victoria_park``
beside the checkout. The folder's README gives the formats; the counts are checked exactly
(61,945 odometry samples at 40 Hz, 52,974 tree detections in 7,230 scans, 4,466 GPS fixes).

Steps of the log (see :mod:`lmkf.log` for the step semantics)
--------------------------------------------------------------
The steps are the sorted union of the odometry times, the scan times and the GPS times (all
three files are on a 1 ms clock; equal times are merged). Controls are held from the last
odometry sample (zero-order hold; before the first sample, at t < 0.973 s, the car stands
still: speed 0), ``dt[k] = t[k+1] - t[k]`` (25 ms for the last step). So each scan is
processed exactly at its own time, and every GPS fix has a step of its own (``ref_step``),
where the estimate is compared with it. There are 61,945 + 7,230 + 4,466 - (shared times)
steps.

Vehicle model
-------------
The car's standard model (the dataset README; state: rear-axle centre and heading phi;
inputs: encoder speed v_e at the rear-left wheel, steering alpha)::

    v_c = v_e / (1 - tan(alpha) H / L),  d(x_r, y_r)/dt = v_c (cos phi, sin phi),
    dphi/dt = v_c tan(alpha) / L,        L = 2.83 m, H = 0.76 m.

The estimators use eq. (1) of the paper (Bailey's model), whose reference point is the centre
of the FRONT axle p_f = p_r + L (cos phi, sin phi). Differentiating::

    dp_f/dt = v_c (cos phi, sin phi) + L dphi/dt (-sin phi, cos phi)
            = (v_c / cos alpha) (cos(phi + alpha), sin(phi + alpha)),

and dphi/dt = (v_c / cos alpha) sin(alpha) / L. So eq. (1) is *exact* for this car with
G = alpha, D = L and the speed v = v_c / cos(alpha) of the front-axle centre, which is what
``speed`` holds. The laser is a = 0.95 m ahead of the front axle and b = 0.50 m to the left:
``meta["sensor_offset_m"] = (0.95, 0.5)`` is the lever arm estimators take through
``FilterConfig.sensor_offset_m`` (:func:`lmkf.vehicle.observe`).

Detections
----------
Range (m) and bearing as given by ACFR's tree detector, bearing shifted by -pi/2 so that
0 = forward, positive left. The trunk diameter is kept in :class:`VictoriaParkData` but not
passed to the estimators (the ranges are used as they are).

GPS and the heading sensor
--------------------------
GPS fixes are in a local metric frame; isolated or short-lived jumps are flagged by
:func:`flag_gps_outliers` (a robust local fit of the odometry path to the fixes). The dataset
has no compass; :func:`derive_heading` builds one from GPS and odometry, as the paper did.
**That heading is derived from the GPS, the same data used as ground truth**: it is a
GPS-aided heading, not an independent sensor. The initial pose (the map frame) is also taken
from GPS (:func:`initial_pose`), identical for every estimator.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lmkf_gym.lmkf.angles import wrap_angle
from lmkf_gym.lmkf.estimator import Detections
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.metrics import fit_similarity_2d
from lmkf_gym.lmkf.vehicle import motion

ENV_VAR = "LMKF_VICTORIA_PARK"
DEFAULT_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "victoria_park"

N_ODOMETRY = 61_945
N_DETECTIONS = 52_974
N_SCANS = 7_230
N_GPS = 4_466

WHEELBASE_M = 2.83            # L, front to rear axle
ENCODER_OFFSET_M = 0.76       # H, rear-axle centre to the rear-left encoder (lateral)
LASER_OFFSET_M = (0.95, 0.50)  # laser (forward, left) of the front-axle centre
ODOMETRY_PERIOD_S = 0.025

#: plausibility bounds of the files (:func:`read` refuses a value beyond them, naming the file,
#: row and column): the ute's encoder speed reaches 6.6 m/s in the data, its steering 0.59 rad,
#: the laser's ranges 1.48-75.3 m (an 80 m sensor). One speed of 500 m/s used to be accepted
#: (LMKF's error 1.92 -> 5.57 m).
MAX_ENCODER_SPEED_MPS = 15.0
MAX_STEERING_RAD = 1.0
MAX_LASER_RANGE_M = 100.0

#: Candidate GPS antenna positions (forward, left) relative to the FRONT-axle centre. The
#: antenna position is not documented; :func:`gps_point_fit` compares them.
GPS_POINTS = {"rear_axle": (-WHEELBASE_M, 0.0), "front_axle": (0.0, 0.0), "laser": LASER_OFFSET_M}


# --------------------------------------------------------------------------------------------
# reading the files
# --------------------------------------------------------------------------------------------
def resolve_data_dir(data_dir=None) -> Path:
    """The data folder: ``data_dir``, else ``$LMKF_VICTORIA_PARK``, else :data:`DEFAULT_DIR`.

    Raises FileNotFoundError naming the environment variable and the default path when the
    folder (or one of its three ``.dat`` files) is missing.
    """
    if data_dir is not None:
        path, source = Path(data_dir), "the given data directory"
    elif os.environ.get(ENV_VAR):
        path, source = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        path, source = DEFAULT_DIR, "the default path"
    missing = [n for n in ("inputs.dat", "measurements.dat", "gps.dat") if not (path / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"Victoria Park data not found: {path} ({source}) lacks {', '.join(missing)}. Pass the "
            f"folder (--data DIR / data_dir=...), or set the environment variable {ENV_VAR}, "
            f"or place it at the default path {DEFAULT_DIR}.")
    return path


@dataclass(frozen=True)
class VictoriaParkData:
    """The raw dataset (bearing already converted to 0 = forward).

    Attributes
    ----------
    odometry : (61945, 3) t (s), encoder speed v_e (m/s, rear-left wheel), steering alpha (rad).
    detections : (52974, 4) t (s), range (m), bearing (rad, 0 = forward, positive left),
        trunk diameter (m); rows sorted by time, rows sharing t are one scan.
    gps : (4466, 3) t (s), x (m), y (m).
    data_dir : where it was read from.
    """

    odometry: np.ndarray
    detections: np.ndarray
    gps: np.ndarray
    data_dir: Path = field(default=DEFAULT_DIR)

    @property
    def scan_times(self) -> np.ndarray:
        return np.unique(self.detections[:, 0])

    @property
    def n_scans(self) -> int:
        return int(self.scan_times.shape[0])

    @property
    def rear_axle_speed(self) -> np.ndarray:
        """v_c = v_e / (1 - tan(alpha) H / L) at each odometry sample (README model)."""
        _, ve, a = self.odometry.T
        return ve / (1.0 - np.tan(a) * ENCODER_OFFSET_M / WHEELBASE_M)

    @property
    def front_axle_speed(self) -> np.ndarray:
        """v = v_c / cos(alpha), the speed of the front-axle centre (eq. 1's v)."""
        return self.rear_axle_speed / np.cos(self.odometry[:, 2])


def _read_table(path: Path, columns: int, rows: int) -> np.ndarray:
    try:
        table = np.loadtxt(path, dtype=float, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: not a numeric table ({exc})") from exc
    if table.shape != (rows, columns):
        raise ValueError(f"{path}: expected {rows} rows x {columns} columns, found "
                         f"{table.shape[0]} x {table.shape[1]}")
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{path}: contains NaN or inf")
    return table


def read(data_dir=None) -> VictoriaParkData:
    """Read the three ``.dat`` files and check their counts exactly (ValueError otherwise)."""
    path = resolve_data_dir(data_dir)
    odo = _read_table(path / "inputs.dat", 3, N_ODOMETRY)
    det = _read_table(path / "measurements.dat", 4, N_DETECTIONS)
    gps = _read_table(path / "gps.dat", 3, N_GPS)
    for name, table, col, what, ok in (
            ("inputs.dat", odo, 1, f"encoder speed (m/s), plausible within +-{MAX_ENCODER_SPEED_MPS:g}",
             np.abs(odo[:, 1]) <= MAX_ENCODER_SPEED_MPS),
            ("inputs.dat", odo, 2, f"steering (rad), plausible within +-{MAX_STEERING_RAD:g}",
             np.abs(odo[:, 2]) <= MAX_STEERING_RAD),
            ("measurements.dat", det, 1, f"range (m), plausible in (0, {MAX_LASER_RANGE_M:g}]",
             (det[:, 1] > 0.0) & (det[:, 1] <= MAX_LASER_RANGE_M))):
        if not ok.all():
            i = int(np.argmin(ok))
            raise ValueError(f"{path / name}: row {i + 1}, column {col + 1} is {float(table[i, col])!r}: not a "
                             f"plausible {what} ({int((~ok).sum())} such row(s))")
    for name, t in (("inputs.dat", odo[:, 0]), ("gps.dat", gps[:, 0])):
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"{path / name}: times must increase strictly")
    if np.any(np.diff(det[:, 0]) < 0):
        raise ValueError(f"{path / 'measurements.dat'}: times must be sorted")
    n_scans = np.unique(det[:, 0]).shape[0]
    if n_scans != N_SCANS:
        raise ValueError(f"{path / 'measurements.dat'}: expected {N_SCANS} scans, found {n_scans}")
    det = det.copy()
    det[:, 2] = det[:, 2] - math.pi / 2  # laser frame (pi/2 = forward) -> 0 = forward
    return VictoriaParkData(odometry=odo, detections=det, gps=gps, data_dir=path)


# --------------------------------------------------------------------------------------------
# steps and dead reckoning
# --------------------------------------------------------------------------------------------
def _ms(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * 1000.0).astype(np.int64)


@dataclass(frozen=True)
class StepGrid:
    """The control steps of the log: times, zero-order-hold controls and step indices."""

    t: np.ndarray            # (K,) step times (s)
    dt: np.ndarray           # (K,)
    speed: np.ndarray        # (K,) front-axle speed v (m/s)
    steering: np.ndarray     # (K,) alpha (rad)
    scan_step: np.ndarray    # (S,) step of each scan
    gps_step: np.ndarray     # (N,) step of each GPS fix


def step_grid(data: VictoriaParkData) -> StepGrid:
    """Steps at the union of odometry, scan and GPS times (1 ms clock), controls held."""
    t_odo = _ms(data.odometry[:, 0])
    t_scan = _ms(data.scan_times)
    t_gps = _ms(data.gps[:, 0])
    keys = np.unique(np.concatenate([t_odo, t_scan, t_gps]))
    t = keys / 1000.0
    dt = np.empty_like(t)
    dt[:-1] = np.diff(t)
    dt[-1] = ODOMETRY_PERIOD_S
    # last odometry sample at or before each step (zero-order hold)
    j = np.searchsorted(t_odo, keys, side="right") - 1
    before = j < 0
    j = np.maximum(j, 0)
    speed = data.front_axle_speed[j]
    steering = data.odometry[j, 2].copy()
    speed[before] = 0.0  # the car stands still before the first odometry sample
    return StepGrid(t=t, dt=dt, speed=speed, steering=steering,
                    scan_step=np.searchsorted(keys, t_scan), gps_step=np.searchsorted(keys, t_gps))


def dead_reckoning(speed, steering, dt, start_pose=(0.0, 0.0, 0.0), wheelbase=WHEELBASE_M):
    """Front-axle poses at every step by eq. (1) (Euler, the estimators' model), shape (K, 3).

    ``poses[k]`` is the pose at step k (before applying the control of step k).
    """
    speed = np.asarray(speed, dtype=float)
    steering = np.asarray(steering, dtype=float)
    dt = np.asarray(dt, dtype=float)
    dtheta = speed * dt * np.sin(steering) / wheelbase
    theta = start_pose[2] + np.concatenate([[0.0], np.cumsum(dtheta)[:-1]])
    a = theta + steering
    x = start_pose[0] + np.concatenate([[0.0], np.cumsum(speed * dt * np.cos(a))[:-1]])
    y = start_pose[1] + np.concatenate([[0.0], np.cumsum(speed * dt * np.sin(a))[:-1]])
    return np.stack([x, y, wrap_angle(theta)], axis=1)


def point_at(poses, offset):
    """Position of a point at ``offset`` (forward, left) from the front-axle poses, (K, 2)."""
    poses = np.asarray(poses, dtype=float)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    ox, oy = offset
    return np.stack([poses[:, 0] + c * ox - s * oy, poses[:, 1] + s * ox + c * oy], axis=1)


# --------------------------------------------------------------------------------------------
# local rigid fits of the odometry path to GPS (outliers, heading, antenna point)
# --------------------------------------------------------------------------------------------
def _rigid_fit(p, g):
    """(angle, translation c, rotation R) minimising sum |g - (R p + c)|^2:
    :func:`lmkf.metrics.fit_similarity_2d` without scale."""
    T = fit_similarity_2d(p, g)
    return T.angle_rad, T.translation, T.rotation


def _robust_fit(p, g, threshold, iterations=3):
    """Rigid fit, refitted on the points whose residual is <= threshold. Returns (ang, R, c, res, inl)."""
    inl = np.ones(p.shape[0], dtype=bool)
    for _ in range(iterations):
        if inl.sum() < 3:
            break
        ang, c, R = _rigid_fit(p[inl], g[inl])
        res = np.hypot(*(g - (p @ R.T + c)).T)
        new = res <= threshold
        if np.array_equal(new, inl):
            break
        inl = new
    ang, c, R = _rigid_fit(p[inl], g[inl]) if inl.sum() >= 3 else _rigid_fit(p, g)
    res = np.hypot(*(g - (p @ R.T + c)).T)
    return ang, R, c, res, inl


def flag_gps_outliers(gps_t, gps_xy, path_xy, *, window_s=10.0, threshold_m=3.0):
    """Flag GPS jumps: fixes inconsistent with the odometry path around them.

    Rule: for each fix i, the odometry path of the GPS point (``path_xy``, at the GPS times;
    any frame) over the fixes within +-``window_s`` is fitted to those fixes by a rigid 2-D
    transform (rotation and translation, least squares, refitted three times on the fixes
    whose residual is <= ``threshold_m``). Fix i is flagged when its own residual exceeds
    ``threshold_m``. Over 20 s the odometry path is accurate to well under a metre (heading
    drift and scale error are small over ~50 m), so a residual above 3 m is a GPS jump
    (multipath, a change of satellites), not motion.

    Returns a boolean mask, True = flagged.
    """
    gps_t = np.asarray(gps_t, dtype=float)
    n = gps_t.shape[0]
    flagged = np.zeros(n, dtype=bool)
    lo = np.searchsorted(gps_t, gps_t - window_s, side="left")
    hi = np.searchsorted(gps_t, gps_t + window_s, side="right")
    for i in range(n):
        a, b = lo[i], hi[i]
        if b - a < 3:
            continue  # too few fixes around to judge: keep
        *_, res, _ = _robust_fit(path_xy[a:b], gps_xy[a:b], threshold_m)
        flagged[i] = res[i - a] > threshold_m
    return flagged


@dataclass(frozen=True)
class HeadingSensor:
    """The derived heading ("compass") and its diagnostics (see :func:`derive_heading`).

    Attributes
    ----------
    heading : (K,) heading at every step (rad).
    sigma_rad : the standard deviation the filters are told (held-out validation RMS).
    posterior_sigma : (K,) the smoother's standard deviation of the correction at every step.
    window_t, window_offset, window_sigma : the per-window measurements of the correction.
    validation_rms_rad : RMS of (held-out window offset - smoother from the other windows).
    gps_point : name of the GPS point used (a key of :data:`GPS_POINTS`).
    """

    heading: np.ndarray
    sigma_rad: float
    posterior_sigma: np.ndarray
    window_t: np.ndarray
    window_offset: np.ndarray
    window_sigma: np.ndarray
    validation_rms_rad: float
    gps_point: str


def _window_offsets(gps_t, gps_xy, path_xy, ok, window_s, min_spread_m, threshold_m):
    """Non-overlapping windows of ``window_s``: rotation of the odometry path onto GPS."""
    t0, t1 = gps_t[0], gps_t[-1]
    edges = np.arange(t0, t1 + window_s, window_s)
    out_t, out_d, out_s, out_n, res_all = [], [], [], [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = ok & (gps_t >= a) & (gps_t < b)
        if sel.sum() < 5:
            continue
        p, g = path_xy[sel], gps_xy[sel]
        spread2 = float(np.sum((p - p.mean(axis=0)) ** 2))
        if math.sqrt(spread2 / p.shape[0]) < min_spread_m:
            continue  # standing or creeping: rotation not observable
        ang, _R, _c, res, inl = _robust_fit(p, g, threshold_m)
        if inl.sum() < 5:
            continue
        out_t.append(float(np.mean(gps_t[sel][inl])))
        out_d.append(ang)
        res_all.append(res[inl])
        out_s.append(float(np.sum((p[inl] - p[inl].mean(axis=0)) ** 2)))
        out_n.append(int(inl.sum()))
    if not out_t:
        raise ValueError("no GPS window with enough motion to derive a heading")
    res_all = np.concatenate(res_all)
    sigma_gps = float(np.sqrt(np.mean(res_all ** 2) / 2.0))  # per axis
    # sigma of the rotation angle. For independent fix errors it would be
    # sigma_gps / sqrt(sum |p - pbar|^2); GPS errors are strongly correlated over a window
    # (multipath, satellite geometry), so one window counts as ONE independent sample:
    # sigma_gps / sqrt(mean |p - pbar|^2).
    sig = sigma_gps / np.sqrt(np.asarray(out_s) / np.asarray(out_n))
    return np.asarray(out_t), np.unwrap(np.asarray(out_d)), sig, sigma_gps


def _rts_offset(grid_t, drive, meas_t, meas_d, meas_s, q_offset, q_bias, q_scale):
    """RTS smoother of the heading correction delta(t) on ``grid_t``.

    State [delta, b, kappa_1, ...]: delta = heading - current heading; b a steering bias
    (rad) and kappa_j relative yaw-rate scale errors, which make the heading drift as
    d delta/dt = (v_c / L) b + sum_j kappa_j omega_j (omega_1 = omega_o = v_c tan(alpha) / L,
    the odometry yaw rate; omega_2 = |omega_o| when the scale differs between left and right
    turns). Over a grid interval, delta' = delta + V b + sum_j W_j kappa_j + w_d with
    V = int v_c/L dt and W_j = int omega_j dt (the columns of ``drive`` (G-1, 1 + J)); b and
    kappa_j are random walks. Var w_d = q_offset h; the b and kappa steps have variances
    q_bias h and q_scale h. Measurements delta_i with sigma_i at the grid point nearest their
    time. Returns (mean (G,), sigma (G,)) of delta.
    """
    G = grid_t.shape[0]
    idx = np.clip(np.searchsorted(grid_t, meas_t), 0, G - 1)
    z = np.full(G, np.nan)
    r = np.full(G, np.nan)
    for i, d, s in zip(idx, meas_d, meas_s):  # (at most one per grid point by construction)
        z[i], r[i] = d, s * s
    n = 1 + drive.shape[1]
    xf = np.zeros((G, n))
    Pf = np.zeros((G, n, n))
    xp = np.zeros((G, n))
    Pp = np.zeros((G, n, n))
    Fs = np.zeros((G, n, n))
    x = np.zeros(n)
    x[0] = meas_d[0]
    # priors: 1 rad, 0.6 deg steering bias, 10 % yaw-rate scale errors
    P = np.diag([1.0, 0.01 ** 2] + [0.1 ** 2] * (n - 2))
    qd = np.array([q_offset, q_bias] + [q_scale] * (n - 2))
    for k in range(G):
        if k:
            h = grid_t[k] - grid_t[k - 1]
            F = np.eye(n)
            F[0, 1:] = drive[k - 1]
            Fs[k] = F
            x = F @ x
            P = F @ P @ F.T + np.diag(qd * h)
        xp[k], Pp[k] = x, P
        if np.isfinite(z[k]):
            S = P[0, 0] + r[k]
            K = P[:, 0] / S
            x = x + K * (z[k] - x[0])
            P = P - np.outer(K, P[0, :])
            P = 0.5 * (P + P.T)
        xf[k], Pf[k] = x, P
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(G - 2, -1, -1):
        F = Fs[k + 1]
        C = Pf[k] @ F.T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + C @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + C @ (Ps[k + 1] - Pp[k + 1]) @ C.T
    return xs[:, 0], np.sqrt(np.maximum(Ps[:, 0, 0], 0.0))


def derive_heading(grid: StepGrid, gps: np.ndarray, gps_flagged: np.ndarray, *,
                   gps_point: str = "laser", window_s: float = 10.0, min_spread_m: float = 1.0,
                   q_offset: float = 1e-4, q_bias: float = 1e-8, q_scale: float = 1e-6,
                   threshold_m: float = 3.0, iterations: int = 2,
                   asymmetric_scale: bool = True) -> HeadingSensor:
    """Heading from odometry and GPS ("compass" for LMKF and EKF+compass), as the paper did.

    Method (a GPS-aided odometry heading: a complementary filter done as a smoother):

    1. Odometry heading phi_o(t) = sum of v sin(alpha)/L dt over the steps (eq. 1's heading,
       from 0): short-term exact, but a steering bias and scale error make it drift (by
       about 300 deg over the run).
    2. In non-overlapping windows of ``window_s`` of unflagged GPS fixes with enough motion
       (RMS distance of the path from its centroid >= ``min_spread_m``), the path of the GPS
       point integrated along the current heading is rotated onto the fixes (least-squares
       2-D rigid fit, robust refit): the rotation angle delta_i is the heading correction in
       that window, with sigma_i = sigma_gps / RMS spread (one independent sample a window,
       since GPS errors are correlated over seconds; sigma_gps from the fit residuals).
    3. delta(t) is smoothed by an RTS smoother on a 1 s grid whose state also holds the
       steering bias b and yaw-rate scale errors (kappa on omega_o and, with
       ``asymmetric_scale``, kappa' on |omega_o|, i.e. different scales for left and right
       turns), :func:`_rts_offset`; so through GPS gaps the heading follows the *calibrated*
       odometry yaw rate. The correction is interpolated to every step and added; steps 2-3
       are repeated ``iterations`` times on the corrected path (the window fits then see the
       path shape with the turns corrected).
    4. Error: windows of odd index (in time) are held out, steps 1-3 are rerun on the even
       ones, and the held-out windows' rotation against that heading gives
       ``validation_rms_rad``. It includes the held-out windows' own noise (so it overstates
       the error where GPS is available) but not the middle of long GPS gaps, where the
       error is larger (up to ~5 deg in the 51 s gap at t = 536-587 s, judged against the
       EKF-SLAM heading). It is given to the filters as ``sigma_rad``.

    The window length, process noises and the asymmetric term were chosen by the held-out
    validation error (3.1 deg; 3.5 without the asymmetric term, 3.6 with one iteration).
    The heading is derived from GPS, the same data the estimates are compared with.
    """
    if gps_point not in GPS_POINTS:
        raise ValueError(f"gps_point must be one of {sorted(GPS_POINTS)}, got {gps_point!r}")
    offset = GPS_POINTS[gps_point]
    gps_t, gps_xy = gps[:, 0], gps[:, 1:]
    ok = ~np.asarray(gps_flagged, dtype=bool)
    theta_o = np.unwrap(dead_reckoning(grid.speed, grid.steering, grid.dt)[:, 2])
    grid_t = np.arange(grid.t[0], grid.t[-1] + 1.0, 1.0)
    t_edges = np.concatenate([grid.t, [grid.t[-1] + grid.dt[-1]]])
    vc = grid.speed * np.cos(grid.steering)
    cum_v = np.concatenate([[0.0], np.cumsum(vc / WHEELBASE_M * grid.dt)])
    cum_w = np.concatenate([[0.0], np.cumsum(grid.speed * np.sin(grid.steering) / WHEELBASE_M * grid.dt)])
    # per-interval integrals of v_c / L and of the odometry yaw rate omega_o
    cols = [np.interp(grid_t, t_edges, cum_v), np.interp(grid_t, t_edges, cum_w)]
    if asymmetric_scale:  # left and right turns scaled differently: a term in |omega_o|
        cum_a = np.concatenate([[0.0], np.cumsum(np.abs(grid.speed * np.sin(grid.steering)) / WHEELBASE_M
                                                 * grid.dt)])
        cols.append(np.interp(grid_t, t_edges, cum_a))
    drive = np.diff(np.stack(cols, axis=1), axis=0)
    params = (q_offset, q_bias, q_scale)

    def path_of(theta):  # GPS-point path at the GPS times, front axle integrated along theta + alpha
        a = theta + grid.steering
        x = np.concatenate([[0.0], np.cumsum(grid.speed * grid.dt * np.cos(a))[:-1]])
        y = np.concatenate([[0.0], np.cumsum(grid.speed * grid.dt * np.sin(a))[:-1]])
        return point_at(np.stack([x, y, theta], axis=1), offset)[grid.gps_step]

    def smooth(use):
        theta, sig = theta_o.copy(), None
        for _ in range(iterations):
            wt, wd, ws, _ = _window_offsets(gps_t, gps_xy, path_of(theta), use, window_s, min_spread_m,
                                            threshold_m)
            mean, sig = _rts_offset(grid_t, drive, wt, wd, ws, *params)
            theta = theta + np.interp(grid.t, grid_t, mean)
        return theta, np.interp(grid.t, grid_t, sig), (wt, wd, ws)

    heading, post, (wt, wd, ws) = smooth(ok)
    # held-out validation: windows of even index train, odd index are held out
    odd = (np.floor((gps_t - gps_t[0]) / window_s).astype(np.int64) % 2) == 1
    theta_tr, _, _ = smooth(ok & ~odd)
    _, held_d, _, _ = _window_offsets(gps_t, gps_xy, path_of(theta_tr), ok & odd, window_s,
                                      min_spread_m, threshold_m)
    val = float(np.sqrt(np.mean(np.asarray(wrap_angle(held_d)) ** 2)))
    return HeadingSensor(heading=np.asarray(wrap_angle(heading), dtype=float), sigma_rad=val,
                         posterior_sigma=post, window_t=wt, window_offset=wd, window_sigma=ws,
                         validation_rms_rad=val, gps_point=gps_point)


def gps_point_fit(grid: StepGrid, gps: np.ndarray, *, window_s: float = 10.0, min_spread_m: float = 3.0,
                  threshold_m: float = 3.0) -> dict:
    """RMS residual (m) of local rigid fits of the odometry path of each candidate GPS point.

    For each name in :data:`GPS_POINTS`, the odometry path of that point over non-overlapping
    ``window_s`` windows with motion is fitted to the GPS fixes (2-D rotation + translation,
    robust refit); the antenna point whose path shape matches GPS best has the smallest
    residual. Independent of any SLAM estimate.
    """
    dr = dead_reckoning(grid.speed, grid.steering, grid.dt)
    out = {}
    for name, off in GPS_POINTS.items():
        path = point_at(dr, off)[grid.gps_step]
        res = []
        edges = np.arange(gps[0, 0], gps[-1, 0] + window_s, window_s)
        for a, b in zip(edges[:-1], edges[1:]):
            sel = (gps[:, 0] >= a) & (gps[:, 0] < b)
            if sel.sum() < 10:
                continue
            p = path[sel]
            if math.sqrt(float(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))) < min_spread_m:
                continue
            *_, r, inl = _robust_fit(p, gps[sel, 1:], threshold_m)
            res.append(r[inl])
        out[name] = float(np.sqrt(np.mean(np.concatenate(res) ** 2)))
    return out


def initial_pose(grid: StepGrid, gps: np.ndarray, gps_flagged: np.ndarray, heading: np.ndarray,
                 gps_point: str = "laser", speed_threshold_mps: float = 0.1) -> tuple[float, float, float]:
    """Front-axle pose at step 0 in the GPS frame (the map frame of every estimator).

    Position: mean of the unflagged fixes before the car first moves (speed above
    ``speed_threshold_mps``), minus the GPS point's lever arm R(theta_0) o; heading: the
    derived heading at step 0.
    """
    moving = np.nonzero(np.abs(grid.speed) > speed_threshold_mps)[0]
    t_move = grid.t[moving[0]] if moving.size else grid.t[-1]
    sel = (gps[:, 0] <= t_move) & ~np.asarray(gps_flagged, dtype=bool)
    if not sel.any():
        sel = np.zeros(gps.shape[0], dtype=bool)
        sel[0] = True
    xy = gps[sel, 1:].mean(axis=0)
    th = float(heading[0])
    ox, oy = GPS_POINTS[gps_point]
    c, s = math.cos(th), math.sin(th)
    return (float(xy[0] - (c * ox - s * oy)), float(xy[1] - (s * ox + c * oy)), th)


@dataclass(frozen=True)
class VictoriaPark:
    """Everything :func:`load_dataset` derives: raw data, steps, GPS flags, heading, the log."""

    data: VictoriaParkData
    grid: StepGrid
    gps_flagged: np.ndarray
    heading: HeadingSensor
    log: SensorLog


def load_dataset(data_dir=None, max_scans=None, *, gps_point: str = "laser") -> VictoriaPark:
    """Read the data and build the :class:`SensorLog` (see the module docstring).

    Parameters
    ----------
    data_dir : folder of the dataset (else ``$LMKF_VICTORIA_PARK``, else :data:`DEFAULT_DIR`).
    max_scans : keep the steps up to and including the ``max_scans``-th scan (None: all 7,230).
        The heading sensor, GPS flags and initial pose are always derived from the whole run.
    gps_point : which vehicle point GPS is compared with (a key of :data:`GPS_POINTS`).

    The log's meta holds: ``wheelbase_m`` 2.83, ``sensor_offset_m`` (0.95, 0.5),
    ``initial_pose`` (front axle, GPS frame), ``gps_point`` and ``gps_offset_m`` (its lever arm
    from the front axle), ``ref_flagged`` (indices into ref_step of flagged GPS jumps),
    ``heading_sigma_rad`` (the derived heading's validation RMS), ``duration_s``.
    """
    if gps_point not in GPS_POINTS:
        raise ValueError(f"gps_point must be one of {sorted(GPS_POINTS)}, got {gps_point!r}")
    if max_scans is not None:
        if isinstance(max_scans, bool) or not isinstance(max_scans, (int, np.integer)) or not 1 <= max_scans <= N_SCANS:
            raise ValueError(f"max_scans must be an integer in [1, {N_SCANS}], got {max_scans!r}")
    data = read(data_dir)
    grid = step_grid(data)
    gps = data.gps
    dr = dead_reckoning(grid.speed, grid.steering, grid.dt)
    flagged = flag_gps_outliers(gps[:, 0], gps[:, 1:], point_at(dr, GPS_POINTS[gps_point])[grid.gps_step])
    heading = derive_heading(grid, gps, flagged, gps_point=gps_point)
    pose0 = initial_pose(grid, gps, flagged, heading.heading, gps_point)
    K = grid.t.shape[0]
    det_step = grid.scan_step[np.searchsorted(data.scan_times, data.detections[:, 0])]
    meta = dict(
        scenario="victoria_park", source=str(data.data_dir), wheelbase_m=WHEELBASE_M,
        sensor_offset_m=list(LASER_OFFSET_M), encoder_offset_m=ENCODER_OFFSET_M,
        initial_pose=list(pose0), gps_point=gps_point, gps_offset_m=list(GPS_POINTS[gps_point]),
        ref_flagged=[int(i) for i in np.nonzero(flagged)[0]],
        heading_sigma_rad=heading.sigma_rad, heading_source="derived from GPS + odometry",
        recorded_noise="real sensors", observation_period_s=float(np.median(np.diff(data.scan_times))),
        speed_point="front axle centre (v_c / cos alpha)", max_scans=max_scans)
    log = SensorLog(
        t=grid.t, dt=grid.dt, true_pose=np.full((K, 3), np.nan), speed=grid.speed,
        steering=grid.steering, heading=heading.heading, obs_steps=grid.scan_step,
        det_step=det_step, det_range=data.detections[:, 1], det_bearing=data.detections[:, 2],
        det_id=np.full(det_step.shape[0], -1, dtype=np.int64), ref_step=grid.gps_step,
        ref_xy=gps[:, 1:], meta=meta)
    if max_scans is not None:
        log = log.truncated(int(grid.scan_step[max_scans - 1]) + 1)
        keep = set(range(log.ref_step.shape[0]))
        log.meta["ref_flagged"] = [i for i in meta["ref_flagged"] if i in keep]
    log.meta["duration_s"] = log.duration_s
    t_odo = data.odometry[:, 0]
    log.meta["odometry_span_s"] = float(min(log.t[-1], t_odo[-1]) - t_odo[0])
    return VictoriaPark(data=data, grid=grid, gps_flagged=flagged, heading=heading, log=log)


def load(data_dir=None, max_scans=None) -> SensorLog:
    """The Victoria Park :class:`SensorLog` (see :func:`load_dataset` and the module docstring)."""
    return load_dataset(data_dir, max_scans).log
