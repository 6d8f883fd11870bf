"""lmkf-gym bench env: the JSON keys of the issue (a smoke run, not a timed test)."""

import json

from experiments.cli import main


def test_bench_env_json_has_the_documented_keys(capsys):
    assert main(["bench", "env", "--estimators", "lmkf,ekf", "--steps", "30", "--warmup", "5",
                 "--repeats", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"raw_steps_per_s", "slam_steps_per_s", "lmkf_ratio_to_raw"}
    assert set(res["slam_steps_per_s"]) == {"lmkf", "ekf"}
    assert res["raw_steps_per_s"] > 0 and all(v > 0 for v in res["slam_steps_per_s"].values())
    # the ratio is the median of paired rounds (each with a raw round of its own), so it is a
    # ratio of two measured rates but not necessarily of the two best rates printed beside it
    assert 0 < res["lmkf_ratio_to_raw"] < 10
