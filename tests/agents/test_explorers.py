"""The exploration baselines: the frontier rule on a hand-made window, and every baseline runs
and maps more trees than the random agent on a few validation worlds of LMKF/CarExplore-v0."""

import math

import gymnasium as gym
import numpy as np
import pytest

import lmkf_gym.envs  # noqa: F401
from lmkf_gym.agents import RandomAgent
from lmkf_gym.agents.frontier_explorer import FrontierExplorer
from lmkf_gym.agents.info_greedy import InfoGreedyExplorer


def test_frontier_cells_are_unvisited_survey_cells_next_to_visited_ones():
    fe = FrontierExplorer(grid_size=4, grid_cell_m=4.0)
    g = np.array([[1, 1, 0, -1],
                  [1, 0, 0, -1],
                  [0, 0, 0, -1],
                  [-1, -1, -1, -1]], dtype=float)
    want = np.array([[0, 0, 1, 0],
                     [0, 1, 0, 0],
                     [1, 0, 0, 0],
                     [0, 0, 0, 0]], dtype=bool)
    assert np.array_equal(fe.frontier(g.ravel()), want)


def test_frontier_explorer_heads_for_the_frontier_on_its_left():
    fe = FrontierExplorer(grid_size=5, grid_cell_m=4.0, min_target_m=3.0)
    g = -np.ones((5, 5))
    g[1:4, 1:4] = 1.0
    g[2, 4] = 0.0                     # row 2 = abeam, column 4 = 8 m to the left
    obs = {"visited": g.ravel(), "pose": np.array([0.0, 0.0, 0.0]), "speed": np.array([0.0]),
           "landmarks": np.zeros(2), "landmarks_mask": np.zeros(1)}
    a = fe.act(obs, 0.1)
    assert fe.target == pytest.approx((0.0, 8.0)) and a[1] > 0     # steers left


def test_info_greedy_needs_the_estimator():
    import lmkf_gym.lmkf as lmkf
    ig = InfoGreedyExplorer(lmkf.NoiseConfig())
    with pytest.raises(ValueError, match="estimator="):
        ig.act({"pose": np.zeros(3)}, 0.1)


def _trees_mapped(agent_name, world):
    env = gym.make("LMKF/CarExplore-v0", world_split="validation", time_limit_s=60.0).unwrapped
    obs, _ = env.reset(seed=world)
    if agent_name == "random":
        agent = RandomAgent(env.action_space, seed=world)
        act = lambda o: agent.act(o, env.dt)  # noqa: E731
    elif agent_name == "frontier":
        agent = FrontierExplorer(env.grid_size, env.grid_cell_m, speed_mps=env.max_speed_mps)
        act = lambda o: agent.act(o, env.dt)  # noqa: E731
    else:
        agent = InfoGreedyExplorer(env.noise, wheelbase_m=env.wheelbase_m, speed_mps=env.max_speed_mps)
        act = lambda o: agent.act(o, env.dt, estimator=env.estimator)  # noqa: E731
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(act(obs))
        assert math.isfinite(r)
        done = term or trunc
    return info["trees_mapped"], info["area_covered_m2"]


def test_each_baseline_maps_more_trees_and_area_than_the_random_agent():
    worlds = (0, 1, 2)
    res = {a: np.array([_trees_mapped(a, w) for w in worlds]) for a in ("random", "frontier", "info_greedy")}
    for a in ("frontier", "info_greedy"):
        assert res[a][:, 0].sum() > res["random"][:, 0].sum(), res
        assert res[a][:, 1].sum() > 2 * res["random"][:, 1].sum(), res


def test_footprint_clearance_is_the_distance_from_the_disc_to_the_chassis_box():
    from lmkf_gym.agents.info_greedy import footprint_clearance
    fp = (1.12, 0.12, 0.25)                       # back, front, half width from the front axle
    pose = np.array([[0.0, 0.0, 0.0]])
    assert footprint_clearance(pose, [[2.0, 0.0]], [0.4], fp)[0] == pytest.approx(2.0 - 0.12 - 0.4)
    assert footprint_clearance(pose, [[-0.5, 1.0]], [0.4], fp)[0] == pytest.approx(1.0 - 0.25 - 0.4)
    assert footprint_clearance(pose, [[-1.12 - 0.3, -0.25 - 0.4]], [0.1], fp)[0] == pytest.approx(0.5 - 0.1)
    turned = np.array([[1.0, 1.0, math.pi / 2]])   # heading +y: "ahead" is (1, 3)
    assert footprint_clearance(turned, [[1.0, 3.0]], [0.4], fp)[0] == pytest.approx(2.0 - 0.12 - 0.4)
    assert footprint_clearance(pose, [[0.0, 0.0], [5.0, 0.0]], [0.2, 0.2], fp)[0] == pytest.approx(-0.2)
    assert footprint_clearance(pose, np.zeros((0, 2)), np.zeros(0), fp)[0] == math.inf


def test_the_chassis_footprint_is_the_box_of_the_car_model():
    from lmkf_gym.models.car import CarParams
    env = gym.make("LMKF/CarExplore-v0").unwrapped
    import mujoco
    g = mujoco.mj_name2id(env.physics.model, mujoco.mjtObj.mjOBJ_GEOM, "chassis")
    half_len, half_wid = env.physics.model.geom_size[g][:2]
    centre = env.physics.model.geom_pos[g][0]          # from the rear axle
    back, front, hw = CarParams(wheelbase_m=env.wheelbase_m).chassis_footprint()
    D = env.wheelbase_m                                  # the reference point is the front axle
    assert (front, back, hw) == pytest.approx((centre + half_len - D, D - (centre - half_len), half_wid), abs=1e-5)
    env.close()


def _one_tree_ahead(distance_m):
    """An LMKF estimate that has mapped one tree ``distance_m`` straight ahead of the car at the
    origin, and the observation of a car driving at 2 m/s toward it."""
    import lmkf_gym.lmkf as lmkf
    from lmkf_gym.lmkf.estimator import Detections
    noise = lmkf.NoiseConfig()
    est = lmkf.build("lmkf", noise, wheelbase_m=1.0, initial_pose=(0.0, 0.0, 0.0))
    est.update(Detections(np.array([distance_m]), np.array([0.0]), np.array([0]), heading_rad=0.0))
    obs = {"pose": np.zeros(3), "steering": np.zeros(1), "speed": np.array([2.0]), "visited": np.zeros(256)}
    agent = InfoGreedyExplorer(noise)
    agent.speed_cmd = 2.0
    return agent, est, obs


def test_info_greedy_steers_around_a_known_tree_on_its_path():
    agent, est, obs = _one_tree_ahead(8.0)
    mode, heading = agent.decide(obs, est)
    straight = agent.headings.index(0.0)
    assert agent.last_scores[straight] == -math.inf and agent.last_infringement[straight] > 0
    assert mode == "heading" and heading != 0.0
    path = agent.rollout(obs, mode, heading)
    assert agent.infringement(path, *agent.obstacles(est)) == 0.0


def test_info_greedy_backs_up_when_no_heading_clears_a_known_tree():
    # 2.2 m ahead at 2 m/s: no steering at 20 deg/s clears it; the old rule then turned blindly
    agent, est, obs = _one_tree_ahead(2.2)
    mode, steer = agent.decide(obs, est)
    assert all(s == -math.inf for s in agent.last_scores)
    assert mode == "reverse"
    n = len(agent.headings)
    assert min(agent.last_infringement[n:]) < min(agent.last_infringement[:n])


def test_info_greedy_does_not_touch_the_tree_it_hit_before_the_safety_check():
    # test world 24 (level 0): the old clearance rule (2 m from the front axle, all headings
    # refused -> turn left) hit tree 3 at 23.7 s and four times in the episode; now none
    env = gym.make("LMKF/CarExplore-v0", world_split="test", time_limit_s=35.0).unwrapped
    obs, _ = env.reset(seed=24)
    agent = InfoGreedyExplorer(env.noise, wheelbase_m=env.wheelbase_m, speed_mps=env.max_speed_mps,
                               prior_sigma_m=env.task.prior_sigma_m, floor_m=env.task.floor_m)
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(agent.act(obs, env.dt, estimator=env.estimator))
        done = term or trunc
    assert info["collisions"] == 0 and info["trees_mapped"] >= 5
    env.close()
