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
