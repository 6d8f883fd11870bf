"""The Task/Observer split: every registered estimator through check_env, the seed streams, the
SLAM observer's checks of estimator outputs, reset's refusals (issues 21, 22 sec. 5, 26 sec. 3)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lmkf_gym.envs  # noqa: F401  (registers the ids)
import lmkf_gym.lmkf as lmkf
from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.envs.observers import TruthObserver
from lmkf_gym.envs.slam_observer import SlamObserver
from lmkf_gym.envs.task import NavigationTask, route_time_limit_s
from lmkf_gym.lmkf.estimator import Estimator

ALLOWED = ("symmetric and normalized", "infinity", "too low")


@pytest.mark.parametrize("name", lmkf.ESTIMATORS)
def test_check_env_passes_for_every_registered_estimator(name):
    """Also dead_reckoning (no map: landmark_rmse_m is 0.0, not NaN) and at reset (nees 0.0 for
    the exact start with its zero covariance, not inf)."""
    env = gym.make("LMKF/CarSlamNav-v0", estimator=name, route_length_m=40.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert not [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED)]
    _, info = env.reset(seed=1)
    assert np.isfinite(info["nees"]) and np.isfinite(info["landmark_rmse_m"])
    if info["position_error_m"] == 0.0:       # the exact start (isam2's is 1e-20 m off)
        assert info["nees"] == 0.0
    env.close()


def test_the_three_seed_streams_are_distinct_and_unfs_no_longer_shares_the_world_seed():
    env = gym.make("LMKF/CarSlamNav-v0", estimator="unfs", scenario="random").unwrapped
    _, info = env.reset(seed=0)
    assert info["world_seed"] == 1826701615                 # the world of seed 0 is kept (issue 21)
    assert env.estimator.config.seed != info["world_seed"]
    seeds = env.seeds
    world = np.random.Generator(np.random.PCG64(np.random.SeedSequence(0))).integers(2 ** 62, size=4)
    noise = np.random.Generator(np.random.PCG64(np.random.SeedSequence(0).spawn(1)[0])).integers(2 ** 62, size=4)
    assert np.array_equal(seeds.noise_rng.bit_generator.seed_seq.spawn_key, (0,))
    assert seeds.estimator_seq.spawn_key == (1,)
    assert not np.array_equal(world, noise)
    # an unseeded reset goes on: the next pair of children, the same for the same first seed
    env.reset()
    assert env.seeds.estimator_seq.spawn_key == (3,)
    first = env.estimator.config.seed
    again = gym.make("LMKF/CarSlamNav-v0", estimator="unfs", scenario="random").unwrapped
    again.reset(seed=0)
    again.reset()
    assert again.estimator.config.seed == first
    env.close()


def test_same_seed_same_episode_and_different_seeds_different_noise():
    def run(seed):
        env = CarSlamNavEnv("unfs", "closed_loop", route_length_m=30.0)
        out = [env.reset(seed=seed)[0]["pose"]]
        for _ in range(30):
            out.append(env.step(np.array([2.0, 0.05]))[0]["pose"])
        return np.array(out), env.estimator.config.seed
    a, sa = run(4)
    b, sb = run(4)
    c, sc = run(5)
    assert np.array_equal(a, b) and sa == sb
    assert sa != sc and not np.array_equal(a, c)


def test_time_limit_is_the_one_formula():
    assert route_time_limit_s(100.0, 2.0) == 1.5 * 100.0 / 2.0 + 20.0
    nav = CarNavEnv("closed_loop", route_length_m=50.0)
    assert nav.time_limit_s == pytest.approx(2.0 * nav.route.length / 1.0 + 60.0)
    rnd = CarNavEnv("random", difficulty=1)
    rnd.reset(seed=0)
    assert rnd.time_limit_s == pytest.approx(1.5 * rnd.route.length / rnd.max_speed_mps + 20.0)


def test_task_rewards_progress_goal_and_collision_from_the_truth():
    from lmkf_gym.envs.route import Route
    task = NavigationTask(0.1, goal_radius_m=1.0, goal_bonus=10.0, collision_penalty=5.0)
    task.set_route(Route([[0.0, 0.0], [10.0, 0.0]]))
    task.reset((0.0, 0.0, 0.0), {})
    r, term, trunc, info = task.step((3.0, 0.5, 0.0), False, False, {})
    assert r == pytest.approx(3.0) and not term and not trunc and info["cross_track_m"] == pytest.approx(0.5)
    r, term, _, info = task.step((9.5, 0.0, 0.0), False, False, {})
    assert term and info["goal_reached"] and r == pytest.approx(6.5 + 10.0)
    task.reset((0.0, 0.0, 0.0), {})
    r, term, _, _ = task.step((0.0, 0.0, 0.0), True, False, {})
    assert term and r == -5.0
    assert NavigationTask.truncated(False, False, True) and not NavigationTask.truncated(True, False, True)


def test_the_observers_take_a_value_not_the_env():
    """The SLAM observer reads nothing of the env: driven by hand from the env's setup value and
    raw observations it gives the env's own observations."""
    env = CarSlamNavEnv("lmkf", "closed_loop", route_length_m=30.0)
    obs, _ = env.reset(seed=2)
    raw_env = CarNavEnv("closed_loop", route_length_m=30.0)
    raw, info = super(CarNavEnv, raw_env).reset(seed=2)
    mine = SlamObserver("lmkf")
    o, _ = mine.reset(raw_env.episode_setup(), raw, info)
    for key in obs:
        np.testing.assert_array_equal(o[key], obs[key])
    for _ in range(25):
        a = np.array([2.0, 0.1])
        obs, *_ = env.step(a)
        raw, _, _, _, info = super(CarNavEnv, raw_env).step(a)
        o, _ = mine.step(raw, info)
    for key in obs:
        np.testing.assert_array_equal(o[key], obs[key])
    truth = CarNavEnv("closed_loop", route_length_m=30.0, observer=TruthObserver(at_waypoint_m=3.0))
    assert truth.at_waypoint_m == 3.0 and "waypoint_index" in truth.reset(seed=0)[1]


# -- issue 22 sec. 5: the SLAM observer checks every output it reads -------------------------
class _Broken(Estimator):
    """A plug-in whose one output is malformed: ``attr`` -> ``value``."""

    name = "broken"
    has_heading_state = True
    builds_map = True

    def __init__(self, attr=None, value=None):
        super().__init__()
        self.attr, self.value = attr, value

    def _out(self, attr, good):
        return self.value if attr == self.attr else good

    def predict(self, control, dt):
        pass

    def update(self, detections):
        pass

    pose = property(lambda self: self._out("pose", np.zeros(3)))
    pose_cov = property(lambda self: self._out("pose_cov", np.eye(3) * 0.1))
    position_cov = property(lambda self: self._out("position_cov", np.eye(2) * 0.1))
    landmark_ids = property(lambda self: self._out("landmark_ids", np.arange(2)))
    landmark_means = property(lambda self: self._out("landmark_means", np.ones((2, 2))))
    landmark_covs = property(lambda self: self._out("landmark_covs", np.tile(np.eye(2), (2, 1, 1))))
    state_size = 3


BROKEN = [
    ("pose", np.zeros(2), "pose has shape (2,)"),
    ("pose", np.array([0.0, np.nan, 0.0]), "non-finite pose"),
    ("position_cov", np.eye(1), "position_cov has shape (1, 1)"),
    ("position_cov", -np.eye(2), "position_cov is not positive semi-definite"),
    ("position_cov", np.array([[1.0, 0.5], [0.0, 1.0]]), "position_cov is not symmetric"),
    ("pose_cov", np.eye(2), "pose_cov has shape (2, 2)"),
    ("pose_cov", np.diag([1.0, 1.0, np.nan]), "pose_cov is not finite"),
    ("pose_cov", np.diag([1.0, 1.0, -1.0]), "pose_cov is not positive semi-definite"),
    ("landmark_means", np.ones((2, 3)), "landmark_means has shape (2, 3)"),
    ("landmark_means", np.full((2, 2), np.inf), "non-finite landmark_means"),
    ("landmark_covs", np.ones((2, 2)), "landmark_covs has shape (2, 2)"),
    ("landmark_covs", np.tile(np.diag([1.0, np.nan]), (2, 1, 1)), "landmark_covs is not finite"),
    ("landmark_covs", np.tile(np.diag([1.0, -2.0]), (2, 1, 1)), "landmark_covs is not positive semi-definite"),
    ("landmark_ids", np.zeros((2, 1), dtype=int), "landmark_ids must be a 1-D integer array"),
]


@pytest.mark.parametrize("attr,value,reason", BROKEN, ids=[b[2] for b in BROKEN])
def test_a_malformed_estimator_output_ends_the_episode_naming_the_attribute(attr, value, reason):
    env = CarSlamNavEnv(_Broken(attr, value), "closed_loop", route_length_m=30.0)
    obs, info = env.reset(seed=0)
    assert info["estimator_failed"] and reason in info["estimator_failure"], info["estimator_failure"]
    assert env.observation_space.contains(obs)
    obs, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
    assert trunc and not term and env.observation_space.contains(obs)


def test_a_well_formed_plug_in_runs():
    env = CarSlamNavEnv(_Broken(), "closed_loop", route_length_m=30.0)
    _, info = env.reset(seed=0)
    assert not info["estimator_failed"], info["estimator_failure"]


def test_a_start_pose_inside_a_tree_is_refused_at_reset():
    env = CarNavEnv("closed_loop")
    tree = np.asarray(env.scenario.landmarks[0], dtype=float)
    with pytest.raises(ValueError, match="inside a tree"):
        env.reset(seed=0, options={"start_pose": [tree[0], tree[1], 0.0]})
    env.reset(seed=0)  # the env stays usable


@pytest.mark.parametrize("options,match", [([1, 2], "must be a dict"),
                                           ({"start_pos": [0, 0, 0]}, "'start_pos'.*start_pose")])
def test_bad_reset_options_are_refused_naming_the_key(options, match):
    env = gym.make("LMKF/CarSlamNav-v0")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_raw_arrays_are_shared_only_with_an_observer_that_keeps_none():
    """CarSlamNav's SLAM observer keeps no raw key: on a step without detections it gets the
    shared read-only raw arrays; CarNav returns its raw keys, fresh and writable every step."""
    slam = CarSlamNavEnv("lmkf", scenario="closed_loop")
    assert slam.raw_private and not CarNavEnv(scenario="closed_loop").raw_private
    slam.reset(seed=0)
    seen, step = [], slam.observer.step
    slam.observer.step = lambda raw, info: (seen.append((raw, info["epoch"])), step(raw, info))[1]
    for _ in range(3):
        slam.step(np.array([1.0, 0.0]))
    raw, epoch = seen[0]
    assert not epoch and raw["det_range"] is slam._no_detections[0] and not raw["det_range"].flags.writeable
    assert not raw["epoch"].flags.writeable
    nav = CarNavEnv(scenario="closed_loop")
    first, _ = nav.reset(seed=0)
    for _ in range(2):
        obs, *_ = nav.step(np.array([1.0, 0.0]))
        for key in ("det_range", "det_bearing", "det_id", "det_mask", "epoch"):
            assert obs[key] is not first[key] and obs[key].flags.writeable
        first = obs
