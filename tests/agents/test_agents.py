"""agents: random agent, the waypoint follower acting on the SLAM estimate."""

import math

import gymnasium as gym
import numpy as np
import pytest

from agents import EstimateFollower, RandomAgent, WaypointFollower
from envs.car_nav import CarSlamNavEnv


def test_random_agent_is_seeded_and_stays_in_the_box():
    space = gym.spaces.Box(np.array([-5.0, -0.5]), np.array([5.0, 0.5]), dtype=np.float64)
    a = np.array([RandomAgent(space, seed=3).act() for _ in range(1)])
    b = RandomAgent(space, seed=3)
    c = RandomAgent(space, seed=4)
    xs = np.array([b.act() for _ in range(500)])
    assert np.array_equal(a[0], xs[0])
    assert not np.array_equal(xs[0], c.act())
    assert np.all(xs >= space.low) and np.all(xs <= space.high)
    assert xs[:, 0].min() < -4.0 and xs[:, 0].max() > 4.0  # covers the box
    with pytest.raises(ValueError, match="bounded"):
        RandomAgent(gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_random_agent_drives_carslamnav_to_an_episode_end():
    env = CarSlamNavEnv("lmkf", "open_loop", route_length_m=20.0, time_limit_s=5.0)
    agent = RandomAgent(env.action_space, seed=0)
    obs, _ = env.reset(seed=0)
    for k in range(1000):
        obs, r, term, trunc, info = env.step(agent.act(obs))
        if term or trunc:
            break
    assert term or trunc
    assert env.observation_space.contains(obs)


def test_estimate_follower_is_bailey_on_the_estimated_pose_and_shares_the_wrappers_waypoint():
    env = CarSlamNavEnv("ekf_compass", "open_loop", route_length_m=40.0)
    obs, info = env.reset(seed=2)
    ours = EstimateFollower(env.route.waypoints, 2.0, accel_mps2=None)
    bailey = WaypointFollower(env.route.waypoints, 2.0)
    for k in range(150):
        a = ours.act(obs, env.dt)
        np.testing.assert_array_equal(a, bailey.act(obs["pose"], env.dt))
        assert ours.index == info.get("waypoint_index", 0) or k == 0
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            break
        # the wrapper's waypoint observation points where the follower steers
        w = env.route.waypoints[info["waypoint_index"]]
        x, y, th = obs["pose"]
        assert obs["waypoint"][0] == pytest.approx(math.hypot(w[0] - x, w[1] - y))


def test_lookahead_follower_and_wrapper_agree_and_stop_at_the_goal_radius():
    env = CarSlamNavEnv("lmkf", "open_loop", route_length_m=30.0, at_waypoint_m=5.0, at_goal_m=1.0)
    obs, info = env.reset(seed=1)
    f = EstimateFollower(env.route.waypoints, 3.0, at_waypoint_m=5.0, at_goal_m=1.0)
    for k in range(400):
        a = f.act(obs, env.dt)
        if f.done:
            break
        obs, r, term, trunc, info = env.step(a)
        assert f.index == info["waypoint_index"] or f.index == info["waypoint_index"] - 1
        if term or trunc:
            break
    goal = env.route.waypoints[-1]
    # the 5 m lookahead did not stop the car short: it drove on to the goal's 2 m radius (the
    # episode ends there), which is inside the follower's 5 m
    assert term and info["goal_reached"] and not f.done
    assert np.hypot(*(info["true_pose"][:2] - goal)) <= env.nav.goal_radius_m


def test_estimate_follower_ramps_the_speed():
    f = EstimateFollower([[0.0, 0.0], [50.0, 0.0]], 3.0, accel_mps2=1.0)
    speeds = [f.act({"pose": np.array([0.0, 0.0, 0.0])}, 0.1)[0] for _ in range(40)]
    assert speeds[0] == pytest.approx(0.1)
    assert np.all(np.diff(speeds) <= 0.1 + 1e-12)
    assert speeds[-1] == pytest.approx(3.0)


def test_estimate_follower_rejects_a_non_finite_pose():
    f = EstimateFollower([[0.0, 0.0], [5.0, 0.0]])
    with pytest.raises(ValueError, match="not finite"):
        f.act({"pose": np.array([np.nan, 0.0, 0.0])})
