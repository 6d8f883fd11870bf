"""The verdict rules of the report (experiments/analysis/claims.py) on small synthetic row sets
whose answers are known by hand: ratio claims, the lowest-spread claim, the flatness rule, the
closed-loop rule, and the reference (the paper's LMKF) every claim is graded against."""

import pytest

from lmkf_gym.experiments.analysis import claims
from lmkf_gym.experiments.analysis.dataset import Dataset

BASE = [1.0, 1.1, 0.9, 1.05, 0.95]  # LMKF's RMSE over five seeds


def _row(scenario, v, sigma, est, seed, rmse, sigma_v=0.1):
    return dict(log_source="mujoco", scenario=scenario, speed_mps=float(v), wheelbase_m=1.0,
                sigma_v_mps=sigma_v, sigma_G_deg=float(sigma), sigma_theta_deg=float(sigma), sigma_r_m=0.1,
                sigma_phi_deg=1.0, compass_bias_deg=0.0, hard_iron_x=0.0, hard_iron_y=0.0, p_miss=0.0,
                clutter_per_epoch=0.0, estimator=est, seed=seed, status="ok", rmse_position_m=rmse,
                config_hash=f"{scenario}-{v}-{sigma}-{sigma_v}")


def dataset(cells):
    """``cells``: {(scenario, v, sigma[, sigma_v]): {estimator: [rmse per seed]}}."""
    rows = []
    for key, per_est in cells.items():
        scenario, v, sigma, *sv = key
        for est, values in per_est.items():
            rows += [_row(scenario, v, sigma, est, i, x, *sv) for i, x in enumerate(values)]
    return Dataset(rows, 0)


def times(k, values=BASE):
    return [k * x for x in values]


# -- ratio claims ---------------------------------------------------------------------------
def _ratio_ds(factors, ref="lmkf_nosteer"):
    """One open-loop cell per factor: the baseline is ``factor`` x LMKF seed by seed (a ratio of
    exactly ``factor`` with a zero-width bootstrap interval), or, for factor None, LMKF's values
    in reverse order (ratio 1, interval around 1: not distinguishable)."""
    cells = {}
    for i, f in enumerate(factors):
        v, s = claims.SPEEDS_MPS[i // 5], claims.SIGMAS_DEG[i % 5]
        cells[("open_loop", v, s)] = {ref: BASE, "ekf": BASE[::-1] if f is None else times(f)}
    return dataset(cells)


@pytest.mark.parametrize("factors, lo, hi, verdict, median, n_sig", [
    ([10, 10, 10], 6, 15, "confirmed", 10.0, 3),                 # median inside, all significant
    ([10, 10, 10], 3, 4, "partly", 10.0, 3),                     # all significant, median outside
    ([5, 8, 12, 20, None], 6, 15, "partly", 8.0, 4),              # 4/5 significant (80 %): partly
    ([5, 8, 12, None, None], 6, 15, "not confirmed", 5.0, 3),     # 3/5 significant
    ([0.5, 0.5, 0.5], 6, 15, "not confirmed", 0.5, 0),           # LMKF worse everywhere
])
def test_ratio_claim_verdicts(factors, lo, hi, verdict, median, n_sig):
    c = claims.ratio_claim(_ratio_ds(factors), "open_loop", "ekf", lo, hi)
    assert c["verdict"] == verdict
    assert c["median"] == pytest.approx(median)
    assert c["n_sig"] == n_sig and c["n_cells"] == len(factors)
    assert claims.ratio_verdict([c["median"]] * 3, [True] * 3, lo, hi) in ("confirmed", "partly")


def test_ratio_claims_are_graded_against_the_papers_lmkf_not_ours():
    ds = dataset({("open_loop", 1.0, 1.0): {"lmkf_nosteer": BASE, "lmkf": times(0.1), "ekf": times(10)}})
    paper = claims.ratio_claim(ds, "open_loop", "ekf", 6, 15)
    ours = claims.ratio_claim(ds, "open_loop", "ekf", 6, 15, ref="lmkf")
    assert paper["median"] == pytest.approx(10.0) and paper["verdict"] == "confirmed"
    assert ours["median"] == pytest.approx(100.0) and ours["verdict"] == "partly"


def test_closed_loop_rule_needs_a_smaller_ratio_than_open_loop_for_every_baseline():
    cells = {}
    for est, closed, open_ in (("ekf", 4, 10), ("ickf", 4, 10), ("unfs", 12, 10)):
        for scenario, f in (("closed_loop", closed), ("open_loop", open_)):
            cells.setdefault((scenario, 1.0, 1.0), {"lmkf_nosteer": BASE})[est] = times(f)
    c = claims.closed_loop_claim(dataset(cells))
    assert c["verdict"] == "partly"  # UnFS's closed-loop ratio 12 is not below its open-loop 10
    assert "EKF 4.00x closed vs 10.00x open" in c["text"]
    assert claims.closed_loop_verdict([True, True, True], 3) == "confirmed"
    assert claims.closed_loop_verdict([False, False], 3) == "not confirmed"
    assert claims.closed_loop_verdict([], 3) is None


# -- lowest spread --------------------------------------------------------------------------
def _spread_ds(lmkf_wins):
    """Cells where LMKF's values spread 0.1 x the baselines' (a win) or 10 x (a loss)."""
    cells = {}
    for i, win in enumerate(lmkf_wins):
        k = 0.1 if win else 10.0
        spread = [1 + k * (x - 1) for x in BASE]  # same mean, std scaled by k
        cells[("closed_loop", 1.0, claims.SIGMAS_DEG[i])] = {"lmkf_nosteer": spread, "ekf": BASE, "unfs": BASE,
                                                             "ickf": BASE}
    return dataset(cells)


@pytest.mark.parametrize("wins, verdict", [
    ([True, True, True], "confirmed"),
    ([True, True, False], "partly"),
    ([True, False, False, False], "not confirmed"),
    ([True, False], "partly"),   # half of the cells
])
def test_spread_claim_verdicts(wins, verdict):
    c = claims.spread_claim(_spread_ds(wins))
    assert (c["wins"], c["total"], c["verdict"]) == (sum(wins), len(wins), verdict)


def test_spread_claim_skips_cells_where_a_method_has_fewer_than_two_runs():
    ds = _spread_ds([True, True])
    ds.rows = [r for r in ds.rows if not (r["estimator"] == "unfs" and r["sigma_theta_deg"] == 1.0 and r["seed"])]
    assert claims.spread_claim(ds)["total"] == 1


# -- flatness -------------------------------------------------------------------------------
def _flat_ds(lmkf_means, base_means):
    """One curve over sigma = 1, 2, 3 (closed loop, 2 m/s): one run per point with the given RMSE."""
    cells = {}
    for s, m, b in zip((1.0, 2.0, 3.0), lmkf_means, base_means):
        cells[("closed_loop", 2.0, s)] = {"lmkf_nosteer": [m], "ekf": [b], "unfs": [b], "ickf": [b]}
    curve = [("curve", [claims.conditions(scenario="closed_loop", speed_mps=2.0, sigma_v_mps=0.1, **claims.sigma_conditions(s))
                        for s in (1.0, 2.0, 3.0)])]
    return dataset(cells), curve


@pytest.mark.parametrize("lmkf, base, ratio, verdict", [
    ([1.0, 1.2, 1.4], [1.0, 2.0, 3.0], 1.4, "confirmed"),        # flat (<= 1.5) and flatter than the baselines
    ([1.0, 1.2, 1.4], [1.0, 1.1, 1.2], 1.4, "partly"),           # flat, but the baselines are flatter
    ([1.0, 2.0, 2.5], [1.0, 3.0, 5.0], 2.5, "partly"),           # flatter than the baselines, not flat
    ([1.0, 2.0, 3.0], [1.0, 1.1, 1.2], 3.0, "not confirmed"),    # neither
    ([1.0, 1.2, 1.5], [1.0, 1.0, 1.6], 1.5, "confirmed"),        # the bound itself is flat
])
def test_flat_claim_verdicts(lmkf, base, ratio, verdict):
    ds, curve = _flat_ds(lmkf, base)
    c = claims.flat_claim(ds, curve)
    assert c["lmkf_max"] == pytest.approx(ratio) and c["verdict"] == verdict


def test_flatness_needs_every_point_of_a_curve():
    ds, curve = _flat_ds([1.0, 1.2, 1.4], [1.0, 2.0, 3.0])
    ds.rows = [r for r in ds.rows if not (r["estimator"] == "lmkf_nosteer" and r["sigma_theta_deg"] == 3.0)]
    assert claims.flat_claim(ds, curve) is None


@pytest.mark.parametrize("ratios, flatter, verdict", [
    ([1.1, 1.2], [True, True], "confirmed"),
    ([1.1, 1.6], [True, True], "partly"),                       # flatter in 100 % of the curves
    ([1.6, 1.7, 1.8, 1.9, 2.0], [True, True, True, True, False], "partly"),   # 80 %
    ([1.6, 1.7, 1.8, 1.9, 2.0], [True, True, True, False, False], "not confirmed"),
])
def test_flat_verdict_rule(ratios, flatter, verdict):
    assert claims.flat_verdict(ratios, flatter) == verdict
