"""The one feeding loop (lmkf.feeding.Feeder): every step's estimate holds all of that step's
data, for ekf_compass too (issue 23 sec. 5), checked against a dense reference at every step."""

import math

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.estimator import Detections
from lmkf_gym.lmkf.feeding import Feeder
from lmkf_gym.lmkf.replay import build_estimator
import gaussian_slam_helpers as H


class DenseEKFCompass:
    """Bailey's EKF-SLAM with the heading update, written densely from the equations (full x, P;
    known association, sequential updates, new landmarks after the updates from the updated
    pose); the compass of step k fused first, then step k's detections."""

    def __init__(self, cfg):
        self.D = cfg.wheelbase_m
        self.Q = np.diag([cfg.sigma_v_mps ** 2, cfg.sigma_G_rad ** 2])
        self.R = np.diag([cfg.sigma_r_m ** 2, cfg.sigma_phi_rad ** 2])
        self.var_theta = cfg.sigma_theta_rad ** 2
        self.x = np.array(cfg.initial_pose, dtype=float)
        self.P = np.zeros((3, 3))
        self.index = {}

    def compass(self, h):
        S = self.P[2, 2] + self.var_theta
        K = self.P[:, 2] / S
        self.x = self.x + K * H.wrap(h - self.x[2])
        self.x[2] = H.wrap(self.x[2])
        self.P = self.P - np.outer(K, self.P[2, :])

    def update(self, r, b, ids):
        new = []
        for rr, bb, i in zip(r, b, ids):
            if i not in self.index:
                new.append((rr, bb, i))
                continue
            j = 3 + 2 * self.index[i]
            px, py, th = self.x[:3]
            dx, dy = self.x[j] - px, self.x[j + 1] - py
            q = dx * dx + dy * dy
            d = math.sqrt(q)
            Hm = np.zeros((2, self.x.size))
            Hm[:, :3] = [[-dx / d, -dy / d, 0.0], [dy / q, -dx / q, -1.0]]
            Hm[:, j:j + 2] = [[dx / d, dy / d], [-dy / q, dx / q]]
            nu = np.array([rr, bb]) - H.h_obs(self.x[:3], self.x[j:j + 2])
            nu[1] = H.wrap(nu[1])
            S = Hm @ self.P @ Hm.T + self.R
            K = self.P @ Hm.T @ np.linalg.inv(S)
            self.x = self.x + K @ nu
            self.x[2] = H.wrap(self.x[2])
            self.P = self.P - K @ S @ K.T
        for rr, bb, i in new:
            th = self.x[2]
            s, c = math.sin(th + bb), math.cos(th + bb)
            Gv = np.array([[1.0, 0.0, -rr * s], [0.0, 1.0, rr * c]])
            Gz = np.array([[c, -rr * s], [s, rr * c]])
            n = self.x.size
            self.x = np.r_[self.x, H.g_init(self.x[:3], (rr, bb))]
            P = np.zeros((n + 2, n + 2))
            P[:n, :n] = self.P
            P[n:, n:] = Gv @ self.P[:3, :3] @ Gv.T + Gz @ self.R @ Gz.T
            P[n:, :n] = Gv @ self.P[:3, :]
            P[:n, n:] = P[n:, :n].T
            self.P = P
            self.index[i] = len(self.index)

    def predict(self, v, G, dt):
        th = self.x[2]
        a = th + G
        s, c = math.sin(a), math.cos(a)
        Gv = np.array([[1.0, 0.0, -v * dt * s], [0.0, 1.0, v * dt * c], [0.0, 0.0, 1.0]])
        Gu = np.array([[dt * c, -v * dt * s], [dt * s, v * dt * c],
                       [dt * math.sin(G) / self.D, v * dt * math.cos(G) / self.D]])
        self.x[:3] = H.f_motion(self.x[:3], v, G, dt, self.D)
        self.P[:3, :3] = Gv @ self.P[:3, :3] @ Gv.T + Gu @ self.Q @ Gu.T
        self.P[:3, 3:] = Gv @ self.P[:3, 3:]
        self.P[3:, :3] = self.P[:3, 3:].T


def test_replay_records_ekf_compass_after_all_of_each_steps_data_as_a_dense_reference_does():
    """At every step, also between observation epochs (where the old loop recorded the estimate
    before that step's compass, up to 0.03 m off), the recorded pose and (x, y) covariance equal
    the dense reference's after that step's compass and detections."""
    log = H.loop_log(n_landmarks=15, n_steps=600, seed=2)
    res = lmkf.replay(log, "ekf_compass")
    est = build_estimator("ekf_compass", log)
    ref = DenseEKFCompass(est.config)
    epoch_of = {int(k): j for j, k in enumerate(log.obs_steps)}
    between = 0
    for k in range(log.n_steps):
        ref.compass(log.heading[k])
        if k in epoch_of:
            _, r, b, ids = log.epoch(epoch_of[k])
            ref.update(r.tolist(), b.tolist(), ids.tolist())
        else:
            between += 1
        np.testing.assert_allclose(res.pose[k, :2], ref.x[:2], rtol=0, atol=1e-9, err_msg=f"step {k}")
        np.testing.assert_allclose(res.pose[k, 2], ref.x[2], rtol=0, atol=1e-11, err_msg=f"step {k}")
        np.testing.assert_allclose(res.position_cov[k], ref.P[:2, :2], rtol=1e-8, atol=1e-14,
                                   err_msg=f"step {k}")
        ref.predict(log.speed[k], log.steering[k], log.dt[k])
    assert between > 400  # most steps lie between epochs: the case the old order got wrong


def test_the_feeder_fuses_the_compass_before_the_detections_only_for_a_heading_measurement():
    calls = []

    class Spy(lmkf.estimator_class("lmkf")):
        def compass(self, h):
            calls.append("compass")

        def update(self, d):
            calls.append("update")

        def predict(self, c, dt):
            calls.append("predict")

    est = Spy(lmkf.estimator_class("lmkf").config_class())
    f = Feeder(est)
    f.data(0.1, Detections(np.zeros(0), np.zeros(0), np.zeros(0, dtype=int), 0.1))
    f.motion(1.0, 0.0, 0.1, 0.1)
    assert calls == ["update", "predict"]          # LMKF: the compass is an input, not fused
    Spy.compass_is_measurement = True
    calls.clear()
    f = Feeder(est)
    f.data(0.1, Detections(np.zeros(0), np.zeros(0), np.zeros(0, dtype=int), 0.1))
    f.data(0.2)
    f.motion(1.0, 0.0, 0.2, 0.1)
    assert calls == ["compass", "update", "compass", "predict"]


def test_a_wrapped_ekf_compass_records_what_the_bare_one_records():
    """The perception sweeps wrap estimators (lmkf.perception.audit.AuditedEstimator): the
    wrapper's copied capability must reach the feeder, so the wrapped ekf_compass also fuses
    each step's compass before recording (it used to fall back to fusing it in predict)."""
    from lmkf_gym.lmkf.perception.audit import AuditedEstimator
    log = H.loop_log(n_landmarks=15, n_steps=300, seed=2)
    bare = lmkf.replay(log, "ekf_compass")
    wrapped = lmkf.replay(log, AuditedEstimator(build_estimator("ekf_compass", log)))
    np.testing.assert_array_equal(wrapped.pose, bare.pose)
    np.testing.assert_array_equal(wrapped.position_cov, bare.position_cov)
