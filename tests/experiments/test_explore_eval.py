"""`lmkf-gym evaluate --task explore`: the exploration agents on held-out worlds, the metrics in
the JSON and the episode rows, the same rows for the same seeds, clear errors."""

import csv
import json

from lmkf_gym.experiments import cli
from lmkf_gym.experiments.navigation.explore_eval import METRICS


def main(argv):
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def test_evaluate_explore_prints_the_metrics_and_writes_paired_rows(tmp_path, capsys):
    out = tmp_path / "eps.csv"
    argv = ["evaluate", "--task", "explore", "--policy", "frontier", "--estimator", "ekf", "--episodes", "2",
            "--time-limit", "8", "--json", "--episodes-csv", str(out)]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["episodes"] == 2
    for key in METRICS:
        assert f"mean_{key}" in s and f"mean_{key}" in s["ci95"]
    assert 0 < s["mean_trees_mapped"] <= s["mean_trees_total"]
    rows = list(csv.DictReader(open(out)))
    assert [int(r["episode"]) for r in rows] == [0, 1] and all(int(r["steps"]) == 80 for r in rows)
    first = out.read_text()
    assert main(argv) == 0
    capsys.readouterr()
    assert out.read_text() == first
    other = tmp_path / "random.csv"
    assert main(["evaluate", "--task", "explore", "--policy", "random", "--estimator", "ekf", "--episodes", "2",
                 "--time-limit", "8", "--json", "--episodes-csv", str(other)]) == 0
    capsys.readouterr()
    assert [r["world_seed"] for r in csv.DictReader(open(other))] == [r["world_seed"] for r in rows]


def test_evaluate_explore_refuses_a_navigation_policy_with_the_choices(capsys):
    assert main(["evaluate", "--task", "explore", "--policy", "follower", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "random" in err and "frontier" in err and "info_greedy" in err
