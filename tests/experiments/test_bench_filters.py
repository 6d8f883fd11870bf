"""experiments/bench/filters.py: the measuring functions run and report sane numbers (a smoke
test with tiny sizes; the benchmark itself is not a timed test)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from experiments.bench import filters as B

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lmkf"))
from lmkf_scenes import square_log  # noqa: E402


def test_scaling_measures_every_size_and_fits_an_exponent():
    pred, upd, ep, eu = B.scaling("lmkf", (20, 40), quick=True)
    assert set(pred) == set(upd) == {20, 40}
    assert all(0 < t < 0.1 for t in (*pred.values(), *upd.values()))
    assert math.isfinite(ep) and math.isfinite(eu)


def test_estimator_with_map_has_the_requested_landmarks():
    for name in ("lmkf", "ekf", "unfs"):
        assert B._estimator_with_map(name, 30).n_landmarks == 30


def test_dense_kf_update_is_timed():
    assert 0 < B.dense_kf_update_time(10) < 1.0


def test_replays_report_wall_cpu_and_accuracy():
    wall, cpu, rmse = B.replays(["lmkf", "ekf"], square_log(300), rounds=1)
    assert set(wall) == set(cpu) == set(rmse) == {"lmkf", "ekf"}
    assert all(t > 0 for t in wall.values()) and all(np.isfinite(list(rmse.values())))


def test_profile_names_where_the_ekf_replay_spends_its_time():
    rows = B.profile("ekf", square_log(300), top=20)
    names = [r[0] for r in rows]
    assert "ekf.predict" in names and "gaussian_map.update" in names
    cum = dict((r[0], r[1]) for r in rows)
    assert 0 < cum["ekf.predict"] < 1 and 0 < cum["gaussian_map.update"] < 1
    assert all(0 <= own <= c <= 1 and calls > 0 for _, c, own, calls in rows)
