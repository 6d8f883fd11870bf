"""The per-step fast paths of the navigation envs equal the plain formulas bit for bit.

The SLAM wrapper's landmark keys, the route guide's lookahead points and the route tracker's
projection are written for speed (floats precomputed per segment, the nearest landmarks of a
small map searched in Python floats, argpartition on large maps, the products used as the keys,
segments skipped by a distance bound). Each is checked here, every step of an episode, against the
straightforward computation it replaces: equal arrays, not close ones.
"""

import math

import numpy as np
import pytest

from lmkf_gym.agents import EstimateFollower
from lmkf_gym.envs.car_nav import CarSlamNavEnv
from lmkf_gym.envs.route import Route, RouteGuide, RouteTracker
from lmkf_gym.envs import slam_observer
from lmkf_gym.envs.slam_observer import SlamObserver


def _reference_landmarks(est, pose, k):
    """The k nearest mapped landmarks and their covariances in the frame of ``pose``."""
    means, covs = est.landmark_means, est.landmark_covs
    lm, lm_cov, mask = np.zeros(2 * k), np.zeros(4 * k), np.zeros(k)
    if means.shape[0]:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        d = means - pose[:2]
        near = np.argsort(np.einsum("ij,ij->i", d, d), kind="stable")[:k]
        m = near.shape[0]
        R = np.array([[c, -s], [s, c]])
        lm[:2 * m] = (d[near] @ R).ravel()
        lm_cov[:4 * m] = (R.T @ covs[near] @ R).ravel()
        mask[:m] = 1.0
    return lm, lm_cov, mask


def _reference_lookahead(route, s_here, segment, x, y, theta, lookahead):
    """Route points ``lookahead`` m of arc length ahead of ``s_here`` (clipped to the goal), in
    the frame of (x, y, theta): the segment walk in plain floats."""
    pts = [(float(a), float(b)) for a, b in route.waypoints]
    cum = [float(v) for v in route.cum]
    c, s = math.cos(theta), math.sin(theta)
    last_seg = len(pts) - 2
    j = min(segment, max(last_seg, 0))
    out = []
    for a in lookahead:
        sa = min(s_here + a, route.length)
        while j < last_seg and cum[j + 1] <= sa:
            j += 1
        (ax, ay), (bx, by) = pts[j], pts[j + 1]
        t = (sa - cum[j]) / (cum[j + 1] - cum[j])
        qx, qy = ax + t * (bx - ax) - x, ay + t * (by - ay) - y
        out.append((c * qx + s * qy, -s * qx + c * qy))
    return np.array(out)


def _reference_projection(route, px, py, first, last):
    """(segment, arc length, distance) of the nearest foot on segments first..last."""
    best = None
    for j in range(first, last + 1):
        (ax, ay), (bx, by) = route.waypoints[j].tolist(), route.waypoints[j + 1].tolist()
        dx, dy, L = bx - ax, by - ay, float(route.seg_len[j])
        t = min(max(((px - ax) * dx + (py - ay) * dy) / (L * L), 0.0), 1.0)
        d = math.hypot(ax + t * dx - px, ay + t * dy - py)
        if best is None or d < best[2]:
            best = (j, float(route.cum[j]) + t * L, d)
    return best


@pytest.mark.parametrize("kw", [dict(scenario="random", difficulty=1, k_landmarks=8),
                                dict(scenario="closed_loop", k_landmarks=3, at_waypoint_m=5.0)],
                         ids=["random-level1-k8", "closed_loop-k3-large-map"])
def test_slam_nav_keys_equal_the_plain_formulas(kw, monkeypatch):
    """Every step: the landmark keys, the lookahead points and both route trackers. The
    closed-loop run with the argpartition cut from 24 landmarks on (monkeypatched: the stored
    worlds have fewer than the default 400) exercises the cut."""
    monkeypatch.setattr(slam_observer, "_PARTITION_FROM", 24)
    env = CarSlamNavEnv("lmkf", **kw)
    k = env.k_landmarks
    f = EstimateFollower(2.0)
    obs, info = env.reset(seed=5)
    biggest_map = 0
    truth = RouteTracker(env.route)
    truth.reset(info["true_pose"][:2])
    for _ in range(400):
        est = env.estimator
        lm, lm_cov, mask = _reference_landmarks(est, obs["pose"], k)
        assert np.array_equal(obs["landmarks"], lm) and np.array_equal(obs["landmarks_cov"], lm_cov)
        assert np.array_equal(obs["landmarks_mask"], mask)
        g = env.guide
        x, y, th = obs["pose"].tolist()
        ahead = _reference_lookahead(env.route, g.tracker.progress_m, g.tracker.segment, x, y, th, g.lookahead_m)
        assert np.array_equal(obs["waypoints"], ahead)
        biggest_map = max(biggest_map, est.n_landmarks)
        obs, _, term, trunc, info = env.step(f.act(obs, 0.1))
        assert env.tracker.progress_m == truth.update(info["true_pose"][:2])[0]
        if term or trunc:
            break
    if kw["scenario"] == "closed_loop":
        assert biggest_map > 24  # the partition path ran


def test_route_tracker_projection_equals_the_plain_loop():
    rng = np.random.default_rng(0)
    wp = np.cumsum(rng.uniform(0.5, 6.0, size=(40, 2)) * rng.choice([-1, 1], size=(40, 2)), axis=0)
    route = Route(wp)
    for _ in range(500):
        px, py = (wp[rng.integers(len(wp))] + rng.normal(0.0, 3.0, 2)).tolist()
        first = int(rng.integers(len(route.seg_len)))
        last = min(first + int(rng.integers(0, 8)), len(route.seg_len) - 1)
        assert route.project((px, py), first, last) == _reference_projection(route, px, py, first, last)


def test_route_projection_skipping_far_segments_equals_the_plain_loop():
    """Route._project_few skips segments by a distance bound: the same (segment, s, distance)
    as the plain loop over every segment, on self-crossing routes, scales from 0.1 m to 10 km,
    points on vertices and midpoints (ties), and for non-finite points (nothing skipped)."""
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 4.0 * np.pi, 80)
    for trial in range(60):
        scale = 10.0 ** rng.uniform(-1, 4)
        if trial % 3 == 0:  # a figure eight driven twice: crossings and repeated parts
            wp = scale * np.c_[np.cos(t), np.sin(2 * t)]
        else:
            wp = np.cumsum(rng.normal(size=(int(rng.integers(2, 50)), 2)) * scale, axis=0)
        route = Route(wp)
        n_seg = len(route.seg_len)
        for _ in range(80):
            first = int(rng.integers(n_seg))
            last = min(first + int(rng.integers(0, 31)), n_seg - 1)
            if rng.random() < 0.3:
                j = int(rng.integers(n_seg))
                a, b = route.waypoints[j], route.waypoints[j + 1]
                px, py = (a + rng.choice([0.0, 0.5, 1.0]) * (b - a)).tolist()
            else:
                px, py = (wp.mean(axis=0) + rng.normal(size=2) * 3.0 * scale).tolist()
            assert route._project_few(px, py, first, last) == _reference_projection(route, px, py, first, last)
    for px, py in ((math.nan, 0.0), (math.inf, 1.0), (-math.inf, math.inf)):
        got = route._project_few(px, py, 0, min(5, n_seg - 1))
        want = _reference_projection(route, px, py, 0, min(5, n_seg - 1))
        assert got[0] == want[0] and all(a == b or (a != a and b != b) for a, b in zip(got[1:], want[1:]))


def test_route_guide_last_points_are_the_lookahead_in_the_world_frame():
    route = Route([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    guide = RouteGuide(route)
    assert guide.last_points is None
    obs = guide.observe(2.0, 0.5, 0.3)
    world = np.array(guide.last_points)
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose((world - [2.0, 0.5]) @ np.array([[c, -s], [s, c]]), obs["waypoints"], atol=1e-12)
    np.testing.assert_allclose(world[0], [4.0, 0.0], atol=0.6)  # 2 m ahead of the projection at x = 2


def test_nearest_is_the_stable_argsort_with_ties():
    rng = np.random.default_rng(1)
    for n in (1, 3, 8, 9, 70, 500):
        for k in (1, 3, 8):
            dist2 = rng.integers(0, 6, size=n).astype(float)  # many ties
            np.testing.assert_array_equal(SlamObserver._nearest(dist2, k),
                                          np.argsort(dist2, kind="stable")[:k])


def test_plain_nearest_of_a_small_map_is_the_numpy_search():
    """SlamObserver._nearest_plain (maps of up to _PLAIN_UP_TO landmarks, Python floats): the
    indices of the stable argsort of einsum's squared distances, and offsets equal to d[near]
    (also with ties: repeated landmarks, integer coordinates); None when a distance is NaN."""
    rng = np.random.default_rng(3)
    est = SlamObserver.__new__(SlamObserver)
    for trial in range(3000):
        n = int(rng.integers(1, slam_observer._PLAIN_UP_TO + 1))
        k = int(rng.integers(1, 10))
        scale = 10.0 ** rng.uniform(-2, 3)
        means = rng.normal(size=(n, 2)) * scale
        if trial % 3 == 0:
            means[rng.integers(n, size=n // 2)] = means[0]
            means = np.round(means)
        x, y = (np.round(rng.normal(size=2) * scale) if trial % 2 else rng.normal(size=2) * scale).tolist()
        est._map_means, est._map_xy = means, None
        near, d_near = est._nearest_plain(x, y, k)
        d = means - np.array([x, y])
        want = np.argsort(np.einsum("ij,ij->i", d, d), kind="stable")[:k]
        assert near == want.tolist()
        np.testing.assert_array_equal(d_near, d[want])
        assert d_near.dtype == np.float64 and d_near.flags.c_contiguous
    est._map_means, est._map_xy = np.array([[1.0, np.nan], [0.0, 0.0]]), None
    assert est._nearest_plain(0.0, 0.0, 2) is None


def test_rotated_landmarks_are_the_per_landmark_products_bit_for_bit():
    """SlamObserver._rotated (three stacked matrix products) gives the bytes of
    ``(d[near] @ R).ravel()`` and ``(R.T @ C[near] @ R).ravel()``: one landmark (numpy's
    vector-matrix product) to 8, maps of 1 to 600, covariances over 11 orders of magnitude."""
    rng = np.random.default_rng(11)
    obs = SlamObserver.__new__(SlamObserver)
    for trial in range(1500):
        n = int(rng.integers(1, 600 if trial % 50 == 0 else 40))
        m = int(rng.integers(1, min(n, 8) + 1))
        th = float(rng.uniform(-7.0, 7.0))
        c, s = math.cos(th), math.sin(th)
        R = np.array((c, -s, s, c)).reshape(2, 2)
        covs = rng.normal(size=(n, 2, 2)) * 10.0 ** rng.uniform(-8, 3, size=(n, 1, 1))
        near = rng.permutation(n)[:m]
        near = near.tolist() if trial % 2 else near     # the Python search's list, numpy's array
        d_near = rng.normal(size=(m, 2)) * 10.0 ** rng.uniform(-3, 3)
        obs._map_covs, obs._map_covs_t = covs, None
        rel, rel_cov = obs._rotated(near, d_near, R)
        assert rel.tobytes() == (d_near @ np.array([[c, -s], [s, c]])).ravel().tobytes()
        assert rel_cov.tobytes() == (R.T @ covs[near] @ R).ravel().tobytes()
        assert rel.shape == (2 * m,) and rel_cov.shape == (4 * m,)
