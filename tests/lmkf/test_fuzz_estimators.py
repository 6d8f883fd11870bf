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
--hypothesis-show-statistics`` (docs/reliability.md).

Estimators that still fail are marked ``xfail(strict=True)`` with their owner: the mark fails
as soon as the estimator passes, so it has to be removed then.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import lmkf
from lmkf.estimator import Control, Detections

TOL = 1e-9
EXAMPLES = int(os.environ.get("LMKF_FUZZ_EXAMPLES", "40"))
#: shrinking a failure to a minimal case is slow: only when asked (LMKF_FUZZ_SHRINK=1)
PHASES = (Phase.explicit, Phase.generate) + ((Phase.shrink,) if os.environ.get("LMKF_FUZZ_SHRINK") else ())
PI = math.pi

#: estimators that still fail the properties at the CI profile: name -> owner and what fails
XFAIL: dict[str, str] = {
    "lmkf_corr": "owner lmkfunfs: a landmark covariance goes non-PSD (relative eigenvalue -2.8e-6)",
    "unfs": "owner lmkfunfs: a landmark covariance goes non-PSD (relative eigenvalue -1.8e-8)",
    "isam2": "owner evalsm: raises RuntimeError (gtsam) on valid input",
}


# -- strategies ------------------------------------------------------------------------------
def _log_uniform(lo_exp, hi_exp):
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0 ** e)


sigmas = st.one_of(st.sampled_from([1e-6, 10.0]), _log_uniform(-6, 1))
headings = st.one_of(st.sampled_from([PI, -PI, 0.0]), st.floats(-PI, PI))
bearings = st.one_of(st.sampled_from([PI, -PI, 0.0]), st.floats(-PI, PI))
ranges = st.one_of(st.sampled_from([0.0, 1e-12, 1e4]), st.floats(0.0, 100.0), st.floats(0.0, 1e4))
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
               wheelbase_m=draw(st.floats(0.3, 5.0)), known_association=draw(st.booleans()))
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


@st.composite
def large_epochs(draw):
    """40 or 300 detections drawn from a seed (cheap for hypothesis), special values mixed in."""
    m = draw(st.sampled_from([40, 300]))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 16)))
    r = rng.uniform(0.0, 60.0, m)
    r[rng.random(m) < 0.05] = 0.0
    b = rng.uniform(-PI, PI, m)
    b[rng.random(m) < 0.05] = PI
    b[rng.random(m) < 0.05] = -PI
    ids = rng.integers(-1, m // 2, m)
    return ("update", dict(r=r.tolist(), b=b.tolist(), ids=ids.tolist(), h=draw(headings)))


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
    @settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None, phases=PHASES,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(cfg=configs(name), ops=operations)
    def prop(cfg, ops):
        run_sequence(name, cfg, ops)

    prop()
