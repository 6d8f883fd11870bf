"""scenario="random": a new world per reset, fixed by the seed; train/test splits; validity;
the tree pool moved in place; the route keys of the observation."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)
from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.envs.worlds import WORLD_SPLITS, WorldSampler
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.models.random_worlds import random_world
from lmkf_gym.models.world import build_model


def _episode(env, seed, n=60):
    obs, info = env.reset(seed=seed)
    out = [obs]
    actions = np.random.default_rng(1).uniform([0.5, -0.3], [2.0, 0.3], (n, 2))
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        if term or trunc:
            break
    return out, info


def test_same_seed_same_world_and_same_episode_other_seed_other_world():
    env = CarSlamNavEnv("lmkf", "random", difficulty=1)
    a, info_a = _episode(env, 7)
    world_a = env.scenario
    b, info_b = _episode(env, 7)
    assert info_a["world_seed"] == info_b["world_seed"]
    np.testing.assert_array_equal(env.scenario.landmarks, world_a.landmarks)
    np.testing.assert_array_equal(env.scenario.waypoints, world_a.waypoints)
    assert len(a) == len(b)
    for oa, ob in zip(a, b):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    env.reset(seed=8)
    assert env.world_seed != info_a["world_seed"]
    assert not np.array_equal(env.scenario.waypoints[:5], world_a.waypoints[:5])
    # reset without a seed: the next world of the seeded sequence
    env.reset(seed=7)
    env.reset()
    second = env.world_seed
    env.reset(seed=7)
    env.reset()
    assert env.world_seed == second != info_a["world_seed"]


def test_train_and_test_world_seeds_never_overlap():
    (tr_lo, tr_hi), (te_lo, te_hi) = WORLD_SPLITS["train"], WORLD_SPLITS["test"]
    va_lo, va_hi = WORLD_SPLITS["validation"]
    assert tr_lo < tr_hi <= te_lo < te_hi <= va_lo < va_hi  # validation: beyond both
    val = CarNavEnv("random", world_split="validation")
    val.reset(seed=0)
    assert va_lo <= val.world_seed < va_hi
    train = CarNavEnv("random", world_split="train")
    test = CarNavEnv("random", world_split="test")
    seen_train, seen_test = set(), set()
    for s in range(40):  # the same reset seeds on both sides
        train.reset(seed=s)
        test.reset(seed=s)
        seen_train.add(train.world_seed)
        seen_test.add(test.world_seed)
    assert all(tr_lo <= w < tr_hi for w in seen_train)
    assert all(te_lo <= w < te_hi for w in seen_test)
    assert not seen_train & seen_test and len(seen_train) == len(seen_test) == 40
    # a chosen world must lie in the env's split
    with pytest.raises(ValueError, match="world_seed"):
        test.reset(options={"world_seed": 5})
    train.reset(options={"world_seed": 5})
    assert train.world_seed == 5


def _chassis_clear_of_trees(env) -> bool:
    ph = env.physics
    mujoco.mj_forward(ph.model, ph.data)
    return not env.physics.collision() and ph.data.ncon == 4  # the four wheels on the ground


@pytest.mark.parametrize("difficulty", [0, 1, 2])
def test_random_worlds_are_valid_route_clear_and_start_free(difficulty):
    from lmkf_gym.models.routes import densify, distance_to_polyline

    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=difficulty)
    for seed in range(8):
        env.reset(seed=seed)
        sc = env.scenario
        L = sc.path_length
        d = distance_to_polyline(sc.landmarks, densify(sc.waypoints, 0.1))
        if difficulty == 0:
            assert 100.0 * 0.99 <= L <= 150.0 * 1.01
            assert np.min(d - sc.landmark_radii) >= 4.0 - 1e-6     # surfaces >= 4 m away
        else:
            assert 300.0 * 0.99 <= L <= 400.0 * 1.01
            np.testing.assert_allclose(sc.waypoints[-1], sc.waypoints[0], atol=1e-6)  # a loop
            near = d < 3.0
            assert near.sum() >= 0.5 * 20 * L / 100            # the forest lining the route
            assert np.min(d[near]) >= 1.5 - 1e-6 and np.max(d[near]) <= 2.5 + 1e-6
            assert np.min(d[~near] - sc.landmark_radii[~near]) >= 4.0 - 1e-6
        assert np.min(d - sc.landmark_radii) > 0.25 + 0.5    # chassis half-width + margin
        spacing = np.hypot(*(sc.landmarks[:, None] - sc.landmarks[None]).transpose(2, 0, 1))
        assert np.min(spacing + 1e9 * np.eye(len(spacing))) >= 4.0 - 1e-9
        assert _chassis_clear_of_trees(env)
        for _ in range(5):  # standing still at the start touches nothing
            *_, info = env.step(np.zeros(2))
            assert not info["collision"]


def test_difficulty_sets_noise_and_speed_unless_given():
    env = CarSlamNavEnv("lmkf", "random", difficulty=2)
    assert env.noise.sigma_theta_rad == env.noise.sigma_G_rad == pytest.approx(math.radians(5.0))
    assert env.action_space.high[0] == 3.0
    env = CarNavEnv("random", difficulty=0)
    assert env.noise.sigma_theta_rad == pytest.approx(math.radians(2.0)) and env.action_space.high[0] == 2.0
    env = CarNavEnv("random", NoiseConfig(), difficulty=2, max_speed_mps=4.0)
    assert env.noise == NoiseConfig() and env.action_space.high[0] == 4.0


def test_world_kwargs_pass_through_and_bad_values_are_refused():
    env = CarNavEnv("random", world_kwargs=dict(route_length_m=60.0, n_corners=3, tree_density=20.0))
    env.reset(seed=0)
    assert env.route.length == pytest.approx(60.0, rel=0.01)
    assert abs(env.scenario.n_landmarks - 12) <= 2
    for kw, match in ((dict(world_kwargs={"length": 5}), "valid keys"),
                      (dict(world_kwargs={"route_length_m": 10.0}), "route_length_m"),
                      (dict(world_kwargs={"n_corners": 2.5}), "n_corners"),
                      (dict(difficulty=3), "difficulty"),
                      (dict(world_split="val"), "world_split")):
        with pytest.raises(ValueError, match=match):
            CarNavEnv("random", **kw)
    with pytest.raises(ValueError, match="only for scenario='random'"):
        CarNavEnv("open_loop", difficulty=1)
    with pytest.raises(ValueError, match="world_kwargs"):
        CarNavEnv("random", route_length_m=50.0)


def test_moved_tree_pool_matches_a_model_compiled_for_the_world():
    """The pool, moved in place, senses and collides as a model built from XML for that world:
    noiseless detections equal, ranges = centre distances (so the new trunk radii are honoured)."""
    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=1, max_detections=128)
    obs, info = env.reset(seed=4)
    sc = env.scenario
    fresh = gym.make("LMKF/CarNav-v0", scenario=sc, noise=NoiseConfig.noiseless(), max_detections=128)
    obs2, _ = fresh.reset(seed=4)
    for k in ("det_range", "det_bearing", "det_id"):  # the XML rounds positions to 1e-6 m
        np.testing.assert_allclose(obs[k], obs2[k], rtol=0, atol=1e-5)
    n = info["n_detections"]
    assert n >= 3
    ids = obs["det_id"][:n]
    true = np.hypot(*(sc.landmarks[ids] - info["true_pose"][:2]).T)
    np.testing.assert_allclose(obs["det_range"][:n], true, atol=1e-9)  # hit + radius = centre
    m = build_model(sc)
    ref = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"tree_{i}") for i in range(sc.n_landmarks)]
    pool = env.physics.tree_geoms
    for field in ("geom_size", "geom_rbound", "geom_aabb"):
        np.testing.assert_allclose(getattr(env.physics.model, field)[pool], getattr(m, field)[ref], atol=1e-5)


def test_driving_into_a_moved_tree_is_a_collision():
    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=1)
    env.reset(seed=2)
    tree = env.scenario.landmarks[0]
    env.reset(seed=2, options={"start_pose": [tree[0] - 6.0, tree[1], 0.0]})
    for _ in range(80):  # aimed at a moved tree, the car hits it
        *_, term, trunc, info = env.step(np.array([2.0, 0.0]))
        if term or trunc:
            break
    assert info["collision"] and term


def test_route_keys_are_the_route_ahead_in_the_vehicle_frame():
    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=0)
    obs, info = env.reset(seed=5)
    for _ in range(30):
        obs, *_, info = env.step(np.array([2.0, 0.05]))
    x, y, th = info["true_pose"]
    route = env.route
    _, s, _ = route.project((x, y))
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    expect = np.array([R.T @ (route.point_at(s + a) - [x, y]) for a in range(2, 21, 2)])
    np.testing.assert_allclose(obs["waypoints"], expect, atol=1e-9)
    np.testing.assert_allclose(obs["goal"], R.T @ (route.goal - [x, y]), atol=1e-9)
    assert obs["waypoints"].shape == (10, 2) and env.observation_space.contains(obs)


def test_slam_route_keys_are_in_the_estimated_frame():
    env = CarSlamNavEnv("ekf", "random", difficulty=0)
    obs, info = env.reset(seed=3)
    for _ in range(40):
        obs, *_, info = env.step(np.array([2.0, 0.0]))
    x, y, th = obs["pose"]
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    np.testing.assert_allclose(obs["goal"], R.T @ (env.route.goal - [x, y]), atol=1e-9)
    assert info["position_error_m"] > 0  # the estimate, not the truth


def test_sampler_pool_holds_every_world():
    for lvl in (0, 1, 2):
        ws = WorldSampler(lvl)
        counts = [ws.world(w).n_landmarks for w in range(20)]
        assert max(counts) <= ws.tree_slots
    assert random_world(3, 1).n_landmarks == random_world(3, 1).n_landmarks


def test_observation_keys_are_the_documented_ones():
    from lmkf_gym.envs.car_nav import ROUTE_KEYS
    from lmkf_gym.envs.slam_wrapper import ESTIMATE_KEYS

    slam = CarSlamNavEnv("lmkf", "random")
    assert set(slam.observation_space.spaces) == set(ESTIMATE_KEYS) | set(ROUTE_KEYS)
    assert set(slam.slam.spaces) == set(ESTIMATE_KEYS) | set(ROUTE_KEYS)
    nav = CarNavEnv("random")
    assert set(ROUTE_KEYS) <= set(nav.observation_space.spaces)
    obs, _ = slam.reset(seed=0)
    assert set(obs) == set(ESTIMATE_KEYS) | set(ROUTE_KEYS) and slam.observation_space.contains(obs)


# -- clutter in procedural worlds (world_kwargs={"clutter_per_100m": c}) ------------------------
CLUTTER = {"clutter_per_100m": 10.0}


def test_clutter_is_opt_in_and_leaves_the_route_and_forest_of_a_seed_as_they_were():
    plain, cluttered = random_world(7, 1), random_world(7, 1, CLUTTER)
    np.testing.assert_array_equal(plain.waypoints, cluttered.waypoints)
    np.testing.assert_array_equal(plain.landmarks, cluttered.landmarks)
    assert getattr(plain, "clutter", None) is None or len(plain.clutter) == 0
    c = cluttered.clutter
    length = float(np.sum(np.hypot(*np.diff(cluttered.waypoints, axis=0).T)))
    assert c.shape == (round(length * 10.0 / 100.0), 6) and set(c[:, 0]) == {0.0, 1.0}
    np.testing.assert_array_equal(random_world(7, 1, CLUTTER).clutter, c)   # same seed, same clutter
    a_env, b_env = (CarNavEnv("random", difficulty=1, world_kwargs=CLUTTER, lidar=True) for _ in range(2))
    (ea, _), (eb, _) = _episode(a_env, 9), _episode(b_env, 9)             # same seed, same episode
    assert len(ea) == len(eb) and all(np.array_equal(x[k], y[k]) for x, y in zip(ea, eb) for k in x)
    # the default env compiles no clutter pool: the same model as before the option existed
    env = CarNavEnv("random", difficulty=1)
    assert env.physics.clutter_slots is None
    assert mujoco.mj_name2id(env.physics.model, mujoco.mjtObj.mjOBJ_GEOM, "clutter_box_0") == -1
    with pytest.raises(ValueError, match="clutter_per_100m"):
        CarNavEnv("random", world_kwargs={"clutter_per_100m": -1.0})
    with pytest.raises(ValueError, match="clutter_per_100m"):
        CarNavEnv("random", world_kwargs={"clutter_per_100m": 50.0})


def test_moved_clutter_pool_matches_a_model_compiled_for_the_world():
    """Boxes and bushes moved, turned and resized in place are seen by the lidar and hide trees
    from the oracle as in a model built from XML for that world, over several new worlds."""
    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=1, world_kwargs=CLUTTER, lidar=True,
                    max_detections=128)
    for seed in (3, 11):
        obs, info = env.reset(seed=seed)
        sc = env.scenario
        assert len(sc.clutter) >= 20
        fresh = CarNavEnv(sc, NoiseConfig.noiseless(), lidar=True, max_detections=128)
        obs2, _ = fresh.reset(seed=seed)
        # the XML rounds sizes and positions to 1e-6 m, which a grazing beam magnifies tenfold
        np.testing.assert_allclose(obs["scan"], obs2["scan"], rtol=0, atol=1e-4)
        assert np.sum(obs["scan"] < 29.0) > 20
        for k in ("det_range", "det_id"):
            np.testing.assert_allclose(obs[k], obs2[k], rtol=0, atol=1e-5)
        m = fresh.physics.model
        boxes, bushes = env.physics._pool_boxes, env.physics._pool_bushes
        kinds = sc.clutter[:, 0]
        live = np.r_[boxes[:np.sum(kinds == 0)], bushes[:np.sum(kinds == 1)]]
        ref = np.r_[[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"clutter_{i}") for i in np.flatnonzero(kinds == 0)],
                    [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"clutter_{i}") for i in np.flatnonzero(kinds == 1)]]
        for field in ("geom_pos", "geom_size", "geom_rbound", "geom_aabb", "geom_quat", "geom_type"):
            np.testing.assert_allclose(getattr(env.physics.model, field)[live], getattr(m, field)[ref], atol=1e-5)
        hidden = np.r_[boxes[np.sum(kinds == 0):], bushes[np.sum(kinds == 1):]]
        assert np.all(env.physics.model.geom_pos[hidden, 2] < -50)
        fresh.close()


def test_driving_into_moved_clutter_is_a_collision():
    env = CarNavEnv("random", NoiseConfig.noiseless(), difficulty=0, world_kwargs=CLUTTER)
    env.reset(seed=5)
    kind, x, y, yaw, a, b = env.scenario.clutter[0]
    env.reset(seed=5, options={"start_pose": [x - 6.0 - a - b, y, 0.0]})
    for _ in range(120):
        *_, term, trunc, info = env.step(np.array([2.0, 0.0]))
        if term or trunc:
            break
    assert info["collision"] and term
