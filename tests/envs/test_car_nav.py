"""LMKF/CarNav-v0 and LMKF/CarSlamNav-v0: task, reward, episode end, ecosystem behaviour."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)
import lmkf_gym.models as models
from lmkf_gym.agents import EstimateFollower
from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.lmkf.noise import NoiseConfig

SHORT = dict(scenario="open_loop", route_length_m=30.0)


def _follow(env, speed=3.0, seed=0, max_steps=100_000):
    """The waypoint follower on the estimate to the end of the episode; returns the last step."""
    obs, info = env.reset(seed=seed)
    follower = EstimateFollower(speed)
    total = 0.0
    for k in range(max_steps):
        obs, reward, term, trunc, info = env.step(follower.act(obs, env.unwrapped.dt))
        total += reward
        if term or trunc or follower.done:
            break
    return dict(obs=obs, info=info, terminated=term, truncated=trunc, steps=k + 1, total=total,
                follower_done=follower.done)


def test_noise_off_lmkf_in_the_loop_reaches_the_goal_of_open_loop():
    """The whole open_loop route (577 m) driven on the LMKF estimate alone, noise off."""
    env = CarSlamNavEnv("lmkf", "open_loop", NoiseConfig.noiseless())
    assert env.route.length == pytest.approx(models.load_scenario("open_loop").path_length)
    out = _follow(env, speed=3.0)
    assert out["terminated"] and out["info"]["goal_reached"], out["info"]
    assert not out["info"]["collision"] and not out["info"]["estimator_failed"]
    assert out["info"]["progress_m"] > env.route.length - env.unwrapped.goal_radius_m
    # reward = true progress + goal bonus
    assert out["total"] == pytest.approx(out["info"]["progress_m"] + env.unwrapped.goal_bonus, abs=1e-6)
    # driving ~192 s at 3 m/s: the estimate stays close to the truth
    assert out["info"]["position_error_m"] < 1.0


def test_collision_with_a_tree_terminates_with_the_penalty():
    sc = models.Scenario(name="tree_ahead", waypoints=[[0, 0], [30, 0]], landmarks=[[8.0, 0.0], [20, 10]],
                         landmark_radii=[0.5, 0.5], start_pose=[0, 0, 0])
    env = CarNavEnv(sc, NoiseConfig.noiseless(), collision_penalty=50.0)
    env.reset(seed=0)
    total = 0.0
    for k in range(200):
        _, reward, term, trunc, info = env.step(np.array([2.0, 0.0]))
        total += reward
        if term or trunc:
            break
    assert term and not trunc and info["collision"] and not info["goal_reached"]
    assert reward < -40.0
    assert total == pytest.approx(info["progress_m"] - 50.0, abs=1e-6)


def test_cross_track_shaping_prices_the_true_offset_per_second():
    """A car driving parallel to the route 1.5 m off it loses w * 1.5 * dt a step, and the
    term is zero at the default weight (the env's reward unchanged)."""
    sc = models.Scenario(name="offset", waypoints=[[0, 0], [60, 0]], landmarks=[[30.0, 20.0]],
                         landmark_radii=[0.5], start_pose=[0, 1.5, 0])
    shaped = CarNavEnv(sc, NoiseConfig.noiseless(), cross_track_weight=2.0)
    plain = CarNavEnv(sc, NoiseConfig.noiseless())
    for env in (shaped, plain):
        env.reset(seed=0)
    for k in range(20):
        _, r_s, *_, info_s = shaped.step(np.array([2.0, 0.0]))
        _, r_p, *_, info_p = plain.step(np.array([2.0, 0.0]))
    e = info_s["cross_track_m"]
    assert abs(e) == pytest.approx(1.5, abs=0.05)
    assert info_s["reward_cross_track"] == pytest.approx(-2.0 * abs(e) * shaped.dt, rel=1e-9)
    assert r_s == pytest.approx(r_p + info_s["reward_cross_track"], abs=1e-12)
    assert info_p["reward_cross_track"] == 0.0
    capped = CarNavEnv(sc, NoiseConfig.noiseless(), cross_track_weight=2.0, cross_track_cap_m=1.0)
    capped.reset(seed=0)
    for k in range(20):
        *_, info_c = capped.step(np.array([2.0, 0.0]))
    assert info_c["reward_cross_track"] == pytest.approx(-2.0 * 1.0 * capped.dt, rel=1e-9)  # 1.5 m capped at 1
    with pytest.raises(ValueError, match="cross_track_weight"):
        CarNavEnv(sc, cross_track_weight=-1.0)


def test_time_limit_truncates():
    env = CarNavEnv(**SHORT, time_limit_s=3.0)
    env.reset(seed=0)
    for k in range(100):
        _, _, term, trunc, _ = env.step(np.array([0.0, 0.0]))
        if term or trunc:
            break
    assert trunc and not term and k + 1 == 30


def test_gym_make_max_episode_steps_and_kwargs():
    env = gym.make("LMKF/CarSlamNav-v0", estimator="ekf", noise=NoiseConfig(), max_episode_steps=5, **SHORT)
    assert env.unwrapped.estimator_name == "ekf"
    env.reset(seed=0)
    for k in range(10):
        *_, term, trunc, _ = env.step(np.array([1.0, 0.0]))
        if trunc:
            break
    assert k == 4
    with pytest.raises(ValueError, match="lmkf_corr"):
        gym.make("LMKF/CarSlamNav-v0", estimator="nope", **SHORT)


def test_short_route_options():
    full = models.load_scenario("open_loop")
    env = CarNavEnv("open_loop", route_length_m=25.0)
    assert env.route.length == pytest.approx(25.0)
    np.testing.assert_array_equal(env.scenario.landmarks, full.landmarks)
    env = CarNavEnv(full, max_waypoints=5)
    np.testing.assert_array_equal(env.route.waypoints, full.waypoints[:5])
    with pytest.raises(ValueError, match="route_length_m"):
        CarNavEnv("open_loop", route_length_m=-1.0)


def test_gymnasium_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    # check_env compares the infos of two runs with the same seed: wall time cannot repeat
    for env in (CarNavEnv(**SHORT), CarSlamNavEnv("lmkf", timing_info=False, **SHORT)):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=True)
        # warnings allowed: the action box is in physical units (m/s, rad), not [-1, 1], and the
        # estimate (and the raw readings) are unbounded Boxes (a bound would clip a real estimate)
        allowed = ("symmetric and normalized", "infinity", "too low")
        others = [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]
        assert not others, others


def test_stable_baselines3_env_checker_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    for name in ("lmkf", "ekf"):
        env = gym.wrappers.RescaleAction(CarSlamNavEnv(name, **SHORT), -1.0, 1.0)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb3_checker.check_env(env, warn=True)
        # flat Dict of Boxes and actions in [-1, 1]: the remaining advice is float32 actions and
        # the (10, 2) lookahead points (kept 2-D by design; MultiInputPolicy flattens them)
        others = [str(w.message) for w in caught if "dtype float64" not in str(w.message)
                  and "observation waypoints has an unconventional shape" not in str(w.message)]
        assert not others, others


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_match_single_envs(mode):
    kw = dict(estimator="lmkf", **SHORT)
    seeds = [4, 5]
    actions = np.random.default_rng(0).uniform([0.5, -0.3], [3.0, 0.3], size=(25, 2, 2))
    vec = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=2, vectorization_mode=mode, **kw)
    try:
        obs, _ = vec.reset(seed=seeds)
        vec_obs = [obs]
        for a in actions:
            obs, *_ = vec.step(a)
            vec_obs.append(obs)
    finally:
        vec.close()
    for i, seed in enumerate(seeds):
        env = gym.make("LMKF/CarSlamNav-v0", **kw)
        obs, _ = env.reset(seed=seed)
        singles = [obs]
        for a in actions:
            singles.append(env.step(a[i])[0])
        for k, (v, s) in enumerate(zip(vec_obs, singles)):
            for key in s:
                np.testing.assert_array_equal(v[key][i], s[key], err_msg=f"{mode} step {k} key {key}")


def test_sync_and_async_agree_through_autoreset():
    """Episodes end (time limit) and restart inside the vector env identically in both modes."""
    kw = dict(estimator="ekf_compass", time_limit_s=1.5, **SHORT)
    actions = np.tile([[2.0, 0.1]], (40, 3, 1))
    results = {}
    for mode in ("sync", "async"):
        vec = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=3, vectorization_mode=mode, **kw)
        try:
            obs, _ = vec.reset(seed=[1, 2, 3])
            trace = [obs["pose"].copy()]
            ends = []
            for a in actions:
                obs, r, term, trunc, _ = vec.step(a)
                trace.append(obs["pose"].copy())
                ends.append(trunc.copy())
        finally:
            vec.close()
        results[mode] = (np.array(trace), np.array(ends))
    np.testing.assert_array_equal(results["sync"][0], results["async"][0])
    np.testing.assert_array_equal(results["sync"][1], results["async"][1])
    assert results["sync"][1].sum() >= 6  # two episodes ended in each env


def test_record_episode_statistics():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("LMKF/CarSlamNav-v0", estimator="lmkf", **SHORT))
    out = _follow(env, speed=3.0)
    assert out["terminated"]
    ep = out["info"]["episode"]
    assert ep["l"] == out["steps"]
    assert ep["r"] == pytest.approx(out["total"], rel=1e-6)


def _renders() -> bool:
    try:
        env = CarNavEnv(**SHORT, render_mode="rgb_array")
        env.reset(seed=0)
        env.render()
        env.close()
        return True
    except Exception:  # no GL on this machine
        return False


def test_record_video_shows_the_estimate(tmp_path):
    if not _renders():
        pytest.skip("headless GL (MUJOCO_GL=egl/osmesa) is not available")
    pytest.importorskip("moviepy")
    env = gym.make("LMKF/CarSlamNav-v0", estimator="lmkf", render_mode="rgb_array", max_episode_steps=12,
                   **SHORT)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True,
                                   disable_logger=True)
    env.reset(seed=0)
    for _ in range(25):
        *_, term, trunc, _ = env.step(np.array([2.0, 0.0]))
        if term or trunc:
            break
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000

    # the frame shows the estimate: the map markers (red) are drawn only by the wrapper
    plain = CarNavEnv(**SHORT, render_mode="rgb_array")
    slam = CarSlamNavEnv("lmkf", **SHORT, render_mode="rgb_array")
    for e in (plain, slam):
        e.reset(seed=0)
        for _ in range(5):
            e.step(np.array([1.0, 0.0]))
    red = lambda f: int(np.sum((f[..., 0].astype(int) > 180) & (f[..., 1] < 60) & (f[..., 2] < 60)))  # noqa: E731
    assert red(slam.render()) > red(plain.render()) + 5
    plain.close()
    slam.close()
