"""LMKF/CarSensors-v0 as a Gymnasium env: API, determinism, bad input, driving, rendering."""

import math
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lmkf_gym.envs as envs
from lmkf_gym.agents.waypoint_follower import WaypointFollower
from lmkf_gym.envs import CarSensorsEnv, NoiseConfig
from lmkf_gym.lmkf.log import LogFormatError, SensorLog
from lmkf_gym.models import Scenario, load_scenario
from lmkf_gym.models.routes import distance_to_polyline


def test_gymnasium_check_env_passes():
    env = gym.make("LMKF/CarSensors-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_gymnasium_check_env_passes_in_lidar_mode():
    check_env(CarSensorsEnv("open_loop", lidar=True), skip_render_check=True)


def test_registered_through_module_prefix_without_prior_import():
    code = ("import gymnasium as gym; e = gym.make('lmkf_gym.envs:LMKF/CarSensors-v0', scenario='open_loop'); "
            "o, i = e.reset(seed=0); print(sorted(o))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert out.returncode == 0, out.stderr
    assert "det_range" in out.stdout


def test_registration_is_idempotent():
    import importlib
    importlib.reload(envs)
    assert "LMKF/CarSensors-v0" in gym.registry


def _rollout(seed, steps=60):
    env = gym.make("LMKF/CarSensors-v0", noise=NoiseConfig(observation_period_s=0.5))
    obs, info = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, *_ = env.step(np.array([2.0, rng.uniform(-0.5, 0.5)]))
        out.append(obs)
    return out


def test_same_seed_gives_identical_observations_in_one_process():
    a, b, c = _rollout(3), _rollout(3), _rollout(4)
    for oa, ob in zip(a, b):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
    assert any(not np.array_equal(oa["speed"], oc["speed"]) for oa, oc in zip(a, c))


def test_observation_arrays_are_fresh_every_step():
    env = CarSensorsEnv("closed_loop")
    o1, _ = env.reset(seed=0)
    o2, *_ = env.step(np.array([1.0, 0.0]))
    for key in o1:
        assert not np.shares_memory(o1[key], o2[key])


def test_epochs_every_steps_per_observation_starting_at_reset():
    env = CarSensorsEnv("closed_loop", NoiseConfig(observation_period_s=0.5))
    obs, _ = env.reset(seed=0)
    flags = [int(obs["epoch"][0])]
    for _ in range(10):
        obs, *_ = env.step(np.array([1.0, 0.0]))
        flags.append(int(obs["epoch"][0]))
        if not obs["epoch"][0]:
            assert obs["det_mask"].sum() == 0
    assert flags == [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]


def test_env_attributes_for_wrappers():
    env = gym.make("LMKF/CarSensors-v0", scenario="open_loop", wheelbase_m=2.83)
    u = env.unwrapped
    assert u.scenario.name == "open_loop" and u.wheelbase_m == 2.83
    assert u.sensor_offset_m == (0.0, 0.0) and u.dt == pytest.approx(0.1)
    assert isinstance(u.noise, NoiseConfig)
    assert envs.NoiseConfig is NoiseConfig


@pytest.mark.parametrize("index,field", [(0, "speed"), (1, "steering")])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_action_raises_naming_the_field(index, field, bad):
    env = CarSensorsEnv("open_loop")
    env.reset(seed=0)
    action = np.array([1.0, 0.0])
    action[index] = bad
    with pytest.raises(ValueError, match=field):
        env.step(action)


def test_out_of_bounds_action_is_clipped_and_steering_rate_limited():
    env = CarSensorsEnv("open_loop", NoiseConfig.noiseless(), max_speed_mps=2.0)
    env.reset(seed=0)
    G = []
    for _ in range(25):
        obs, *_ = env.step(np.array([100.0, 5.0]))
        G.append(env._G_cmd)
    np.testing.assert_allclose(np.diff(G[:10]), math.radians(2.0), atol=1e-12)   # 20 deg/s * 0.1 s
    assert G[-1] == pytest.approx(math.radians(30))
    assert obs["speed"][0] == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("kwargs,match", [
    (dict(wheelbase_m=0.0), "wheelbase_m"), (dict(wheelbase_m=-2.0), "wheelbase_m"),
    (dict(scenario="nowhere"), "closed_loop"), (dict(render_mode="depth_array"), "render_mode"),
    (dict(max_detections=0), "max_detections"),
])
def test_bad_constructor_arguments_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("LMKF/CarSensors-v0", **kwargs)


def test_negative_sigma_raises_naming_the_field():
    with pytest.raises(ValueError, match="sigma_r_m"):
        NoiseConfig(sigma_r_m=-0.1)


def test_malformed_scenario_file_is_reported_by_name(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"waypoints": [[0, 0], [1, 0]]}')
    with pytest.raises(ValueError, match="broken.json.*missing keys"):
        gym.make("LMKF/CarSensors-v0", scenario=str(path))


def test_malformed_log_file_is_reported_by_name(tmp_path):
    path = tmp_path / "log.npz"
    path.write_bytes(b"not a zip file")
    with pytest.raises(LogFormatError, match="log.npz"):
        SensorLog.load(path)


def test_instability_truncates_with_sim_unstable_and_never_crashes():
    env = CarSensorsEnv("open_loop")
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0]))
    env.physics.data.qvel[:] = np.nan          # MuJoCo detects it, warns and resets
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
    assert truncated and info["sim_unstable"] and not terminated
    assert all(np.all(np.isfinite(v)) for v in obs.values())
    assert env.observation_space.contains(obs)


def test_blown_up_timestep_is_flagged_unstable():
    env = CarSensorsEnv("open_loop", timestep_s=0.1)    # 10x the stable step, stiff servos
    env.reset(seed=0)
    flagged = False
    for _ in range(200):
        _, _, _, truncated, info = env.step(np.array([5.0, 0.5]))
        if truncated:
            flagged = info["sim_unstable"]
            break
    assert flagged


def test_driving_into_a_tree_sets_the_collision_flag():
    sc = Scenario(name="wall", waypoints=[[0, 0], [20, 0]], landmarks=[[6.0, 0.0]],
                  landmark_radii=[0.4], start_pose=[0, 0, 0])
    env = CarSensorsEnv(sc)
    _, info = env.reset(seed=0)
    assert not info["collision"]
    hit = False
    for _ in range(60):
        _, _, _, _, info = env.step(np.array([2.0, 0.0]))
        hit |= info["collision"]
    assert hit


@pytest.mark.parametrize("scenario,wheelbase,speed", [("closed_loop", 1.0, 3.0), ("open_loop", 2.83, 3.0)])
def test_waypoint_follower_drives_the_route_without_hitting_a_tree(scenario, wheelbase, speed):
    sc = load_scenario(scenario)
    env = CarSensorsEnv(sc, NoiseConfig.noiseless(), wheelbase_m=wheelbase)
    follower = WaypointFollower(sc.waypoints, speed)
    _, info = env.reset(seed=0)
    poses = [info["true_pose"]]
    for _ in range(int(2 * sc.path_length / speed / env.dt)):
        action = follower.act(info["true_pose"], env.dt)
        if follower.done:
            break
        _, _, _, truncated, info = env.step(action)
        assert not info["collision"] and not truncated
        poses.append(info["true_pose"])
    assert follower.done
    poses = np.array(poses)
    assert distance_to_polyline(poses[::5, :2], sc.waypoints).max() < 1.0
    driven = np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T))
    assert abs(driven / sc.path_length - 1) < 0.01


def test_rgb_array_frame_is_a_nonblank_top_down_view_with_landmarks_and_overlay():
    env = gym.make("LMKF/CarSensors-v0", render_mode="rgb_array", render_width=320, render_height=240)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5
    green = (frame[..., 1] > frame[..., 0] + 40) & (frame[..., 1] > frame[..., 2] + 40)
    assert green.sum() > 50                       # tree canopies are drawn (group 2/3 visible)
    u = env.unwrapped
    u.set_overlay(points=[(np.array([[5.0, 5.0], [-5.0, -5.0]]), (1.0, 0.0, 1.0, 1.0), 1.0)])
    calls = []
    u.add_render_callback(lambda scene, e: calls.append(scene.ngeom))
    frame2 = env.render()
    changed = np.any(frame2.astype(int) != frame.astype(int), axis=-1)
    magenta = (frame2[..., 0] > frame2[..., 1] + 60) & (frame2[..., 2] > frame2[..., 1] + 60)
    assert changed.sum() > 50 and magenta.sum() > 50 and calls
    env.close()
    assert u._renderer is None


def test_control_noise_drawn_in_blocks_is_one_draw_per_step():
    """The env draws its control noise in blocks reaching to the next epoch: every step's speed,
    steering and compass, and every epoch's detections, equal what one standard_normal(3) per
    step (envs.sensor_noise.noisy_control_floats) and then, on an epoch, noisy_detections give from the
    same stream, across a reset without a seed (a new stream)."""
    from lmkf_gym.envs.sensor_noise import noisy_control_floats, noisy_detections
    from lmkf_gym.lmkf.noise import NoiseConfig
    env = CarSensorsEnv(scenario="closed_loop", noise=NoiseConfig(p_miss=0.2, clutter_per_epoch=1.0))
    epochs = 0
    for episode, seed in enumerate((7, None)):
        obs, _ = env.reset(seed=seed)
        rng = np.random.Generator(np.random.PCG64(env.seeds.noise_rng.bit_generator.seed_seq))
        for k in range(2 * env.steps_per_observation + 5):
            c = env.clean_readings
            want = noisy_control_floats(c.speed, c.steering, c.heading, env.noise, rng)
            assert (obs["speed"][0], obs["steering"][0], obs["heading"][0]) == want
            if c.epoch:
                epochs += 1
                r, b, ids = noisy_detections(c.det_range, c.det_bearing, c.det_id, env.noise, rng)
                n = len(r)
                assert obs["det_mask"].sum() == n
                assert obs["det_range"][:n].tolist() == r.tolist() and obs["det_id"][:n].tolist() == ids.tolist()
                assert obs["det_bearing"][:n].tolist() == b.tolist()
            obs, *_ = env.step(np.array([2.0, 0.1]))
    assert epochs >= 6
