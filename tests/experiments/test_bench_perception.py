"""`lmkf-gym bench perception` on short runs: one JSON object with the extractor's statistics."""

import json

from lmkf_gym.experiments.cli import main


def test_bench_perception_json_on_short_runs(capsys):
    assert main(["bench", "perception", "--json", "--max-steps", "300", "--rounds", "2",
                 "--round-steps", "40"]) == 0
    out = json.loads(capsys.readouterr().out)
    closed, cluttered = out["worlds"]
    assert closed["scenario"] == "closed_loop" and cluttered["clutter_objects"] > 0
    assert closed["epochs"] == 16 and closed["visible"] > 30
    assert closed["precision"] == 1.0 and closed["false_per_scan"] == 0.0   # no clutter: no false trunk
    assert 0.5 < closed["recall"] <= 1.0
    assert abs(closed["range_bias_m"]) < 0.02 and closed["range_std_m"] < 0.06
    assert len(closed["bins"]) == 5 and sum(b["visible"] for b in closed["bins"]) == closed["visible"]
    assert out["env"]["lidar_to_oracle"] > 0 and out["filter_noise"]["assumed_range_m"] == 0.03
