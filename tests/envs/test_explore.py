"""LMKF/CarExplore-v0 and its task: the reward is the entropy decrease, the metrics the truth."""

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import lmkf_gym.envs  # noqa: F401
import lmkf_gym.models as models
from lmkf_gym.envs.explore_task import ExplorationTask, posterior_entropy
from lmkf_gym.envs.worlds import WORLD_SPLITS


def _h(cov):
    """Differential entropy of a 2-D Gaussian, computed by scipy (independent of the module)."""
    return float(multivariate_normal(mean=[0.0, 0.0], cov=np.asarray(cov)).entropy())


def test_reward_is_the_entropy_decrease_on_a_hand_made_two_step_case():
    sigma0, floor = 12.5, 0.01
    task = ExplorationTask(0.1, time_limit_s=1.0, prior_sigma_m=sigma0, floor_m=floor, collision_penalty=3.0,
                           time_cost=2.0)
    f = floor ** 2 * np.eye(2)
    h0 = _h(sigma0 ** 2 * np.eye(2))
    P0 = np.zeros((2, 2))                                 # the known start
    P1 = np.array([[0.04, 0.01], [0.01, 0.09]])          # drift, nothing mapped
    P2 = np.array([[0.02, 0.0], [0.0, 0.03]])            # a landmark mapped
    C = np.array([[0.3, -0.1], [-0.1, 0.2]])
    H0 = _h(P0 + f)
    H1 = _h(P1 + f)
    H2 = _h(P2 + f) + _h(C + f) - h0
    task.reset(task.entropy_of(P0, np.zeros((0, 2, 2))), False, {})
    r1, *_ , i1 = task.step(task.entropy_of(P1, np.zeros((0, 2, 2))), False, False, False, {})
    r2, *_ , i2 = task.step(task.entropy_of(P2, C[None]), True, False, False, {})
    assert i1["reward_info"] == pytest.approx(H0 - H1, rel=1e-12) and i1["reward_info"] < 0
    assert i2["reward_info"] == pytest.approx(H1 - H2, rel=1e-12) and i2["reward_info"] > 0
    assert r1 == pytest.approx(H0 - H1 - 0.2) and r2 == pytest.approx(H1 - H2 - 3.0 - 0.2)
    assert i2["reward_collision"] == -3.0 and i2["collisions"] == 1


def test_env_reward_info_is_the_entropy_decrease_of_the_estimators_own_covariances():
    env = gym.make("LMKF/CarExplore-v0", estimator="ekf").unwrapped
    env.reset(seed=4)
    sigma0 = 0.5 * env.noise.max_range_m

    def H():
        est = env.estimator
        h = _h(est.position_cov + 1e-4 * np.eye(2))
        return h + sum(_h(c + 1e-4 * np.eye(2)) - _h(sigma0 ** 2 * np.eye(2)) for c in est.landmark_covs)

    before = H()
    seen_gain = False
    for _ in range(30):
        _, r, _, _, info = env.step(np.array([1.5, 0.1]))
        after = H()
        assert info["reward_info"] == pytest.approx(before - after, rel=1e-9, abs=1e-9)
        assert r == pytest.approx(info["reward_info"] + info["reward_collision"] + info["reward_time"])
        seen_gain |= info["reward_info"] > 1.0
        before = after
    assert seen_gain  # new trees were mapped on the way


def _line_world():
    """Three trees beside and on a straight line along +x from the origin."""
    return models.Scenario(name="line", waypoints=np.array([[0.0, 0.0], [60.0, 0.0]]),
                           landmarks=np.array([[10.0, 4.0], [20.0, -4.0], [30.0, 0.0]]),
                           landmark_radii=np.array([0.3, 0.3, 0.3]), start_pose=np.array([0.0, 0.0, 0.0]))


def test_metrics_of_a_scripted_drive_have_the_known_answer():
    """Straight at 1 m/s for 20 s: all three trees in range (mapped within 0.5 m), no contact
    before the tree at x = 30, the covered area the stadium 2 r L + pi r^2 of the true path."""
    env = gym.make("LMKF/CarExplore-v0", scenario=_line_world(), time_limit_s=20.0, map_cell_m=0.25,
                   visit_radius_m=5.0).unwrapped
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
        done = term or trunc
    assert info["time_limit"] and info["trees_total"] == 3 and info["trees_mapped"] == 3
    assert info["trees_mapped_fraction"] == 1.0 and info["collisions"] == 0
    assert 0.0 < info["map_rmse_m"] < 0.5 and 0.0 < info["ate_m"] < 0.5 and math.isfinite(info["final_nees"])
    path = np.array(env._true_xy)
    L = float(np.hypot(*(path[-1] - path[0])))
    assert 18.0 < L < 20.5
    assert info["area_covered_m2"] == pytest.approx(2 * 5.0 * L + math.pi * 25.0, rel=0.03)


def test_driving_into_a_tree_counts_one_collision_and_pays_the_penalty_while_touching():
    env = gym.make("LMKF/CarExplore-v0", scenario=_line_world(), time_limit_s=40.0,
                   collision_penalty=5.0).unwrapped
    env.reset(seed=0)
    touching = 0
    done = False
    while not done:
        _, r, term, trunc, info = env.step(np.array([2.0, 0.0]))
        touching += info["collision"]
        assert info["reward_collision"] == (-5.0 if info["collision"] else 0.0)
        done = term or trunc
    assert touching > 1 and info["collisions"] == 1


def test_same_seed_gives_the_same_world_and_episode():
    def run(seed):
        env = gym.make("LMKF/CarExplore-v0", difficulty=1).unwrapped
        obs, info = env.reset(seed=seed)
        out = [info["world_seed"], env.scenario.landmarks.copy()]
        rng = np.random.default_rng(1)
        for _ in range(40):
            obs, r, *_ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
            out.append((r, {k: v.copy() for k, v in obs.items()}))
        return out

    a, b, c = run(7), run(7), run(8)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and a[0] != c[0]
    for (ra, oa), (rb, ob) in zip(a[2:], b[2:]):
        assert ra == rb and all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_world_splits_are_disjoint():
    seen = {}
    for split in WORLD_SPLITS:
        env = gym.make("LMKF/CarExplore-v0", world_split=split).unwrapped
        lo, hi = WORLD_SPLITS[split]
        seen[split] = set()
        for s in range(5):
            _, info = env.reset(seed=s)
            assert lo <= info["world_seed"] < hi
            seen[split].add(info["world_seed"])
    splits = list(seen)
    for i, a in enumerate(splits):
        for b in splits[i + 1:]:
            assert not seen[a] & seen[b]
            assert WORLD_SPLITS[a][1] <= WORLD_SPLITS[b][0] or WORLD_SPLITS[b][1] <= WORLD_SPLITS[a][0]


def test_visited_window_marks_the_start_and_the_survey_boundary():
    env = gym.make("LMKF/CarExplore-v0").unwrapped
    obs, _ = env.reset(seed=2)
    g = obs["visited"].reshape(16, 16)
    assert g[7, 7] == 1.0 and g[8, 8] == 1.0          # around the car: visited
    assert set(np.unique(g)) <= {-1.0, 0.0, 1.0} and (g == 0.0).any()


@pytest.mark.parametrize("estimator", ["lmkf", "lmkf_corr", "ekf_compass", "ekf", "unfs"])
def test_every_estimator_runs_and_a_plug_in_object_too(estimator):
    env = gym.make("LMKF/CarExplore-v0", estimator=estimator, time_limit_s=3.0).unwrapped
    env.reset(seed=0)
    done = False
    while not done:
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
        assert math.isfinite(r)
        done = term or trunc
    assert info["time_limit"] and not info["estimator_failed"] and info["trees_total"] > 0


def test_plug_in_estimator_object():
    import lmkf_gym.lmkf as lmkf
    est = lmkf.build("ekf", lmkf.NoiseConfig(), wheelbase_m=1.0, initial_pose=(0.0, 0.0, 0.0))
    env = gym.make("LMKF/CarExplore-v0", estimator=est, time_limit_s=1.0).unwrapped
    env.reset(seed=0)
    _, r, *_ = env.step(np.array([1.0, 0.0]))
    assert math.isfinite(r)


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="time_limit_s"):
        gym.make("LMKF/CarExplore-v0", time_limit_s=-1.0)
    with pytest.raises(ValueError, match="grid_size"):
        gym.make("LMKF/CarExplore-v0", grid_size=0)
    with pytest.raises(ValueError, match="valid choices: lmkf"):
        gym.make("LMKF/CarExplore-v0", estimator="nope")


def test_posterior_entropy_counts_the_prior_of_each_mapped_landmark():
    C = np.eye(2) * 0.1
    h1 = posterior_entropy(np.eye(2), C[None], 10.0, 0.01)
    h2 = posterior_entropy(np.eye(2), np.stack([C, C]), 10.0, 0.01)
    assert h2 - h1 == pytest.approx(_h(C + 1e-4 * np.eye(2)) - _h(100.0 * np.eye(2)))


def test_sb3_checker_passes_on_defaults():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    import warnings
    env = gym.wrappers.RescaleAction(gym.make("LMKF/CarExplore-v0").unwrapped, -1.0, 1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    allowed = ("symmetric and normalized", "infinity", "too low", "dtype float64")
    assert not [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]


def test_record_video_shows_the_mapped_trees_and_the_visited_area(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.make("LMKF/CarExplore-v0", render_mode="rgb_array", time_limit_s=4.0, render_camera="map")
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "video"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.array([2.0, 0.0]))
        done = term or trunc
    frame = env.unwrapped.render()
    env.close()
    assert list((tmp_path / "video").glob("*.mp4"))
    green = (frame[..., 1] > 180) & (frame[..., 0] < 80) & (frame[..., 2] < 110)
    assert green.sum() > 20  # trees mapped within 0.5 m are drawn green


def test_batched_env_equals_sync_vector_env_bit_for_bit():
    from lmkf_gym.envs.vector import BatchedEnv
    kw = dict(time_limit_s=6.0)
    batched = gym.make_vec("LMKF/CarExplore-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    ref = gym.vector.SyncVectorEnv([lambda: gym.make("LMKF/CarExplore-v0", **kw)] * 2)
    assert isinstance(batched, BatchedEnv)
    try:
        got, want = batched.reset(seed=3), ref.reset(seed=3)
        rng = np.random.default_rng(0)
        low, high = batched.single_action_space.low, batched.single_action_space.high
        metrics_seen = False
        for _ in range(130):   # two autoresets per car
            a = rng.uniform(low, high, (2, 2))
            got, want = batched.step(a), ref.step(a)
            for g, w in zip(got[:4], want[:4]):
                if isinstance(g, dict):
                    assert all(np.array_equal(g[k], w[k]) for k in w)
                else:
                    assert np.array_equal(g, w)
            gi, wi = got[4], want[4]
            assert set(gi) == set(wi) and all(np.array_equal(gi[k], wi[k], equal_nan=gi[k].dtype.kind == "f")
                                              for k in wi)
            metrics_seen |= "trees_mapped" in gi
        assert metrics_seen
    finally:
        batched.close()
        ref.close()
