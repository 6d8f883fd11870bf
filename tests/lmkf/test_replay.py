"""lmkf.replay: call order, reproducibility, configuration from the log, errors, summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.estimator import Estimator
from lmkf_gym.lmkf.lmkf_filter import LMKF
from lmkf_gym.lmkf.replay import build_estimator
from lmkf_scenes import square_log
from lmkf_gym.envs.sensor_noise import with_noise


class Recorder(Estimator):
    """Dead-reckoning stub that records the calls it receives."""

    name = "recorder"

    def __init__(self, fail_at=None):
        super().__init__()
        self.calls, self.fail_at, self._p = [], fail_at, np.zeros(3)

    def predict(self, control, dt):
        self.calls.append(("predict", control.speed_mps, control.heading_rad))
        if self.fail_at is not None and self.stats.predictions == self.fail_at:
            raise FloatingPointError("diverged")
        self.stats.predictions += 1
        self._p = self._p + [dt, 0.0, 0.0]

    def update(self, detections):
        self.calls.append(("update", len(detections), detections.heading_rad))
        self.stats.updates += 1
        self._p = self._p + [0.0, 1.0, 0.0]

    pose = property(lambda self: self._p.copy())
    pose_cov = property(lambda self: np.eye(2))
    landmark_ids = property(lambda self: np.zeros(0, dtype=np.int64))
    landmark_means = property(lambda self: np.zeros((0, 2)))
    landmark_covs = property(lambda self: np.zeros((0, 2, 2)))
    state_size = property(lambda self: 3)


def test_update_then_record_then_predict_each_step():
    log = square_log(100)
    rec = Recorder()
    res = lmkf.replay(log, rec)
    ops = [c[0] for c in rec.calls]
    assert ops.count("predict") == log.n_steps and ops.count("update") == log.obs_steps.size
    assert ops[:2] == ["update", "predict"]
    # the estimate of step k includes the update of step k but not the prediction of step k
    k = int(log.obs_steps[1])
    assert res.pose[k, 1] == 2.0 and res.pose[k, 0] == pytest.approx(k * 0.1)
    # the compass of step k reaches both calls
    assert rec.calls[0][2] == log.heading[0] == rec.calls[1][2]


def test_same_seed_same_result_bit_for_bit_and_seeds_differ():
    log = square_log(600)
    a = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 11), "lmkf", seed=11)
    b = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 11), "lmkf", seed=11)
    c = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 12), "lmkf", seed=12)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.position_cov, b.position_cov)
    assert np.array_equal(a.map_means, b.map_means)
    sa, sb = a.summary(), b.summary()
    del sa["runtime_s"], sb["runtime_s"], sa["ms_per_step"], sb["ms_per_step"]
    assert sa == sb
    assert not np.array_equal(a.pose, c.pose)


def test_named_estimator_is_configured_from_the_log():
    log = square_log(300)
    noise = lmkf.NoiseConfig.from_degrees(sigma_theta_deg=3.0)
    res = lmkf.replay(with_noise(log, noise, 0), "lmkf", seed=0, estimator_config=dict(use_steering=False))
    cfg = res.config
    assert cfg["sigma_theta_rad"] == pytest.approx(noise.sigma_theta_rad)
    assert cfg["use_steering"] is False
    assert cfg["wheelbase_m"] == log.wheelbase_m
    assert cfg["initial_pose"] == pytest.approx(list(log.true_pose[0]))
    est = build_estimator("lmkf", log, noise)
    assert isinstance(est, LMKF) and est.config.sigma_theta_rad == pytest.approx(noise.sigma_theta_rad)


def test_result_shapes_metrics_and_json_summary():
    log = square_log(400)
    res = lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 2), "lmkf", seed=2)
    K = log.n_steps
    assert res.pose.shape == (K, 3) and res.position_cov.shape == (K, 2, 2)
    assert res.position_error.shape == (K,) and res.nees.shape == (K,)
    assert res.map_means.shape == (res.map_ids.size, 2) and res.map_covs.shape == (res.map_ids.size, 2, 2)
    for key in ("rmse_position_m", "max_position_error_m", "rmse_landmarks_m", "nees_mean", "ms_per_step",
                "landmarks"):
        assert key in res.metrics
    s = res.summary()
    assert all(isinstance(v, float) for v in s.values())
    json.dumps(s)
    err = np.hypot(*(res.pose[:, :2] - log.true_pose[:, :2]).T)
    assert res.metrics["rmse_position_m"] == pytest.approx(np.sqrt(np.mean(err ** 2)))
    assert res.metrics["max_position_error_m"] == pytest.approx(err.max())


def test_estimator_errors_propagate_with_the_step_in_the_message():
    log = square_log(100)
    with pytest.raises(FloatingPointError, match=r"step 37 \(t = 3\.700 s\): diverged"):
        lmkf.replay(log, Recorder(fail_at=37))


def test_bad_arguments():
    log = square_log(100)
    with pytest.raises(TypeError):   # replay draws no noise: envs.sensor_noise.with_noise does, before
        lmkf.replay(log, "lmkf", lmkf.NoiseConfig())
    with pytest.raises(ValueError, match="valid choices"):
        lmkf.replay(with_noise(log, lmkf.NoiseConfig(), 0), "kalman", seed=0)
    with pytest.raises(ValueError, match="by name"):
        lmkf.replay(log, LMKF(), estimator_config=dict(use_steering=False))
    with pytest.raises(TypeError):
        lmkf.replay(log, 3)


def test_reference_positions_are_scored_when_present():
    import dataclasses
    log = square_log(200)
    steps = np.arange(0, log.n_steps, 10)
    log = dataclasses.replace(log, ref_step=steps, ref_xy=log.true_pose[steps, :2] + [1.0, 0.0])
    res = lmkf.replay(with_noise(log, lmkf.NoiseConfig.noiseless(), 0), "lmkf", seed=0)
    assert res.metrics["rmse_ref_m"] == pytest.approx(1.0, abs=0.05)
