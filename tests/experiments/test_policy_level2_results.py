"""docs/results/policy_level2/summary.json is what its committed per-episode CSVs give."""

import csv
import json
import pathlib

import pytest

from lmkf_gym.experiments.navigation.stats import paired, summarise
from lmkf_gym.experiments.navigation.study import _typed

ROOT = pathlib.Path(__file__).resolve().parents[2] / "docs" / "results" / "policy_level2"


def _rows(name):
    with open(ROOT / name) as f:
        return [_typed(r) for r in csv.DictReader(f)]


def test_the_level2_summary_is_that_of_its_committed_episodes():
    summary = json.loads((ROOT / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert {"study_d2_lmkf_seed0|lmkf|2", "follower|lmkf|2", "study_d2_ekf_compass_seed0|ekf_compass|2",
            "follower|ekf_compass|2"} <= set(summary)
    for key, s in summary.items():
        name, est, lv = key.split("|")
        rows = _rows(s["csv"])
        assert len(rows) == 100 and [int(r["world_seed"]) for r in rows] == [int(r["world_seed"]) for r in
                                                                            _rows(f"follower__{est}__d{lv}.csv")]
        again = summarise(rows)
        for metric in ("success_rate", "collision_rate", "mean_cross_track_m"):
            assert again[metric] == pytest.approx(s[metric], abs=1e-12), (key, metric)
        if name != "follower":
            p = paired(rows, _rows(f"follower__{est}__d{lv}.csv"))
            assert p["success_rate_diff"] == pytest.approx(s["paired_with_follower"]["success_rate_diff"])
            assert p["success_rate_diff_ci95"] == pytest.approx(s["paired_with_follower"]["success_rate_diff_ci95"])
