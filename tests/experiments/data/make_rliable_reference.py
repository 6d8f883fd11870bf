"""Write rliable_reference.json: rliable's own IQM, performance profile and probability of
improvement (with their stratified-bootstrap intervals) on fixed score matrices, the reference
tests/experiments/test_policy_stats.py checks experiments.navigation.stats against.

rliable.library needs pandas < 3 (with arch 7.2); run it in an environment that has it, e.g.

    python -m venv /tmp/rl-ref && echo <shared site-packages> > /tmp/rl-ref/lib/python3.11/site-packages/zz.pth
    /tmp/rl-ref/bin/pip install --no-deps pandas==2.3.3 pytz tzdata
    /tmp/rl-ref/bin/python tests/experiments/data/make_rliable_reference.py
"""

import json
import pathlib
import warnings

import numpy as np
import pandas
import rliable
from rliable import library as rly
from rliable import metrics

REPS = 20_000


def main():
    rng = np.random.default_rng(20261225)
    # success rates of 10 runs x 2 tasks (levels), coarse like a rate over 100 episodes, with ties
    a = np.round(rng.beta(4, 2, size=(10, 2)), 2)
    b = np.round(rng.beta(2, 3, size=(10, 2)), 2)
    c = np.round(rng.beta(3, 3, size=(5, 2)), 2)  # a 5-run estimator (lmkf_corr's count)
    taus = np.linspace(0.0, 1.0, 11)
    rs = np.random.RandomState(0)
    with warnings.catch_warnings():  # arch 7.2: "random_state is deprecated"
        warnings.simplefilter("ignore", FutureWarning)
        iqm_pt, iqm_ci = rly.get_interval_estimates(
            {"a": a, "b": b, "c": c}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=REPS, random_state=rs)
        prof, prof_ci = rly.create_performance_profile({"a": a, "b": b, "c": c}, taus, reps=REPS)
        poi_pt, poi_ci = rly.get_interval_estimates(
            {"a,b": (a, b), "c,b": (c, b)}, metrics.probability_of_improvement, reps=REPS, random_state=rs)
    out = dict(
        written_by=f"rliable {rliable.__version__ if hasattr(rliable, '__version__') else '1.2.0'}, "
                   f"pandas {pandas.__version__}, numpy {np.__version__}; reps {REPS}, percentile intervals 95 %",
        reps=REPS, scores={"a": a.tolist(), "b": b.tolist(), "c": c.tolist()}, taus=taus.tolist(),
        iqm={k: dict(point=float(iqm_pt[k][0]), low=float(iqm_ci[k][0][0]), high=float(iqm_ci[k][1][0]))
             for k in iqm_pt},
        profile={k: dict(point=prof[k].tolist(), low=prof_ci[k][0].tolist(), high=prof_ci[k][1].tolist())
                 for k in prof},
        probability_of_improvement={k: dict(point=float(poi_pt[k]), low=float(poi_ci[k][0][0]),
                                            high=float(poi_ci[k][1][0])) for k in poi_pt},
    )
    path = pathlib.Path(__file__).with_name("rliable_reference.json")
    path.write_text(json.dumps(out, indent=1, allow_nan=False) + "\n")
    print(f"written {path}")


if __name__ == "__main__":
    main()
