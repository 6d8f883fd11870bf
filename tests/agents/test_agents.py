"""agents: random agent, the waypoint follower acting on the SLAM estimate."""

import math

import gymnasium as gym
import numpy as np
import pytest

from lmkf_gym.agents import EstimateFollower, RandomAgent, WaypointFollower
from lmkf_gym.envs.car_nav import CarSlamNavEnv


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


def test_random_agent_drives_carslamnav_until_the_time_limit_truncates_it():
    # 5 s at the 10 Hz control rate: truncated at exactly the 50th step, not before (seed 0 neither
    # collides nor reaches the goal in 5 s), so a time limit off by any step fails
    env = CarSlamNavEnv("lmkf", "open_loop", route_length_m=20.0, time_limit_s=5.0)
    agent = RandomAgent(env.action_space, seed=0)
    obs, _ = env.reset(seed=0)
    ends = []
    for k in range(1000):
        obs, r, term, trunc, info = env.step(agent.act(obs))
        assert env.observation_space.contains(obs)
        if term or trunc:
            ends.append((k + 1, term, trunc, info["time_s"], info["collision"], info["goal_reached"]))
            break
    assert ends == [(50, False, True, pytest.approx(5.0), False, False)]


def test_estimate_follower_on_obs_waypoint_is_bailey_on_the_estimated_pose():
    """Steering on the env's obs["waypoint"] is Bailey's follower on the estimated pose: the
    switching rule lives in one place (envs.route.WaypointSwitch), so both see the same waypoint."""
    env = CarSlamNavEnv("ekf_compass", "open_loop", route_length_m=40.0)
    obs, info = env.reset(seed=2)
    ours = EstimateFollower(2.0, accel_mps2=None)
    bailey = WaypointFollower(env.route.waypoints, 2.0)
    switched = 0
    for k in range(150):
        a = ours.act(obs, env.dt)
        np.testing.assert_allclose(a, bailey.act(obs["pose"], env.dt), rtol=0, atol=1e-12)
        assert bailey.index == info["waypoint_index"]
        obs, r, term, trunc, info = env.step(a)
        switched = max(switched, info["waypoint_index"])
        if term or trunc:
            break
        w = env.route.waypoints[info["waypoint_index"]]
        x, y, th = obs["pose"]
        assert obs["waypoint"][0] == pytest.approx(math.hypot(w[0] - x, w[1] - y))
    assert switched >= 10


def test_lookahead_switching_drives_on_to_the_goal_radius():
    env = CarSlamNavEnv("lmkf", "open_loop", route_length_m=30.0, at_waypoint_m=5.0, at_goal_m=1.0)
    obs, info = env.reset(seed=1)
    f = EstimateFollower(3.0)
    for k in range(400):
        obs, r, term, trunc, info = env.step(f.act(obs, env.dt))
        if term or trunc:
            break
    goal = env.route.waypoints[-1]
    # the 5 m lookahead did not stop the car short: it drove on to the goal's 2 m radius (the
    # episode ends there), inside the 5 m switching distance but outside at_goal_m = 1 m
    assert term and info["goal_reached"] and obs["route_done"][0] == 0.0
    assert np.hypot(*(info["true_pose"][:2] - goal)) <= env.unwrapped.goal_radius_m


def _wp_obs(rng=10.0, bearing=0.0, done=0.0):
    return {"waypoint": np.array([rng, bearing]), "route_done": np.array([done])}


def test_estimate_follower_ramps_the_speed_and_stops_when_the_route_is_done():
    f = EstimateFollower(3.0, accel_mps2=1.0)
    speeds = [f.act(_wp_obs(), 0.1)[0] for _ in range(40)]
    assert speeds[0] == pytest.approx(0.1)
    assert np.all(np.diff(speeds) <= 0.1 + 1e-12)
    assert speeds[-1] == pytest.approx(3.0)
    after = [f.act(_wp_obs(done=1.0), 0.1)[0] for _ in range(5)]
    assert after == pytest.approx([2.9, 2.8, 2.7, 2.6, 2.5]) and f.done


def test_estimate_follower_steers_at_the_rate_limit_toward_the_bearing():
    f = EstimateFollower(1.0, rate_rad_s=math.radians(20.0))
    G = [f.act(_wp_obs(bearing=1.0), 0.1)[1] for _ in range(20)]
    np.testing.assert_allclose(np.diff(np.r_[0.0, G])[:10], math.radians(2.0))
    assert G[-1] == pytest.approx(math.radians(30.0))  # the steering limit


def test_estimate_follower_rejects_bad_input():
    f = EstimateFollower()
    with pytest.raises(ValueError, match="not finite"):
        f.act(_wp_obs(rng=np.nan))
    with pytest.raises(ValueError, match="takes no waypoints"):
        EstimateFollower([[0.0, 0.0], [5.0, 0.0]])
