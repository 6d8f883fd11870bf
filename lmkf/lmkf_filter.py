"""LMKF SLAM: the linear-model Kalman filter of Bahreinian et al., Algorithm 1 (eqs. 4-22).

The compass heading theta_bar_k is an *input*, not a state, so both models become linear in
the state x = [x, y, x^1, y^1, ..., x^n, y^n] (eq. 11).

Prediction (eqs. 4-13), with a = theta_bar_k + G_bar_k::

    u_k = v_bar_k dt [cos a, sin a]                                   # eq. (5)
    G_k = dt [[cos a, -v_bar_k sin a], [sin a, v_bar_k cos a]]          # eq. (9)
    Q_k = diag(sigma_v^2, sigma_G^2 + sigma_theta^2)                    # eq. (10)
    x_{k+1|k} = x_{k|k} + [u_k; 0],  Sigma_{k+1|k} = Sigma_{k|k} + blkdiag(G_k Q_k G_k^T, 0)

Only the 2x2 robot block of the covariance changes: O(1), the map is not touched (the
increments are summed in Python floats and added to the state before anything reads it).

Observation (eqs. 14-22): each range-bearing detection (r_bar, phi_bar) is converted with the
compass into the Cartesian vector from the robot to the landmark::

    zeta = R(theta_bar) o + r_bar [cos, sin](theta_bar + phi_bar)      # eq. (14) + lever arm
    zeta = l_i - p + S_k^i vartheta^i = H^i x + noise                  # eqs. (18)-(22)
    H^i  = [-1, delta_{i-1}, ..., delta_{i-n}] (x) I_2                 # eq. (22)

with o the sensor lever arm (``FilterConfig.sensor_offset_m``; zero in the paper). The noise
covariance is S R S^T (eqs. 17, 18). With o = 0 it is exactly the paper's::

    S = [[cos(theta_bar + phi_bar), -r_bar sin(.)], [sin(.), r_bar cos(.)]],
    R = diag(sigma_r^2, sigma_phi^2 + sigma_theta^2).

With a lever arm the compass error also moves the sensor, so the noise vector is
[n_r, n_phi, n_theta] with Jacobians J_r = [cos, sin](.), J_phi = r_bar [-sin, cos](.) and
J_theta = J_phi + dR(theta)/dtheta o, and the noise covariance is
sigma_r^2 J_r J_r^T + sigma_phi^2 J_phi J_phi^T + sigma_theta^2 J_theta J_theta^T (which reduces
to S R S^T when o = 0).

Data update (Algorithm 1, line 1): detections are fused one by one (sequential KF). Since H^i
has one -I and one +I block, P H^T = P[:, l] - P[:, p] =: W (n x 2) and the innovation
covariance is P_pp + P_ll - P_pl - P_lp + S R S^T; the update Sigma -= W S_inn^-1 W^T is a
rank-2 update, O(n^2), done in place by BLAS ``dsyrk`` (V V^T with V = W L^-T,
S_inn = L L^T) on one triangle only: the covariance is stored as an n x n C-ordered block whose
*lower* triangle (row >= column) is the valid one, which halves the memory traffic of the
update (the cost at large n). Rows are read from that triangle (a row slice and a column
slice); every view (``covariance``, ``pose_cov``, ``landmark_covs``) is symmetric. No dense H is
ever built. Updates run with scipy's OpenBLAS limited to one thread
(:func:`lmkf.blas_threads.single_threaded`): a thread pool cannot speed up a rank-2 update and
slows it down badly on a loaded machine.

New landmarks (not in the paper, which does not say how the state grows): l = p + zeta is
linear in the state, so it is appended exactly (linear augmentation)::

    l_hat = p_hat + zeta,  P_ll = P_pp + S R S^T,  P_{l,*} = P_{p,*},  P_{l_j, l_k} = P_pp.

Association: known ids (the simulator's), or, with ``known_association=False`` or id -1, the
shared gated nearest neighbour of :mod:`lmkf.association` on the NIS of the Cartesian
innovation zeta - (l_hat - p_hat) (Bailey's rule, computed for the whole epoch against the
map before the epoch's updates, as in Bailey's ``data_associate``; new landmarks are appended
after the epoch's updates, which the linear model makes order-independent).

Steering (``use_steering``; the paper's setting is registered as ``lmkf_nosteer``)
----------------------------------------------------------------------------------
The paper's experiments run LMKF with G ignored (Section 3): "Our investigation shows that the
steering angle sensor G does not have much effect on the performance of LMKF SLAM; hence we
ignore G in the LMKF equations. [...] sigma_G affects only on the EKF and UnFS and
sigma_theta affects on LMKF." G then leaves the motion model *and* its noise: with
``use_steering=False`` (:class:`LMKFNoSteer`, registered as ``lmkf_nosteer``)::

    a = theta_bar_k,   Q_k = diag(sigma_v^2, sigma_theta^2)

(the robot is assumed to move along the compass heading). The error this makes is the true
steering angle itself, systematic rather than white, so the setting is not consistent on turns;
it is the paper's, and the sweeps measure what it costs against ``lmkf`` (G in the model, eq. 1,
Q_k of eq. 10). ``steering_noise_without_G=True`` keeps the variant this project ran before
(G out of u_k and G_k but sigma_G^2 still in Q_k, eq. 10 read literally): it is kept only to
reproduce rows stored by it, and as an ablation of whether a white sigma_G^2 inflation covers
some of the ignored-steering error. It is no one's published setting.

References
----------
M. Bahreinian et al., "Linear Model KF (LMKF) SLAM", Section 2, Algorithm 1 (the paper in
``../shared/paper``). T. Bailey, ekfslam_v1 (augmentation and association conventions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import blas, lapack

from lmkf_gym.lmkf.angles import wrap_scalar as _wrap
from lmkf_gym.lmkf.association import NEW, associate_known, associate_nearest, nis_and_logdet
from lmkf_gym.lmkf.blas_threads import single_threaded
from lmkf_gym.lmkf.blocks import diagonal_blocks
from lmkf_gym.lmkf.config import FilterConfig
from lmkf_gym.lmkf.estimator import Control, Detections, Estimator
from lmkf_gym.lmkf.validation import MAX_STEP_M, begin_update, check_control, check_step_length, real_number
from lmkf_gym.lmkf.whitened_update import whiten

_dsyrk = blas.dsyrk
_dpotrf = lapack.dpotrf

#: an innovation covariance with cond(S) above about this (tr^2 / det) makes the epoch check the
#: whole covariance by Cholesky (round-off in S^-1 grows with it); never reached at sane noise
STIFF_CONDITION = 1e10
#: relative floor of the 2x2 blocks' smaller eigenvalue (see LMKF._fix_blocks)
BLOCK_FLOOR = 1e-12
#: an epoch whose largest variance fell by more than this factor (a huge prior variance, e.g.
#: sigma_G = 10 rad over a 5 km step, pinned down by precise detections) has lost up to
#: eps * CANCELLATION_RATIO of its new scale to cancellation in P - V V^T: the epoch checks the
#: whole covariance by Cholesky (LMKF._check_health); never reached at sane noise
CANCELLATION_RATIO = 1e4


@dataclass(frozen=True)
class LMKFConfig(FilterConfig):
    """Configuration of :class:`LMKF` (the fields of :class:`FilterConfig` plus these).

    Attributes
    ----------
    use_steering : move along theta + G (eq. 1, default); False ignores G in the motion model
        and in its noise (the paper's experimental setting, ``lmkf_nosteer``; module docstring).
    steering_noise_without_G : with ``use_steering=False``, still add sigma_G^2 to the heading
        noise of Q_k (the project's earlier variant, not the paper's; module docstring).
    initial_position_std_m : standard deviation of the initial (x, y) (0: the known origin of
        the map frame, as in Bailey's simulator).
    initial_capacity : number of landmarks the covariance is preallocated for; it doubles
        when exceeded.
    """

    use_steering: bool = True
    steering_noise_without_G: bool = False
    initial_position_std_m: float = 0.0
    initial_capacity: int = 64

    def __post_init__(self):
        super().__post_init__()
        cls = type(self).__name__
        if not isinstance(self.use_steering, bool):
            raise ValueError(f"{cls}.use_steering must be True or False, got {self.use_steering!r}")
        if not isinstance(self.steering_noise_without_G, bool):
            raise ValueError(f"{cls}.steering_noise_without_G must be True or False, "
                             f"got {self.steering_noise_without_G!r}")
        if self.steering_noise_without_G and self.use_steering:
            raise ValueError(f"{cls}.steering_noise_without_G=True needs use_steering=False "
                             f"(with G in the model sigma_G^2 is in Q_k anyway, eq. 10)")
        v = real_number(cls, "initial_position_std_m", self.initial_position_std_m)
        object.__setattr__(self, "initial_position_std_m", v)
        if v < 0:
            raise ValueError(f"{cls}.initial_position_std_m must be a finite number >= 0, got {v!r}")
        c = self.initial_capacity
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 1:
            raise ValueError(f"{cls}.initial_capacity must be an integer >= 1, got {c!r}")
        object.__setattr__(self, "initial_capacity", int(c))


def _need_heading(value: float, where: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"LMKF needs a compass heading: {where} is {value!r}")
    return value


class LMKF(Estimator):
    """LMKF SLAM (Algorithm 1 of the paper); see the module docstring for the equations.

    Parameters
    ----------
    config : :class:`LMKFConfig` (defaults: the paper's Table 1 noise).

    Attributes
    ----------
    stats : :class:`lmkf.EstimatorStats` counters.
    """

    name = "lmkf"
    label = "LMKF"
    config_class = LMKFConfig
    has_heading_state = False  # theta is the compass input (eq. 5), not a state
    uses_compass = True
    map_fixed_in_predict = True  # eq. (5) moves only (x, y)
    has_estimate_row = True

    def __init__(self, config: LMKFConfig | None = None):
        super().__init__()
        if config is None:
            config = self.config_class()
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, "
                            f"got {type(config).__name__}")
        self.config = config
        c = config
        self._var_v = c.sigma_v_mps ** 2
        # sigma_G^2 of the motion noise: 0 when G is ignored (the paper's setting)
        self._var_G = c.sigma_G_rad ** 2 if (c.use_steering or c.steering_noise_without_G) else 0.0
        self._var_psi = self._var_G + c.sigma_theta_rad ** 2              # eq. (10)
        self._var_r = c.sigma_r_m ** 2
        self._var_phi = c.sigma_phi_rad ** 2
        self._var_theta = c.sigma_theta_rad ** 2
        self._offset = (float(c.sensor_offset_m[0]), float(c.sensor_offset_m[1]))
        self._has_offset = self._offset != (0.0, 0.0)
        self._use_G = bool(c.use_steering)
        self._cap = 2 + 2 * int(c.initial_capacity)
        self._buf = np.zeros(self._cap * self._cap)
        self._spare: np.ndarray | None = None
        self._xbuf = np.zeros(self._cap)
        self._n = 2
        self._set_views()
        self._x[0] = c.initial_pose[0]
        self._x[1] = c.initial_pose[1]
        var0 = c.initial_position_std_m ** 2
        self._P[0, 0] = var0
        self._P[1, 1] = var0
        self._theta = _wrap(float(c.initial_pose[2]))
        self._dx = self._dy = self._d00 = self._d01 = self._d11 = 0.0
        self._pending = False
        self._stiff = False
        self._peak = 0.0
        self._ids: list[int] = []
        self._id_to_index: dict[int, int] = {}

    # -- storage ------------------------------------------------------------------------
    def _set_views(self) -> None:
        n = self._n
        self._P = self._buf[: n * n].reshape(n, n)       # C-contiguous n x n view
        self._x = self._xbuf[:n]
        self._Ppp = self._P[0:2, 0:2]

    def _rows(self, i: int) -> np.ndarray:
        """Rows i, i + 1 of the symmetric covariance (2 x n, fresh) from its lower triangle."""
        P = self._P
        out = np.empty((2, self._n))
        out[0, :i + 1] = P[i, :i + 1]
        out[0, i + 1:] = P[i + 1:, i]
        out[1, :i + 2] = P[i + 1, :i + 2]
        out[1, i + 2:] = P[i + 2:, i + 1]
        return out

    def _robot_block(self) -> np.ndarray:
        """Symmetric 2x2 covariance of (x, y), a fresh array."""
        P = self._P
        return np.array([[P[0, 0], P[1, 0]], [P[1, 0], P[1, 1]]])

    def _grow(self, n_new: int) -> None:
        """Make room for ``n_new`` more state entries (the caller fills the new rows/columns).

        The covariance lives contiguously in the first n*n entries of a flat buffer (so BLAS
        can update it in place); growing re-lays it out into a spare buffer (O(n^2), like the
        augmentation itself). Capacity doubles when exceeded, so buffers are rarely allocated.
        """
        n, n2 = self._n, self._n + n_new
        if n2 > self._cap:
            self._cap = max(2 * self._cap, n2)
            xbuf = np.zeros(self._cap)
            xbuf[:n] = self._xbuf[:n]
            self._xbuf = xbuf
        size = self._cap * self._cap
        target = self._spare if self._spare is not None and self._spare.shape[0] >= size else np.empty(size)
        target[: n2 * n2].reshape(n2, n2)[:n, :n] = self._P
        old = self._buf
        self._buf = target
        self._spare = old if old.shape[0] >= size else None
        self._n = n2
        self._set_views()

    # -- models ---------------------------------------------------------------------------
    def _convert_lists(self, r, b, theta):
        """Converted measurements (eq. 14, lever arm included) and their noise covariances
        (eqs. 17, 18) as Python lists: zeta [(zx, zy)], R [(r00, r01, r01, r11)].

        Without a lever arm, R = S diag(var_r, var_phi + var_theta) S^T with
        S = [[c, -r s], [s, r c]] (c, s of theta + phi); with one, the compass error's
        Jacobian J_theta = J_phi + dR(theta)/dtheta o gets its own term (module docstring).
        Scalar math: epochs hold a handful of detections.
        """
        vr, vp, vt = self._var_r, self._var_phi, self._var_theta
        zl, Rl = [], []
        cos, sin = math.cos, math.sin
        if not self._has_offset:
            vw = vp + vt
            for ri, bi in zip(r, b):
                a = theta + bi
                c, s = cos(a), sin(a)
                va = vw * ri * ri
                r01 = (vr - va) * c * s
                zl.append((ri * c, ri * s))
                Rl.append((vr * c * c + va * s * s, r01, r01, vr * s * s + va * c * c))
            return zl, Rl
        ox, oy = self._offset
        ct, st = cos(theta), sin(theta)
        lx, ly = ct * ox - st * oy, st * ox + ct * oy              # R(theta) o
        for ri, bi in zip(r, b):
            a = theta + bi
            c, s = cos(a), sin(a)
            px, py = -ri * s, ri * c                               # d zeta / d phi
            tx, ty = px - ly, py + lx                              # d zeta / d theta
            r00 = vr * c * c + vp * px * px + vt * tx * tx
            r01 = vr * c * s + vp * px * py + vt * tx * ty
            r11 = vr * s * s + vp * py * py + vt * ty * ty
            zl.append((lx + ri * c, ly + ri * s))
            Rl.append((r00, r01, r01, r11))
        return zl, Rl

    def _convert(self, r, b, theta):
        """:meth:`_convert_lists` as arrays: zeta (m, 2) and R (m, 2, 2)."""
        r = np.asarray(r, dtype=float).reshape(-1)
        zl, Rl = self._convert_lists(r.tolist(), np.asarray(b, dtype=float).reshape(-1).tolist(), theta)
        m = r.shape[0]
        return np.array(zl, dtype=float).reshape(m, 2), np.array(Rl, dtype=float).reshape(m, 2, 2)

    # -- the two verbs --------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        """Prediction step of Algorithm 1 (eq. 13): O(1), only the robot block changes.

        u_k (eq. 5), G_k (eq. 9) and Q_k (eq. 10) with a = theta_bar + G_bar; without
        steering a = theta_bar and Q_k = diag(sigma_v^2, sigma_theta^2) (module docstring).
        G Q G^T is written out for the 2x2 block.
        """
        v, G = control.speed_mps, control.steering_rad
        if not (math.isfinite(v) and math.isfinite(G) and math.isfinite(dt) and dt > 0
                and abs(v) * dt <= MAX_STEP_M):
            check_control(control, dt)          # raises, naming the field
            check_step_length(v, dt)
        theta = _wrap(_need_heading(control.heading_rad, "Control.heading_rad"))
        self._theta = theta
        a = theta + G if self._use_G else theta
        c, s = math.cos(a), math.sin(a)
        vdt = v * dt
        qv = self._var_v * dt * dt               # G Q G^T, Q = diag(var_v, var_psi)
        qp = self._var_psi * vdt * vdt
        # The prediction only adds to x[0:2] and the robot block: the increments are summed
        # in Python floats and added to the state by _flush() before anything reads it.
        self._dx += vdt * c                      # u_k, eq. (5)
        self._dy += vdt * s
        self._d00 += qv * c * c + qp * s * s
        self._d01 += (qv - qp) * c * s
        self._d11 += qv * s * s + qp * c * c
        self._pending = True
        self.stats.predictions += 1

    def _flush(self) -> None:
        """Add the pending prediction increments to the state (x[0:2], the robot block)."""
        if self._pending:
            x, P = self._x, self._Ppp
            x[0] += self._dx
            x[1] += self._dy
            P[0, 0] += self._d00
            P[1, 0] += self._d01
            P[0, 1] += self._d01
            P[1, 1] += self._d11
            self._dx = self._dy = self._d00 = self._d01 = self._d11 = 0.0
            self._pending = False

    def update(self, detections: Detections) -> None:
        """Data update step of Algorithm 1: sequential updates, then new landmarks."""
        with single_threaded():   # rank-2 BLAS updates: a thread pool only slows them down
            self._update_epoch(detections)

    def _update_epoch(self, detections: Detections) -> None:
        self._flush()
        r, b, ids = begin_update(self, detections)
        if r.shape[0] == 0:
            return
        theta = _wrap(_need_heading(detections.heading_rad, "Detections.heading_rad"))
        self._theta = theta
        self._peak = float(self._P.diagonal().max())      # the epoch's largest prior variance
        zl, Rl = self._convert_lists(r.tolist(), b.tolist(), theta)
        decisions = self._associate(zl, Rl, ids)
        new = []
        for i, j in enumerate(decisions.tolist()):
            if j >= 0:
                self._update_one(j, zl[i], Rl[i])
            elif j == NEW:
                new.append(i)
            else:
                self.stats.associations_rejected += 1
        if new:
            self._add_new(new, zl, Rl, ids)
        self._check_health()
        self._P[0, 1] = self._P[1, 0]            # keep the robot block in full

    # -- update internals -----------------------------------------------------------------
    def _associate(self, zeta, Rz, ids):
        """Map index, NEW or DROP for each detection (known ids, or the shared NN).

        ``zeta`` (m, 2) and ``Rz`` (m, 2, 2), arrays or nested lists.
        """
        m = len(ids)
        if self.config.known_association:
            listed = ids.tolist()
            if all(i >= 0 for i in listed):   # every id known (the simulator's): no search
                get = self._id_to_index.get
                return np.array([get(i, NEW) for i in listed], dtype=np.int64)
        out = np.full(m, NEW, dtype=np.int64)
        if self.config.known_association:
            known = ids >= 0
            if known.any():
                out[known] = associate_known(ids[known], self._id_to_index)
            unknown = ~known
        else:
            unknown = np.ones(m, dtype=bool)
        if unknown.any() and self._n > 2:
            zeta = np.asarray(zeta, dtype=float).reshape(m, 2)
            Rz = np.asarray(Rz, dtype=float).reshape(m, 2, 2)
            nis, logdet = self._nis(zeta[unknown], Rz[unknown])
            out[unknown] = associate_nearest(nis, logdet, self.config.gate_reject, self.config.gate_augment)
        return out

    def _nis(self, zeta, Rz):
        """NIS and log det of the Cartesian innovations of m detections against every landmark."""
        n, P, x = self._n, self._P, self._x
        L = (n - 2) // 2
        lm = x[2:].reshape(L, 2)
        Pll = diagonal_blocks(P[2:, 2:], L)                      # (L, 2, 2)
        Pll[:, 0, 1] = Pll[:, 1, 0]                              # from the lower triangle
        Plp = P[2:, 0:2].reshape(L, 2, 2)
        Sl = Pll - Plp - np.swapaxes(Plp, 1, 2) + self._robot_block()
        nu = zeta[:, None, :] - (lm[None, :, :] - x[0:2])
        S = Sl[None, :, :, :] + Rz[:, None, :, :]
        return nis_and_logdet(nu, S)

    def _innovation_cov(self, li: int, R):
        """(s00, s01, s11) of P_pp + P_ll - P_pl - P_lp + R from the lower triangle."""
        it = self._P.item
        s00 = it(li, li) - 2.0 * it(li, 0) + it(0, 0) + R[0]
        s11 = it(li + 1, li + 1) - 2.0 * it(li + 1, 1) + it(1, 1) + R[3]
        s01 = it(li + 1, li) - it(li, 1) - it(li + 1, 0) + it(1, 0) + 0.5 * (R[1] + R[2])
        return s00, s01, s11

    def _gain_rows(self, li: int) -> np.ndarray:
        """W^T = (P H^T)^T = rows (l, l+1) minus rows (0, 1) of P (2 x n, fresh)."""
        P = self._P
        out = np.empty((2, self._n))
        out[0, :li + 1] = P[li, :li + 1]
        out[0, li + 1:] = P[li + 1:, li]
        out[1, :li + 2] = P[li + 1, :li + 2]
        out[1, li + 2:] = P[li + 2:, li + 1]
        out -= P[:, 0:2].T                      # columns 0, 1 = rows 0, 1 (lower triangle) ...
        out[1, 0] += P[0, 1] - P[1, 0]          # ... except P[0, 1], which may be stale
        return out

    def _update_one(self, j: int, zeta, R) -> None:
        """Sequential KF update with landmark j (Algorithm 1 loop body), rank-2 in place.

        ``zeta`` (2,) and ``R`` (4 entries of the 2x2 S R S^T) are Python sequences.
        """
        li = 2 + 2 * j
        s00, s01, s11 = self._innovation_cov(li, R)
        det = s00 * s11 - s01 * s01
        if not (s00 > 0 and det > 0 and math.isfinite(det)):
            self._repair()
            s00, s01, s11 = self._innovation_cov(li, R)
            det = s00 * s11 - s01 * s01
            if not (s00 > 0 and det > 0 and math.isfinite(det)):
                self.stats.detections_dropped += 1
                return
        tr = s00 + s11
        if tr * tr > STIFF_CONDITION * det:      # ill-conditioned S: check the whole P after the epoch
            self._stiff = True
        P, x = self._P, self._x
        Wt = self._gain_rows(li)
        # S_inn = L L^T (2x2 Cholesky); V^T = L^-1 W^T; P -= V V^T; x += V^T.T L^-1 nu
        xi = x.item
        nu0 = zeta[0] - (xi(li) - xi(0))
        nu1 = zeta[1] - (xi(li + 1) - xi(1))
        self._record_innovation((nu0, nu1), ((s00, s01), (s01, s11)))
        g0, g1, _ = whiten(s00, s01, s11, det, nu0, nu1, Wt)
        x += g0 * Wt[0] + g1 * Wt[1]
        # P -= V V^T on the lower triangle of P (= upper of the F-ordered P^T), in place
        _dsyrk(-1.0, Wt.T, 1.0, P.T, 0, 0, 1)    # (alpha, a, beta, c, trans, lower, overwrite_c)
        self.stats.detections_used += 1

    def _add_new(self, new, zeta, Rz, ids) -> None:
        """Append landmarks l = p + zeta with exact cross-covariances (linear augmentation).

        ``zeta`` and ``Rz`` are the lists of :meth:`_convert_lists`.
        """
        known = self.config.known_association
        first: dict[int, int] = {}
        add, later = [], []
        for i in new:
            tid = int(ids[i])
            if known and tid >= 0:
                if tid in first:
                    later.append(i)      # same new id twice in one epoch: update after adding
                    continue
                first[tid] = i
            add.append(i)
        k = len(add)
        n = self._n
        self._grow(2 * k)
        P, x = self._P, self._x
        za = np.array([zeta[i] for i in add], dtype=float)
        x[n:] = (za + x[0:2]).reshape(-1)                         # l = p + zeta
        P[n:, :n] = np.tile(self._rows(0)[:, :n], (k, 1))        # P_{l,*} = P_{p,*}
        P[n:, n:] = np.tile(self._robot_block(), (k, k))         # P_{l_j,l_k} = P_pp
        for q, i in enumerate(add):
            a = n + 2 * q
            R = Rz[i]
            P[a, a] += R[0]                                      # P_ll = P_pp + S R S^T
            P[a + 1, a] += R[2]
            P[a, a + 1] += R[1]
            P[a + 1, a + 1] += R[3]
            tid = int(ids[i])
            lid = tid if known else len(self._ids)
            self._ids.append(lid)
            if lid >= 0:
                self._id_to_index.setdefault(lid, len(self._ids) - 1)
        self.stats.landmarks_added += k
        if later:
            self._peak = max(self._peak, float(P.diagonal()[n:].max()))
        for i in later:
            self._update_one(self._id_to_index[int(ids[i])], zeta[i], Rz[i])

    # -- numerical health -----------------------------------------------------------------
    def _check_health(self) -> None:
        """After an epoch: repair the covariance if it is not finite, has a negative variance,
        or fails a Cholesky test, which runs after an ill-conditioned innovation covariance or
        when the epoch shrank the largest variance by more than ``CANCELLATION_RATIO`` (the
        round-off of P - V V^T is relative to the prior's scale, eps * P_prior, not to the
        posterior's); then make the robot block and every landmark block PSD relative to its
        own scale."""
        d = self._P.diagonal()
        total = float(np.add.reduce(self._x)) + float(np.add.reduce(d))   # NaN/inf anywhere -> not finite
        if not (math.isfinite(total) and d.min() >= 0):
            self._repair()
        elif ((self._stiff or self._peak > CANCELLATION_RATIO * float(d.max()))
              and not self._passes_cholesky()):
            self._repair()
        self._stiff = False
        self._fix_blocks()

    def _passes_cholesky(self) -> bool:
        """Cholesky of P + 1e-10 max(diag P) I (lower triangle only): True when P is PSD within
        1e-10 of its scale. O(n^3); run only after an ill-conditioned innovation covariance."""
        P = self._P
        A = np.tril(P)
        A.flat[:: self._n + 1] += 1e-10 * float(P.diagonal().max())
        _, info = _dpotrf(A.T, lower=0, overwrite_a=1, clean=0)   # A.T is F-ordered, upper = our lower
        return info == 0

    def _fix_blocks(self) -> None:
        """Make every 2x2 diagonal block (robot, landmarks) PSD within 1e-12 of its own largest
        eigenvalue by adding to its diagonal (which keeps the whole P PSD); counted as a repair.

        The rank-2 update is exact relative to the *whole* covariance's scale, but a block much
        smaller than the rest (a landmark or robot variance shrunk by a precise update) can
        lose its positivity to round-off in the subtraction."""
        P = self._P
        d = P.diagonal()
        a, c = d[0::2], d[1::2]
        b = P.diagonal(-1)[0::2]                     # P[2i+1, 2i]: the lower triangle
        half = 0.5 * (a + c)
        rad = np.hypot(0.5 * (a - c), b)
        low = half - rad
        bad = low < -BLOCK_FLOOR * (half + rad)
        if bad.any():
            idx = np.flatnonzero(bad)
            add = BLOCK_FLOOR * (half[idx] + rad[idx]) - low[idx]
            P.flat[2 * idx * (self._n + 1)] += add
            P.flat[(2 * idx + 1) * (self._n + 1)] += add
            self.stats.covariance_repairs += int(idx.size)

    def _repair(self) -> None:
        """Make the covariance symmetric PSD again (counted in ``stats.covariance_repairs``).

        Non-finite entries are zeroed, the matrix symmetrised and its eigenvalues clipped at a
        small positive floor; a non-finite mean entry is reset to the robot position (a
        landmark) or kept from the last finite value. Rare: O(n^3).
        """
        self.stats.covariance_repairs += 1
        self._flush()
        P, x = self._P, self._x
        bad_x = ~np.isfinite(x)
        if bad_x.any():
            x[bad_x] = 0.0
        S = self.covariance
        np.nan_to_num(S, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        w, V = np.linalg.eigh(S)
        floor = 1e-12 * float(np.abs(w).max(initial=0.0))      # relative to P's own scale
        w = np.maximum(w, floor)
        S = (V * w) @ V.T
        P[:] = 0.5 * (S + S.T)

    # -- read-only views --------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """[x, y, theta_bar]: the position estimate and the compass reading last used."""
        self._flush()
        xi = self._x.item
        return np.array((xi(0), xi(1), self._theta))

    @property
    def pose_cov(self) -> np.ndarray:
        """2x2 covariance of (x, y) (LMKF has no heading state)."""
        self._flush()
        return self._robot_block()

    @property
    def position_cov(self) -> np.ndarray:
        self._flush()
        return self._robot_block()

    def estimate_row(self) -> tuple:
        """(x, y, theta, P_xx, P_xy, P_yy) as Python floats: the allocation-free fast path of
        :func:`lmkf.replay` (equal to :attr:`pose` and :attr:`position_cov`)."""
        it = self._P.item
        xi = self._x.item
        return (xi(0) + self._dx, xi(1) + self._dy, self._theta, it(0, 0) + self._d00,
                it(1, 0) + self._d01, it(1, 1) + self._d11)

    @property
    def landmark_ids(self) -> np.ndarray:
        return np.array(self._ids, dtype=np.int64)

    @property
    def landmark_means(self) -> np.ndarray:
        return self._x[2:].reshape(-1, 2).copy()

    @property
    def landmark_covs(self) -> np.ndarray:
        L = (self._n - 2) // 2
        out = diagonal_blocks(self._P[2:, 2:], L)    # a fresh array
        out[:, 0, 1] = out[:, 1, 0]
        return out

    @property
    def state_size(self) -> int:
        return self._n

    @property
    def mean(self) -> np.ndarray:
        """The whole state mean [x, y, landmarks] (eq. 11), a copy."""
        self._flush()
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """The whole state covariance Sigma, a symmetric copy (n x n), from the lower triangle."""
        self._flush()
        low = np.tril(self._P)
        return low + np.tril(self._P, -1).T


@dataclass(frozen=True)
class LMKFNoSteerConfig(LMKFConfig):
    """:class:`LMKFConfig` with ``use_steering=False``: the paper's experimental setting."""

    use_steering: bool = False

    def __post_init__(self):
        super().__post_init__()
        if self.use_steering:
            raise ValueError(f"{type(self).__name__}.use_steering must be False (lmkf_nosteer ignores "
                             f"G by definition; the estimator with G is 'lmkf')")


class LMKFNoSteer(LMKF):
    """LMKF as the paper ran it: G out of the motion model and out of its noise.

    a = theta_bar_k, Q_k = diag(sigma_v^2, sigma_theta^2): "we ignore G in the LMKF equations
    [...] sigma_G affects only on the EKF and UnFS" (Section 3; module docstring).
    """

    name = "lmkf_nosteer"
    label = "LMKF (paper, no G)"
    config_class = LMKFNoSteerConfig
