"""Property tests (hypothesis) of every estimator of :data:`lmkf.ESTIMATORS` under valid input.

Issue 12, section 1: for any valid configuration (sigmas 1e-6 to 10, wheelbase 0.3-5 m, known
or unknown association) and any valid sequence of ``predict`` (dt 1e-9 to 100 s, speeds to
50 m/s, headings and bearings including exactly +-pi) and ``update`` (epochs of 0 to 300
detections, range 0, duplicate ids), after every call:

* the pose is finite;
* the pose covariance, the full covariance (where the estimator has one; for UnFS every
  particle's pose and landmark covariances) and every landmark covariance are finite,
  symmetric and PSD within ``TOL`` = 1e-9 relative to their own scale (the largest absolute
  eigenvalue);
* no call raises.

The number of examples per estimator is CI-sized (``LMKF_FUZZ_EXAMPLES``, default 40) and the
run is deterministic (``derandomize=True``, no example database), so CI sees the same cases
every time; failures are not shrunk unless ``LMKF_FUZZ_SHRINK=1``. A larger run:
``LMKF_FUZZ_EXAMPLES=3000 LMKF_FUZZ_SHRINK=1 pytest tests/lmkf/test_fuzz_estimators.py
--hypothesis-show-statistics`` (docs/reliability.md). ``LMKF_FUZZ_SEED=N`` draws another
reproducible set (seed N, not derandomized) and keeps failures in hypothesis's database
(``.hypothesis/``), which replays them first next time.

Estimators that still fail are marked ``xfail(strict=True)`` with their owner: the mark fails
as soon as the estimator passes, so it has to be removed then.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

import lmkf_gym.lmkf as lmkf
from lmkf_gym.lmkf.estimator import Control, Detections

TOL = 1e-9
EXAMPLES = int(os.environ.get("LMKF_FUZZ_EXAMPLES", "40"))
#: shrinking a failure to a minimal case is slow: only when asked (LMKF_FUZZ_SHRINK=1)
PHASES = (Phase.explicit, Phase.generate) + ((Phase.shrink,) if os.environ.get("LMKF_FUZZ_SHRINK") else ())
SEED = os.environ.get("LMKF_FUZZ_SEED")
PI = math.pi

#: estimators that still fail the properties at the CI profile: name -> owner and what fails
XFAIL: dict[str, str] = {}


# -- strategies ------------------------------------------------------------------------------
def _log_uniform(lo_exp, hi_exp):
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0 ** e)


sigmas = st.one_of(st.sampled_from([1e-6, 10.0]), _log_uniform(-6, 1))
headings = st.one_of(st.sampled_from([PI, -PI, 0.0]), st.floats(-PI, PI))
bearings = st.one_of(st.sampled_from([PI, -PI, 0.0]), st.floats(-PI, PI))
ranges = st.one_of(st.sampled_from([0.0, 1e-12, 1e4]), st.floats(0.0, 100.0), st.floats(100.0, 200.0),
                   st.floats(0.0, 1e4))
speeds = st.one_of(st.sampled_from([0.0, 50.0, -50.0]), st.floats(-50.0, 50.0))
steerings = st.one_of(st.sampled_from([0.0, 1.5, -1.5]), st.floats(-1.5, 1.5))
dts = st.one_of(st.sampled_from([1e-9, 100.0]), _log_uniform(-9, 2))


@st.composite
def configs(draw, name):
    """Keyword fields of ``name``'s config: the common ones and a few of its own."""
    cls = lmkf.estimator_class(name).config_class
    fields = set(cls.field_names())
    cfg = dict(sigma_v_mps=draw(sigmas), sigma_G_rad=draw(sigmas), sigma_theta_rad=draw(sigmas),
               sigma_r_m=draw(sigmas), sigma_phi_rad=draw(sigmas),
               wheelbase_m=draw(st.floats(0.3, 5.0)), known_association=draw(st.booleans()),
               sensor_offset_m=draw(st.sampled_from([(0.0, 0.0), (0.95, 0.5)])))
    if "initial_position_std_m" in fields:
        cfg["initial_position_std_m"] = draw(st.sampled_from([0.0, 1.0, 100.0]))
    if "n_particles" in fields:
        cfg["n_particles"] = draw(st.integers(1, 5))
    if "seed" in fields:
        cfg["seed"] = draw(st.integers(0, 2 ** 16))
    return cfg


@st.composite
def small_epochs(draw):
    m = draw(st.integers(0, 6))
    return ("update", dict(r=draw(st.lists(ranges, min_size=m, max_size=m)),
                           b=draw(st.lists(bearings, min_size=m, max_size=m)),
                           ids=draw(st.lists(st.integers(-1, 4), min_size=m, max_size=m)),
                           h=draw(headings)))


def seeded_epoch(seed, m, h):
    """An update of m detections drawn from ``seed``, special values mixed in."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.0, 60.0, m)
    r[rng.random(m) < 0.05] = 0.0
    b = rng.uniform(-PI, PI, m)
    b[rng.random(m) < 0.05] = PI
    b[rng.random(m) < 0.05] = -PI
    ids = rng.integers(-1, m // 2, m)
    return ("update", dict(r=r.tolist(), b=b.tolist(), ids=ids.tolist(), h=h))


@st.composite
def large_epochs(draw):
    """40 or 300 detections drawn from a seed (cheap for hypothesis), special values mixed in."""
    m = draw(st.sampled_from([40, 300]))
    seed = draw(st.integers(0, 2 ** 16))
    return seeded_epoch(seed, m, draw(headings))


def revisit_sequence(seed, unknown=True):
    """(config, calls) drawn from ``seed``: a world of 6 landmarks within 160 m seen from the
    true pose at 8 epochs, between them a drive of up to 50 m/s for up to 40 s; sigma_phi =
    1e-6 rad, the other sigmas log-uniform in [1e-6, 10], unknown association. The shape of
    issue 22's non-PSD EKF cases: a pose variance of ~1e4 m^2 collapsed by precise bearings
    of far landmarks that are already mapped."""
    rng = np.random.default_rng(seed)
    sig = lambda: float(10.0 ** rng.uniform(-6, 1))  # noqa: E731
    cfg = dict(sigma_v_mps=sig(), sigma_G_rad=sig(), sigma_theta_rad=sig(), sigma_r_m=sig(), sigma_phi_rad=1e-6,
               wheelbase_m=float(rng.uniform(0.3, 5)), known_association=not unknown)
    lm = rng.uniform(-160, 160, (6, 2))
    pose = np.zeros(3)
    ops = []
    for _ in range(8):
        d = lm - pose[:2]
        b = (np.arctan2(d[:, 1], d[:, 0]) - pose[2] + PI) % (2 * PI) - PI
        r = np.hypot(d[:, 0], d[:, 1]) + rng.normal(0, 1, 6) * cfg["sigma_r_m"]
        ops.append(("update", dict(r=r.tolist(), b=b.tolist(), ids=[-1] * 6, h=float(pose[2]))))
        v, G, dt = float(rng.uniform(-50, 50)), float(rng.uniform(-1.5, 1.5)), float(10 ** rng.uniform(-2, 1.6))
        ops.append(("predict", dict(v=v, G=G, h=float(pose[2]), dt=dt)))
        pose = pose + np.array([v * dt * np.cos(pose[2] + G), v * dt * np.sin(pose[2] + G),
                                v * dt * np.sin(G) / cfg["wheelbase_m"]])
        pose[2] = (pose[2] + PI) % (2 * PI) - PI
    return cfg, ops


predicts = st.builds(lambda v, g, h, dt: ("predict", dict(v=v, G=g, h=h, dt=dt)),
                     speeds, steerings, headings, dts)
operations = st.lists(st.one_of(predicts, small_epochs(), predicts, small_epochs(), large_epochs()),
                      min_size=1, max_size=10)


# -- invariants --------------------------------------------------------------------------------
def check_psd(what, M):
    """Finite, symmetric and PSD within TOL relative to the matrix's own scale."""
    M = np.asarray(M, dtype=float)
    assert np.all(np.isfinite(M)), f"{what} is not finite"
    if M.size == 0:
        return
    w = np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, -1, -2)))
    scale = np.abs(w).max(axis=-1)
    asym = np.abs(M - np.swapaxes(M, -1, -2)).max(axis=(-2, -1))
    assert np.all(asym <= TOL * scale), f"{what} not symmetric: {asym.max():.3g} vs scale {scale.max():.3g}"
    rel = w.min(axis=-1) / np.where(scale > 0, scale, 1.0)
    assert np.all(rel >= -TOL), f"{what} not PSD: relative eigenvalue {rel.min():.3g}"


def check_invariants(est):
    pose = np.asarray(est.pose, dtype=float)
    assert pose.shape == (3,) and np.all(np.isfinite(pose)), f"pose {pose}"
    check_psd("pose_cov", est.pose_cov)
    assert np.all(np.isfinite(est.landmark_means)), "landmark_means not finite"
    check_psd("landmark_covs", est.landmark_covs)
    if hasattr(est, "covariance"):
        check_psd("covariance", est.covariance)
    if hasattr(est, "Pv") and hasattr(est, "lP"):          # UnFS: every particle
        check_psd("particle pose covs", est.Pv)
        for i, n in enumerate(np.asarray(est.nlm).tolist()):
            check_psd(f"particle {i} landmark covs", est.lP[i, :n])
            assert np.all(np.isfinite(est.lm[i, :n])), f"particle {i} landmark means not finite"
    for key, value in est.stats.as_dict().items():
        assert isinstance(value, int) and value >= 0, f"stats.{key} = {value!r}"


def run_sequence(name, cfg, ops):
    est = lmkf.make_estimator(name, **cfg)
    check_invariants(est)
    for kind, a in ops:
        if kind == "predict":
            est.predict(Control(a["v"], a["G"], a["h"]), a["dt"])
        else:
            ids = np.asarray(a["ids"], dtype=np.int64)
            est.update(Detections(np.asarray(a["r"], dtype=float), np.asarray(a["b"], dtype=float),
                                  ids, a["h"]))
        check_invariants(est)
    return est


def _param(name):
    if name in XFAIL:
        return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=XFAIL[name]))
    return name


@pytest.fixture
def same_examples_in_any_session(monkeypatch):
    """Hypothesis mixes the literal constants of every loaded local module into its draws, so
    with ``derandomize`` alone the examples still depend on which test files ran before (seen
    here: lmkf failed in the whole-suite run, passed alone). Draw from its global constants
    only, so that CI sees the same examples in any session."""
    try:
        from hypothesis.internal.conjecture import providers
        empty = providers.Constants()
        cache = providers.CONSTANTS_CACHE.cache
    except (ImportError, AttributeError):          # another hypothesis: nothing to pin
        yield
        return
    monkeypatch.setattr(providers, "_get_local_constants", lambda: empty)
    cache.clear()
    yield
    cache.clear()


@pytest.mark.parametrize("name", [_param(n) for n in lmkf.ESTIMATORS])
def test_valid_input_keeps_every_estimator_valid(name, same_examples_in_any_session):
    where = dict(derandomize=True, database=None) if SEED is None else {}
    @settings(max_examples=EXAMPLES, deadline=None, phases=PHASES, **where,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(cfg=configs(name), ops=operations)
    def prop(cfg, ops):
        run_sequence(name, cfg, ops)

    if SEED is not None:
        prop = seed(int(SEED))(prop)
    prop()


@pytest.mark.parametrize("name", [_param(n) for n in lmkf.ESTIMATORS])
def test_revisiting_far_landmarks_keeps_every_estimator_valid(name, same_examples_in_any_session):
    """The same invariants on :func:`revisit_sequence` worlds (a seed per example)."""
    where = dict(derandomize=True, database=None) if SEED is None else {}
    @settings(max_examples=max(EXAMPLES // 4, 1), deadline=None, phases=PHASES, **where,
              suppress_health_check=[HealthCheck.too_slow])
    @given(world=st.integers(0, 2 ** 16), unknown=st.booleans())
    def prop(world, unknown):
        run_sequence(name, *revisit_sequence(world, unknown))

    if SEED is not None:
        prop = seed(int(SEED))(prop)
    prop()


# -- regression cases (found by this harness; each failed before the fix it names) ------------
REGRESSIONS = {
    # sigma_r = 1e-6 with sigma_phi = 10 rad at 1e4 m: a conditioning of 1e22 in S R S^T; the
    # rank-2 update left a robot/landmark block non-PSD (-1.8e-5): LMKF._fix_blocks
    "lmkf": (dict(sigma_v_mps=4e-5, sigma_G_rad=10.0, sigma_theta_rad=0.0085, sigma_r_m=1e-6,
                  sigma_phi_rad=10.0, wheelbase_m=0.77, known_association=True),
             [("update", dict(r=[35.8], b=[0.724], ids=[2], h=0.0)),
              ("update", dict(r=[1e-12, 9.27e3], b=[PI, 0.0], ids=[4, 1], h=-1.27)),
              ("update", dict(r=[811, 99.3, 8.2e3, 25.1, 6.86e3], b=[0, 2.59, 1.48, 0.0, -PI],
                              ids=[4, 2, 0, 0, 3], h=-2.82)),
              ("update", dict(r=[1e-12, 1e4], b=[1.19e-7, -2.14], ids=[1, 3], h=0.813)),
              ("predict", dict(v=-50.0, G=-1.5, h=-PI, dt=100.0)),
              ("update", dict(r=[8.17e3, 1e-12], b=[0.0, PI], ids=[0, 4], h=0.0))]),
    # all sigmas tiny against 1e4 m ranges: R^v of a new landmark indefinite by round-off
    # (-3.7e-9 of the whole covariance): lmkf_corr._psd2
    "lmkf_corr": (dict(sigma_v_mps=0.0131, sigma_G_rad=0.0131, sigma_theta_rad=1e-6, sigma_r_m=1e-6,
                       sigma_phi_rad=1e-6, wheelbase_m=4.47, known_association=True,
                       initial_position_std_m=1.0),
                  [("update", dict(r=[2.22e-16, 1.16e3, 1e4, 1e4, 1e-12], b=[-PI, -0.972, -2.72, -PI, PI],
                                   ids=[2, 0, -1, 3, -1], h=PI)),
                   ("update", dict(r=[1e-12, 3.12], b=[-PI, 0.0], ids=[0, -1], h=PI)),
                   ("update", dict(r=[1.0, 3.44e3, 546, 1e-12], b=[-PI, 1.32, -0.538, 0.0],
                                   ids=[4, 2, 1, 0], h=0.0)),
                   ("update", dict(r=[58.3, 0.333], b=[0.0, 0.0], ids=[0, 4], h=-0.113)),
                   ("update", dict(r=[2.22e-16, 1.16e3, 1e4, 1e4, 1e-12], b=[-PI, -0.972, -2.72, -PI, PI],
                                   ids=[2, 0, -1, 3, -1], h=PI)),
                   ("update", dict(r=[34.2], b=[-PI], ids=[3], h=PI))]),
    # sigma_phi = 10 rad: a landmark covariance non-PSD (-1.8e-8) after the unscented update:
    # UnscentedFastSLAM._keep_psd
    "unfs": (dict(sigma_v_mps=1.0, sigma_G_rad=1e-6, sigma_theta_rad=0.00707004389755844,
                  sigma_r_m=5.857966034986758e-05, sigma_phi_rad=10.0, wheelbase_m=0.6753843581961486,
                  known_association=True, n_particles=4, seed=445),
             [("update", dict(r=[3.091881607185827e-35, 1e-12], b=[-PI, 0.0], ids=[1, 4], h=0.3938154468947981)),
              ("update", dict(r=[1569.5583826169338, 0.0, 1e-12, 0.0, 9999.999999999998],
                              b=[-3.2074480548432614e-177, -3.7585464949338485e-14, -1.401298464324817e-45, PI, PI],
                              ids=[0, 4, -1, 3, 2], h=-PI))]),
}


@pytest.mark.parametrize("name", sorted(REGRESSIONS))
def test_regression_cases_stay_valid_and_count_their_repairs(name):
    cfg, ops = REGRESSIONS[name]
    est = run_sequence(name, cfg, ops)
    assert est.stats.covariance_repairs > 0


#: sigma_G = 10 rad over a 5 km step (robot variance 2.5e9 m^2 across the track) pinned down by
#: six landmarks mapped with sigma_r = 1 m, sigma_phi = 1e-6 rad: P - V V^T cancels from 2.5e9
#: to ~1 and leaves eps * 2.5e9 of round-off, the full covariance at -2e-8 of its scale
#: (hypothesis, 1000 examples, seed 3: -9.9e-7 with 40-detection epochs; this is the same case
#: cut by hand). Now the epoch's variance drop (> CANCELLATION_RATIO) triggers the Cholesky
#: check and the repair: LMKF._check_health
CANCELLATION = (dict(sigma_v_mps=1e-6, sigma_G_rad=10.0, sigma_theta_rad=1e-6, sigma_r_m=1.0,
                     sigma_phi_rad=1e-6, wheelbase_m=1.0, known_association=True),
                [("update", dict(r=[10.0 + 7 * i for i in range(6)], b=[-2.0 + 0.9 * i for i in range(6)],
                                 ids=list(range(6)), h=PI)),
                 ("predict", dict(v=50.0, G=1.5, h=PI, dt=100.0)),
                 ("update", dict(r=[38.2, 16.2, 2.46, 0.99, 48.8, 54.8], b=[1.62, -0.016, 0.18, 1.80, -0.54, 1.47],
                                 ids=list(range(6)), h=PI))])


def test_cancellation_of_a_huge_prior_variance_is_checked_and_repaired(monkeypatch):
    import lmkf_gym.lmkf.lmkf_filter
    cfg, ops = CANCELLATION
    est = run_sequence("lmkf", cfg, ops)
    assert est.stats.covariance_repairs == 1
    P = est.covariance
    assert np.linalg.eigvalsh(P).min() >= -1e-11 * np.abs(P).max()
    # without the check: not PSD, and the repair moved it by round-off only
    monkeypatch.setattr(lmkf.lmkf_filter, "CANCELLATION_RATIO", math.inf)
    with pytest.raises(AssertionError, match="covariance not PSD"):
        run_sequence("lmkf", cfg, ops)
    raw = lmkf.make_estimator("lmkf", **cfg)
    for kind, a in ops:
        if kind == "predict":
            raw.predict(Control(a["v"], a["G"], a["h"]), a["dt"])
        else:
            raw.update(Detections(np.asarray(a["r"]), np.asarray(a["b"]), np.asarray(a["ids"]), a["h"]))
    assert raw.stats.covariance_repairs == 0
    np.testing.assert_allclose(est.covariance, raw.covariance, rtol=0, atol=1e-6 * np.abs(P).max())
    np.testing.assert_array_equal(est.landmark_means, raw.landmark_means)


_STEP0 = ("predict", dict(v=0.0, G=0.0, h=PI, dt=1e-9))
#: the harness's shrunk cases of that kind (1000 examples, hypothesis seed 3 for lmkf, 300 and
#: seed 0 for ekf_compass; epochs of 40 detections from seeded_epoch): estimator, config, calls,
#: and the safeguards (module, attribute, its value before the fix) without which they fail
SHRUNK_CANCELLATIONS = {
    # full covariance at -9.9e-7
    "lmkf": (dict(sigma_v_mps=1e-6, sigma_G_rad=10.0, sigma_theta_rad=1e-6, sigma_r_m=1.0, sigma_phi_rad=1e-6,
                  wheelbase_m=1.0, known_association=True, initial_position_std_m=0.0),
             [_STEP0, _STEP0, seeded_epoch(1, 40, PI), ("predict", dict(v=50.0, G=1.5, h=PI, dt=100.0)),
              seeded_epoch(0, 40, PI)],
             [("lmkf_gym.lmkf.lmkf_filter", "CANCELLATION_RATIO", math.inf)]),
    # sigma_v = 10 m/s standing still for 100 s (position variance 1e6), then sigma_r = 1e-6
    # detections: the largest variance fell by 4.1e4, under the old 1e6 threshold of the
    # spectrum check; full covariance at -4.2e-9 (lmkf.gaussian_map.CANCELLATION_RATIO; its
    # S_ii / R_ii of 3e17 trips GAIN_RATIO too)
    "ekf_compass": (dict(sigma_v_mps=10.0, sigma_G_rad=1e-6, sigma_theta_rad=1.0, sigma_r_m=1e-6, sigma_phi_rad=0.1,
                         wheelbase_m=1.0, known_association=True),
                    [_STEP0, _STEP0, ("predict", dict(v=0.0, G=1.5, h=PI, dt=100.0)), seeded_epoch(9, 40, PI),
                     _STEP0, ("predict", dict(v=0.0, G=0.0, h=PI, dt=100.0)), seeded_epoch(0, 40, PI)],
                    [("lmkf_gym.lmkf.gaussian_map", "CANCELLATION_RATIO", 1e6),
                     ("lmkf_gym.lmkf.gaussian_map", "GAIN_RATIO", math.inf)]),
    # issue 22: a pose variance of 1.6e4 m^2 collapsed to 2e-9 m^2 by sigma_phi = 1e-6 rad
    # bearings of landmarks ~160 m away, under a landmark block (sigma_r = 7 m) that stays the
    # largest variance: the epoch's variance ratio (658) is under CANCELLATION_RATIO, the full
    # covariance was left at -1.1e-9 of its scale; a detection's S_ii / R_ii of ~1e16 now
    # triggers the check (lmkf.gaussian_map.GAIN_RATIO)
    "ekf": (*revisit_sequence(126), [("lmkf_gym.lmkf.gaussian_map", "GAIN_RATIO", math.inf)]),
}


@pytest.mark.parametrize("name", sorted(SHRUNK_CANCELLATIONS))
def test_shrunk_cancellation_cases_stay_valid_and_failed_without_their_safeguard(name, monkeypatch):
    import importlib
    cfg, ops, safeguards = SHRUNK_CANCELLATIONS[name]
    est = run_sequence(name, cfg, ops)
    assert est.stats.covariance_repairs > 0
    for module, attr, before in safeguards:
        monkeypatch.setattr(importlib.import_module(module), attr, before)
    with pytest.raises(AssertionError, match="covariance not PSD"):
        run_sequence(name, cfg, ops)


def test_the_cancellation_check_stays_off_on_sane_noise(monkeypatch):
    """The same sequence at the paper's Table 1 noise and a 0.5 m step never runs the O(n^3)
    check (the fast path; nor does the bench's closed-loop replay at 0.1-10x that noise)."""
    import lmkf_gym.lmkf.lmkf_filter

    def no_check(self):
        raise AssertionError("Cholesky check on sane input")
    monkeypatch.setattr(lmkf.lmkf_filter.LMKF, "_passes_cholesky", no_check)
    _, ops = CANCELLATION
    est = run_sequence("lmkf", {}, [("predict", dict(v=5.0, G=0.1, h=PI, dt=0.1)) if k == "predict" else (k, a)
                                    for k, a in ops])
    assert est.stats.covariance_repairs == 0


def test_a_landmark_estimate_at_the_sensor_warns_nowhere():
    """A range of 1e-17 m from (1, 0) maps a landmark at exactly the sensor (1 + 1e-17 == 1):
    its range-bearing Jacobian is undefined. lmkf.vehicle.observe_jacobians used to divide 0/0
    there (RuntimeWarning 'invalid value in divide', seen under UnFS association); now its rows
    are NaN without a division by zero, and nearest-neighbour association gives it no match."""
    import warnings

    from lmkf_gym.lmkf.vehicle import observe_jacobians
    ops = [("update", dict(r=[1e-300], b=[0.0], ids=[-1], h=0.0)),
           ("predict", dict(v=1.0, G=0.0, h=0.0, dt=1.0)),
           ("update", dict(r=[1e-17], b=[0.0], ids=[-1], h=0.0)),
           ("update", dict(r=[1.0], b=[0.0], ids=[-1], h=0.0))]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ("unfs", "ekf", "ekf_compass", "isam2"):
            if name in lmkf.ESTIMATORS:
                run_sequence(name, dict(known_association=False), ops)
        z, Hv, Hf = observe_jacobians(np.array([1.0, 2.0, 0.3]), np.array([[1.0, 2.0], [4.0, 6.0]]))
    assert np.isnan(Hv[0]).all() and np.isnan(Hf[0]).all()
    np.testing.assert_allclose(z[0], [0.0, -0.3], rtol=0, atol=1e-15)
    # the other landmark as before: d = (3, 4), r = 5
    np.testing.assert_array_equal(Hf[1], [[3 / 5, 4 / 5], [-4 / 25, 3 / 25]])
    assert np.isfinite(Hv[1]).all()


#: isam2's cases (each raised or returned NaN/non-PSD before the guard of lmkf.isam2; the
#: counter it increments now). ``tiny``: every sigma 1e-6.
_TINY = dict(sigma_v_mps=1e-6, sigma_G_rad=1e-6, sigma_theta_rad=1e-6, sigma_r_m=1e-6, sigma_phi_rad=1e-6,
             wheelbase_m=1.0, known_association=False)
ISAM2_REGRESSIONS = {
    # a range of 1e-12 m: GTSAM's bearing within 1e-5 m has a zero Jacobian ->
    # IndeterminantLinearSystemException near l0; now dropped (range < MIN_RANGE_M)
    "near_range_raises": (_TINY, [("update", dict(r=[1e-12], b=[PI], ids=[0], h=PI))],
                          "near_detections_dropped"),
    # the same beside a usable detection: landmark means NaN, no exception
    "near_range_nan_map": (_TINY, [("update", dict(r=[0.0, 0.0, 0.0, 1.0, 1e-12], b=[PI] * 5,
                                                   ids=[0, 0, 0, 0, 1], h=PI))],
                           "near_detections_dropped"),
    # at bearing 0: pose marginal NaN
    "near_range_nan_pose": (_TINY, [("update", dict(r=[1.129e-148], b=[0.0], ids=[0], h=PI))],
                            "near_detections_dropped"),
    # sigma_G = 10 rad over v dt = 5 km: odometry covariance conditioned ~1e17 against its 1e-4 m
    # floor -> IndeterminantLinearSystemException near x1; now retried with it floored
    "odometry_conditioning": (dict(_TINY, sigma_G_rad=10.0),
                              [("predict", dict(v=0.0, G=0.0, h=PI, dt=1e-9)),
                               ("predict", dict(v=50.0, G=0.0, h=PI, dt=100.0)),
                               ("update", dict(r=[], b=[], ids=[], h=PI))],
                              "factors_floored"),
    # sigma_theta = 1e-6 against P_thth ~ 1e7: the compass update of the causal pose marginal
    # cancelled to a relative eigenvalue of -1; now clipped
    "compass_cancellation": (dict(_TINY, sigma_G_rad=3.16, wheelbase_m=4.5),
                             [("predict", dict(v=50.0, G=0.0, h=PI, dt=100.0)),
                              ("predict", dict(v=0.0, G=0.0, h=PI, dt=1e-9))],
                             "covariance_repairs"),
}


@pytest.mark.skipif("isam2" not in lmkf.ESTIMATORS, reason="needs the gtsam extra")
@pytest.mark.parametrize("case", sorted(ISAM2_REGRESSIONS))
def test_isam2_regression_cases_stay_valid_and_count_their_repairs(case):
    cfg, ops, counter = ISAM2_REGRESSIONS[case]
    est = run_sequence("isam2", cfg, ops)
    assert getattr(est.stats, counter) > 0


@pytest.mark.skipif("isam2" not in lmkf.ESTIMATORS, reason="needs the gtsam extra")
def test_isam2_guard_skips_an_epoch_that_fails_even_when_rebuilt(monkeypatch):
    """Without the near-range drop the degenerate factor reaches iSAM2: the guarded update
    rebuilds, fails again and leaves the epoch's landmark factors out (counted), no exception."""
    import lmkf_gym.lmkf.isam2
    monkeypatch.setattr(lmkf.isam2, "MIN_RANGE_M", 0.0)
    est = run_sequence("isam2", _TINY, [("update", dict(r=[1e-6, 3.0], b=[PI, 0.0], ids=[0, 1], h=PI)),
                                        ("predict", dict(v=1.0, G=0.0, h=0.0, dt=0.1)),
                                        ("update", dict(r=[2.9], b=[0.0], ids=[1], h=0.0))])
    assert est.stats.solver_retries == 1 and est.stats.epoch_factors_skipped == 2
    assert est.stats.landmarks_added == 1 and est.stats.detections_used == 1
    np.testing.assert_allclose(est.landmark_means, [[2.9 + 0.1, 0.0]], atol=1e-3)


@pytest.mark.parametrize("name", ["lmkf", "lmkf_corr", "lmkf_nosteer", "unfs"])
def test_absurd_motion_is_refused_and_leaves_the_estimate_usable(name):
    """v dt ~ 1e154 (issue 12): a ValueError naming the step, not inf/NaN carried on (UnFS used
    to stay NaN for good)."""
    est = lmkf.make_estimator(name)
    est.update(Detections(np.array([10.0]), np.array([0.3]), np.array([0]), 0.0))
    est.predict(Control(1.0, 0.0, 0.0), 0.1)
    before = est.pose.copy(), est.pose_cov.copy()
    with pytest.raises(ValueError, match=r"speed_mps \* dt .* MAX_STEP_M"):
        est.predict(Control(1e152, 0.0, 0.0), 100.0)
    np.testing.assert_array_equal(est.pose, before[0])
    np.testing.assert_array_equal(est.pose_cov, before[1])
    est.predict(Control(1.0, 0.0, 0.0), 0.1)
    est.update(Detections(np.array([9.9]), np.array([0.31]), np.array([0]), 0.0))
    check_invariants(est)
