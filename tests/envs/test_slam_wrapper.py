"""envs.SlamObservation: the estimate as the observation, call order, failures."""

import math

import numpy as np
import pytest

import lmkf_gym.lmkf as lmkf
from lmkf_gym.envs.car_nav import CarNavEnv
from lmkf_gym.envs.slam_wrapper import SlamObservation
from lmkf_gym.lmkf.estimator import Control, Detections
from lmkf_gym.lmkf.noise import NoiseConfig

ROUTE_M = 40.0


class _Recorder:
    """Keeps the raw observations the wrapper receives (wraps CarNav's step/reset)."""

    def __init__(self, nav):
        self.raw = []
        reset, step = nav.reset, nav.step

        def rec_reset(**kw):
            out = reset(**kw)
            self.raw.append(out[0])
            return out

        def rec_step(a):
            out = step(a)
            self.raw.append(out[0])
            return out

        nav.reset, nav.step = rec_reset, rec_step


def _drive(env, n, speed=2.0, steer=0.08, seed=3, check=None):
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    if check:
        check(obs, info)
    for k in range(n):
        obs, r, term, trunc, info = env.step(np.array([speed, steer if k > 30 else 0.0]))
        out.append((obs, info))
        if check:
            check(obs, info)
        if term or trunc:
            break
    return out


def _nav(**kw):
    kw.setdefault("route_length_m", ROUTE_M)
    return CarNavEnv("open_loop", kw.pop("noise", NoiseConfig()), **kw)


@pytest.mark.parametrize("name", lmkf.slam_estimators())
def test_observation_equals_estimator_state(name):
    """Every step, for every estimator: also pins MAP_FIXED_IN_PREDICT (the map of those
    estimators is read back only after updates)."""
    env = SlamObservation(_nav(), name, k_landmarks=3)

    def check(obs, info):
        est = env.estimator
        pose = est.pose
        np.testing.assert_array_equal(obs["pose"][:2], pose[:2])
        np.testing.assert_array_equal(obs["position_cov"].reshape(2, 2), est.position_cov)
        if est.pose_cov.shape == (3, 3):
            assert obs["pose"][2] == pose[2]
            assert obs["heading_var"][0] == est.pose_cov[2, 2]
        else:
            assert obs["heading_var"][0] == pytest.approx(est.config.sigma_theta_rad ** 2)
        n = est.n_landmarks
        m = min(n, 3)
        assert obs["landmarks_mask"].sum() == m
        th = obs["pose"][2]
        R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        rel = (est.landmark_means - pose[:2]) @ R
        order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[:m]
        lm, lm_cov = obs["landmarks"].reshape(3, 2), obs["landmarks_cov"].reshape(3, 2, 2)
        np.testing.assert_allclose(lm[:m], rel[order], atol=1e-12)
        np.testing.assert_allclose(lm_cov[:m], R.T @ est.landmark_covs[order] @ R, atol=1e-15)
        assert not lm[m:].any() and not lm_cov[m:].any()
        assert env.observation_space.contains(obs)

    _drive(env, 90, check=check)
    assert env.estimator.n_landmarks > 3


def test_lmkf_heading_is_the_current_compass_reading():
    nav = _nav()
    rec = _Recorder(nav)
    env = SlamObservation(nav, "lmkf")
    for (obs, _), raw in zip(_drive(env, 50), rec.raw):
        assert obs["pose"][2] == raw["heading"][0]
        assert obs["speed"][0] == raw["speed"][0] and obs["steering"][0] == raw["steering"][0]


def test_estimator_is_fed_in_the_documented_order():
    """A shadow estimator fed by hand (predict with the odometry that arrives with o_k and the
    compass of o_{k-1}, then the compass of o_k, then update on epochs: lmkf.feeding's order)
    ends bit-identical to the wrapper's."""
    nav = _nav()
    rec = _Recorder(nav)
    env = SlamObservation(nav, "ekf_compass")
    steps = _drive(env, 70)
    shadow = lmkf.make_estimator("ekf_compass", lmkf.estimator_class("ekf_compass").config_class.matching(
        nav.noise, wheelbase_m=nav.wheelbase_m, initial_pose=tuple(steps[0][1]["true_pose"])))
    for k, raw in enumerate(rec.raw):
        if k:
            prev = rec.raw[k - 1]
            shadow.predict(Control(raw["speed"][0], raw["steering"][0], prev["heading"][0]), nav.dt)
        shadow.compass(raw["heading"][0])
        if raw["epoch"][0]:
            m = raw["det_mask"] == 1
            shadow.update(Detections(raw["det_range"][m], raw["det_bearing"][m], raw["det_id"][m],
                                     heading_rad=raw["heading"][0]))
    np.testing.assert_array_equal(shadow.pose, env.estimator.pose)
    np.testing.assert_array_equal(shadow.landmark_means, env.estimator.landmark_means)
    np.testing.assert_array_equal(steps[-1][0]["pose"], shadow.pose)


def test_observation_arrays_are_fresh_every_step():
    env = SlamObservation(_nav(), "lmkf")
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(np.array([1.0, 0.0]))
    for key in obs0:
        assert not np.shares_memory(obs0[key], obs1[key]), key
    saved = {k: v.copy() for k, v in obs1.items()}
    obs1["pose"][:] = 99.0
    obs2, *_ = env.step(np.array([1.0, 0.0]))
    assert not np.any(obs2["pose"] == 99.0)
    assert not np.shares_memory(obs2["pose"], env.estimator.pose)
    assert saved["speed"] == obs1["speed"]


def test_info_reports_truth_errors_and_timing():
    from lmkf_gym.lmkf.metrics import landmark_errors

    env = SlamObservation(_nav(), "lmkf", timing_info=True)
    steps = _drive(env, 45)
    obs, info = steps[-1]
    est = env.estimator
    assert info["landmark_rmse_m"] == pytest.approx(
        landmark_errors(est.landmark_ids, est.landmark_means, env.unwrapped.scenario.landmarks).rmse_m, rel=1e-12)
    assert info["position_error_m"] == pytest.approx(np.hypot(*(obs["pose"][:2] - info["true_pose"][:2])))
    assert info["landmark_rmse_m"] > 0 and info["landmarks_mapped"] == env.estimator.n_landmarks
    assert info["nees"] >= 0 and math.isfinite(info["nees"])
    assert info["estimator_ms"] > 0
    assert info["estimator_failed"] is False and info["estimator_failure"] == ""


def test_unknown_estimator_raises_value_error_listing_names():
    with pytest.raises(ValueError) as exc:
        SlamObservation(_nav(), "kalman9000")
    for name in lmkf.ESTIMATORS:
        assert name in str(exc.value)


def test_unknown_estimator_config_field_raises_value_error():
    with pytest.raises(ValueError, match="n_particlez"):
        SlamObservation(_nav(), "unfs", n_particlez=3)


def test_estimator_config_reaches_the_estimator_and_noise_is_matched():
    noise = NoiseConfig.from_degrees(sigma_theta_deg=3.0)
    env = SlamObservation(_nav(noise=noise), "lmkf", use_steering=False)
    env.reset(seed=0)
    cfg = env.estimator.config
    assert cfg.use_steering is False
    assert cfg.sigma_theta_rad == pytest.approx(math.radians(3.0))
    assert cfg.wheelbase_m == env.unwrapped.wheelbase_m


class _Failing(lmkf.Estimator):
    """Dead reckoning that raises (or turns NaN) at its n-th update."""

    name = "failing"

    def __init__(self, fail_at=2, mode="raise"):
        super().__init__()
        self.fail_at, self.mode, self.n, self.p = fail_at, mode, 0, np.zeros(3)
        self.P = np.eye(3) * 1e-4

    def predict(self, control, dt):
        th = control.heading_rad
        self.p = self.p + [control.speed_mps * dt * math.cos(th), control.speed_mps * dt * math.sin(th), 0]
        self.p[2] = th

    def update(self, detections):
        self.n += 1
        if self.n >= self.fail_at:
            if self.mode == "raise":
                raise np.linalg.LinAlgError("innovation covariance is singular")
            if self.mode == "nan":
                self.p[0] = np.nan
            else:
                self.P = np.eye(3) * 1e9

    pose = property(lambda s: s.p.copy())
    pose_cov = property(lambda s: s.P.copy())
    landmark_ids = property(lambda s: np.zeros(0, dtype=np.int64))
    landmark_means = property(lambda s: np.zeros((0, 2)))
    landmark_covs = property(lambda s: np.zeros((0, 2, 2)))
    state_size = property(lambda s: 3)


@pytest.mark.parametrize("mode,reason", [("raise", "raised LinAlgError: innovation covariance is singular"),
                                         ("nan", "non-finite"), ("huge", "position variance")])
def test_failing_estimator_truncates_with_estimator_failed(mode, reason):
    env = SlamObservation(_nav(), _Failing(fail_at=2, mode=mode))
    obs, info = env.reset(seed=0)
    assert not info["estimator_failed"]
    for k in range(100):
        obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
        if trunc:
            break
    assert trunc and not term
    assert k == 19  # the second update is at step 20 (every 2 s at 10 Hz, the first at reset)
    assert info["estimator_failed"] is True
    assert reason in info["estimator_failure"]
    assert env.observation_space.contains(obs) and np.all(np.isfinite(obs["pose"]))
    # the next episode starts from a fresh copy of the estimator as given
    obs, info = env.reset(seed=1)
    assert not info["estimator_failed"] and env.estimator.n == 1


def test_wraps_the_raw_carsensors_env_from_gym_make():
    import gymnasium as gym

    import lmkf_gym.envs as envs  # noqa: F401

    env = SlamObservation(gym.make("LMKF/CarSensors-v0", scenario="open_loop"), "lmkf")
    obs, info = env.reset(seed=0)
    for _ in range(25):
        obs, r, term, trunc, info = env.step(np.array([2.0, 0.0]))
    assert r == 0.0 and not (term or trunc)  # the raw env has no task
    assert env.estimator.n_landmarks > 0 and info["position_error_m"] < 1.0
    np.testing.assert_array_equal(env.route.waypoints, env.unwrapped.scenario.waypoints)


def test_unknown_association_matches_the_map_to_the_truth_by_position():
    env = SlamObservation(_nav(), "ekf_compass", known_association=False)
    steps = _drive(env, 60)
    info = steps[-1][1]
    assert env.estimator.config.known_association is False
    assert 0 < info["landmark_rmse_m"] < 1.0
    assert info["landmarks_mapped"] > 0


@pytest.mark.parametrize("name", ["lmkf", "ekf"])
def test_live_wrapper_equals_lmkf_replay_of_the_same_run(name):
    """Noise off, the same driver on ground truth: the wrapper's estimates step by step equal
    lmkf.replay over the log envs.record_log made of that run (one call order, one semantics)."""
    from lmkf_gym.agents import WaypointFollower
    from lmkf_gym.envs import record_log
    from lmkf_gym.envs.car_sensors import CarSensorsEnv
    from lmkf_gym.envs.car_nav import shortened_scenario

    sc = shortened_scenario("open_loop", route_length_m=40.0)
    clean = NoiseConfig.noiseless()
    log = record_log(sc, WaypointFollower(sc.waypoints, 2.0), noise=clean, max_steps=120)
    env = SlamObservation(CarSensorsEnv(sc, clean, max_detections=256), name)
    obs, info = env.reset(seed=0)
    follower = WaypointFollower(sc.waypoints, 2.0)
    poses = [obs["pose"]]
    for _ in range(log.n_steps - 1):
        obs, _, _, _, info = env.step(follower.act(info["true_pose"], env.unwrapped.dt))
        poses.append(obs["pose"])
    res = lmkf.replay(log, lmkf.make_estimator(name, env.estimator.config))
    # the live readings pass through the noise model with sigma 0 (x + 0 n, angles wrapped),
    # which may change a last bit: equal to 1e-9, not bit for bit
    np.testing.assert_allclose(np.array(poses)[:, :2], res.pose[:, :2], rtol=0, atol=1e-9)
    assert res.map_means.shape == env.estimator.landmark_means.shape


def test_reset_seed_seeds_the_particle_filter_draws():
    """UnFS's own random draws follow reset(seed=...): same seed, same episode; another seed,
    other draws (the sensor noise of the same seed is the same for every estimator)."""
    env = SlamObservation(_nav(), "unfs")
    env.reset(seed=5)
    s5 = env.estimator.config.seed
    a = [o["pose"].copy() for o, _ in _drive(env, 40, seed=5)]
    b = [o["pose"].copy() for o, _ in _drive(env, 40, seed=5)]
    assert env.estimator.config.seed == s5
    np.testing.assert_array_equal(np.array(a), np.array(b))
    env.reset(seed=6)
    assert env.estimator.config.seed != s5
    fixed = SlamObservation(_nav(), "unfs", seed=11)  # an explicit estimator seed wins
    fixed.reset(seed=5)
    assert fixed.estimator.config.seed == 11
