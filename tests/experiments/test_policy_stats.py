"""The policy study's statistics (experiments.navigation.stats) against rliable's own results.

rliable_reference.json was written by rliable 1.2.0 (under pandas 2.3.3, where rliable.library
imports) with tests/experiments/data/make_rliable_reference.py at 20,000 bootstrap resamples;
the intervals here use as many, so the two differ by Monte-Carlo error only (measured: 0.0025 at
most for the IQM and probability-of-improvement endpoints, 0 for the profiles'); a bootstrap that
does not resample gives intervals of width 0 and one that resamples the wrong axis other widths.
"""

import json
import pathlib

import numpy as np
import pytest
from scipy.stats import trim_mean

from lmkf_gym.experiments.navigation.stats import (iqm, iqm_ci, performance_profile, probability_of_improvement,
                                                   score_distribution, stratified_resample)
from lmkf_gym.experiments.navigation.study import seed_iqms

REF = json.loads((pathlib.Path(__file__).with_name("data") / "rliable_reference.json").read_text())
SCORES = {k: np.array(v) for k, v in REF["scores"].items()}
REPS = REF["reps"]
MC = 0.01  # Monte-Carlo tolerance of a 95 % percentile endpoint at 20,000 resamples (measured: 0.0025 at most)


@pytest.mark.parametrize("name", sorted(SCORES))
def test_iqm_and_its_stratified_interval_are_rlables(name):
    ref = REF["iqm"][name]
    est, lo, hi = iqm_ci(SCORES[name], n_boot=REPS, seed=1)
    assert est == pytest.approx(ref["point"], abs=1e-12)
    assert est == pytest.approx(trim_mean(SCORES[name], 0.25, axis=None), abs=1e-12)
    assert lo == pytest.approx(ref["low"], abs=MC) and hi == pytest.approx(ref["high"], abs=MC)
    assert hi - lo > 0.1  # a bootstrap that does not resample has lo == hi == est


def test_performance_profiles_are_rliables():
    taus = np.array(REF["taus"])
    for name, s in SCORES.items():
        ref = REF["profile"][name]
        prof, lo, hi = performance_profile(s, taus, n_boot=REPS, seed=2)
        np.testing.assert_allclose(prof, ref["point"], atol=1e-12)
        np.testing.assert_allclose(score_distribution(s, taus), ref["point"], atol=1e-12)
        np.testing.assert_allclose(lo, ref["low"], atol=0.02)  # profiles step in 1 / (runs x tasks)
        np.testing.assert_allclose(hi, ref["high"], atol=0.02)


@pytest.mark.parametrize("pair", ["a,b", "c,b"])
def test_probability_of_improvement_is_rliables(pair):
    x, y = (SCORES[k] for k in pair.split(","))
    ref = REF["probability_of_improvement"][pair]
    p, lo, hi = probability_of_improvement(x, y, n_boot=REPS, seed=3)
    assert p == pytest.approx(ref["point"], abs=1e-12)
    assert lo == pytest.approx(ref["low"], abs=MC) and hi == pytest.approx(ref["high"], abs=MC)
    assert probability_of_improvement(y, x, n_boot=10)[0] == pytest.approx(1.0 - p, abs=1e-12)
    assert probability_of_improvement(x, x, n_boot=10)[0] == pytest.approx(0.5)


def test_the_stratified_bootstrap_resamples_runs_within_each_task_only():
    s = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])
    boots = stratified_resample(s, 2000, np.random.default_rng(0))
    assert boots.shape == (2000, 3, 2)
    assert set(np.unique(boots[:, :, 0])) == {0.0, 1.0, 2.0} and set(np.unique(boots[:, :, 1])) == {10.0, 11.0, 12.0}
    # independent draws per task: the two columns' run indices differ in most resamples
    assert np.mean(np.any(boots[:, :, 0] != boots[:, :, 1] - 10.0, axis=1)) > 0.5
    # with replacement: some resample repeats a run
    assert np.mean([len(set(b[:, 0])) < 3 for b in boots]) > 0.5


def test_bad_scores_name_the_field():
    with pytest.raises(ValueError, match="scores holds NaN"):
        iqm([[0.5], [float("nan")]])
    with pytest.raises(ValueError, match="non-empty"):
        iqm_ci(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 1)))


def test_the_collision_iqm_is_computed_from_the_collision_rates():
    """Per-run rates where collisions are not 1 - success, nor the success rates: each IQM is of its own metric."""
    succ = {0: 0.9, 1: 0.5, 2: 0.7, 3: 0.8}
    coll = {0: 0.02, 1: 0.30, 2: 0.05, 3: 0.11}
    per_run = {f"lmkf_seed{k}|lmkf|2": dict(success_rate=succ[k], collision_rate=coll[k]) for k in succ}
    out = seed_iqms(per_run, [("lmkf", k) for k in succ], ("lmkf",), (2,))
    assert out["lmkf|success_rate|2"]["iqm"] == pytest.approx(np.mean([0.7, 0.8]))
    assert out["lmkf|collision_rate|2"]["iqm"] == pytest.approx(np.mean([0.05, 0.11]))
    assert out["lmkf|collision_rate|2"]["runs"] == 4
    lo, hi = out["lmkf|collision_rate|2"]["low"], out["lmkf|collision_rate|2"]["high"]
    assert 0.02 <= lo < hi <= 0.30


def test_rliable_library_where_it_imports_agrees():
    """Live check where rliable.library imports (pandas < 3): the same points as rliable."""
    try:
        from rliable import library as rly
        from rliable import metrics
    except TypeError as e:  # arch 7.2 under pandas 3 (NOTES.md "rliable"); the fixture above stands in
        pytest.skip(f"rliable.library does not import here: {e}")
    s = SCORES["a"]
    pt, _ = rly.get_interval_estimates({"a": s}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=100,
                                       random_state=np.random.RandomState(0))
    assert iqm(s) == pytest.approx(float(pt["a"][0]), abs=1e-12)
    assert probability_of_improvement(s, SCORES["b"], n_boot=10)[0] == pytest.approx(
        float(metrics.probability_of_improvement(s, SCORES["b"])), abs=1e-12)
