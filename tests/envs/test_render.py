"""Rendered frames: the view's scale, the car at a visible size, the route, the estimate, the
legend, and RecordVideo on a random-world SLAM env."""

import os

import gymnasium as gym
import numpy as np
import pytest

import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)
import lmkf_gym.models as models
from lmkf_gym.envs.car_nav import CarSlamNavEnv
from lmkf_gym.envs.car_sensors import CarSensorsEnv


def _orange(frame):  # the car (CAR_RGBA, lit: about (240, 190, 60))
    f = frame.astype(int)
    return (f[..., 0] > 200) & (f[..., 1] > 100) & (f[..., 1] < 215) & (f[..., 2] < 120)


def _cyan(frame):  # the lookahead points (LOOKAHEAD_RGBA)
    f = frame.astype(int)
    return (f[..., 0] < 120) & (f[..., 1] > 180) & (f[..., 2] > 180)


@pytest.mark.parametrize("view_m", [30.0, 120.0])
def test_follow_view_shows_render_distance_m_metres(view_m):
    """Two trees 0.25 view apart either side of the car appear a quarter frame from the centre."""
    sc = models.Scenario(name="t", waypoints=[[0, 0], [40, 0]], landmarks=[[-view_m / 4, 0], [view_m / 4, 0]],
                         landmark_radii=[0.5, 0.5], start_pose=[0, 0, 0])
    env = CarSensorsEnv(sc, render_mode="rgb_array", render_distance_m=view_m, render_legend=False)
    env.reset(seed=0)
    frame = env.render()
    top = env._renderer.scene.camera[0]
    assert top.frustum_top - top.frustum_bottom == pytest.approx(view_m, rel=1e-5)
    green = (frame[:, :, 1] > 90) & (frame[:, :, 0] < 80) & (frame[:, :, 2] < 80)  # canopies
    cols = np.flatnonzero(green[240])
    left, right = cols[cols < 240], cols[cols > 240]
    assert 0.5 * (left.min() + left.max()) == pytest.approx(120, abs=2)
    assert 0.5 * (right.min() + right.max()) == pytest.approx(360, abs=2)


@pytest.mark.parametrize("camera", ["follow", "map"])
def test_the_car_the_route_ahead_and_the_estimate_are_visible(camera):
    env = CarSlamNavEnv("lmkf", "random", difficulty=1, render_mode="rgb_array", render_camera=camera)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(np.array([2.0, 0.0]))
    frame = env.render()
    assert frame.shape == (480, 480, 3)
    car = _orange(frame[90:])  # below the legend
    rows, cols = np.nonzero(car)
    assert car.sum() >= 60 and max(np.ptp(rows), np.ptp(cols)) >= 12  # was ~6 px at 60 m
    assert _cyan(frame[90:]).sum() >= 20
    assert set(env.legend) >= {"car (true)", "route", "goal", "lookahead points", "estimate + 2-sigma",
                               "map + 2-sigma"}
    assert np.all(frame[4, 4] == 255)  # the legend's white box in the corner
    plain = CarSlamNavEnv("lmkf", "random", render_mode="rgb_array", render_legend=False)
    plain.reset(seed=0)
    assert not np.all(plain.render()[4, 4] == 255)


def test_record_video_of_a_random_world_slam_episode(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.make("LMKF/CarSlamNav-v0", scenario="random", render_mode="rgb_array", max_episode_steps=15)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda i: True, disable_logger=True)
    env.reset(seed=1)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(np.array([1.0, 0.0]))
        done = term or trunc
    env.close()
    videos = [f for f in os.listdir(tmp_path / "videos") if f.endswith(".mp4")]
    assert videos and os.path.getsize(tmp_path / "videos" / videos[0]) > 1000


def test_the_estimate_and_the_map_read_beside_the_car_at_the_default_scale():
    """The estimated pose is drawn over the true car (a 5 px dot with a white rim and a heading
    line: before, a 2-3 px sphere under the car's box), each mapped landmark as a ~38 px dot."""
    from scipy import ndimage

    from lmkf_gym.agents.waypoint_follower import WaypointFollower

    env = gym.make("LMKF/CarSlamNav-v0", estimator="ekf", scenario="closed_loop", render_mode="rgb_array")
    _, info = env.reset(seed=0)
    follower = WaypointFollower(env.unwrapped.scenario.waypoints, 3.0)
    for _ in range(200):
        _, _, _, _, info = env.step(follower(np.asarray(info["true_pose"])))
    frame = env.render().astype(int)
    env.close()
    centre = frame[200:280, 200:280]   # the follow camera keeps the car at the centre
    estimate = (centre[..., 2] > 230) & (centre[..., 0] < 110) & (centre[..., 1] < 160)
    assert estimate.sum() >= 80
    red = (frame[90:, :, 0] > 230) & (frame[90:, :, 1] < 110) & (frame[90:, :, 2] < 110)
    labels, n = ndimage.label(red)
    dots = np.bincount(labels.ravel())[1:]
    assert (dots >= 30).sum() >= 5
