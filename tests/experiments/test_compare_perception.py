"""`lmkf-gym compare` with the perception flags."""

import json

import pytest

from lmkf_gym.experiments.cli import main


def test_compare_in_lidar_mode_on_a_scenario_json(tmp_path, capsys):
    from lmkf_gym.models.scenario_construction import random_scenario
    path = tmp_path / "w.json"
    random_scenario(1, clutter_per_100m=5).save(path)
    assert main(["compare", "--scenario", str(path), "--landmarks", "lidar", "--estimators", "lmkf",
                 "--runs", "1", "--route-length", "40", "--no-figures", "--no-progress", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["landmarks"] == "lidar" and out["config"]["known_association"] is False
    assert out["results"][0]["rmse_position_m"] < 2.0


def test_compare_oracle_with_unknown_ids_clutter_and_misses(capsys):
    assert main(["compare", "--estimators", "lmkf", "--runs", "1", "--route-length", "40", "--no-figures",
                 "--no-progress", "--json", "--unknown-association", "--clutter", "1", "--p-miss", "0.2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["noise"]["clutter_per_epoch"] == 1.0 and out["config"]["noise"]["p_miss"] == 0.2
    assert out["config"]["known_association"] is False


@pytest.mark.parametrize("argv,match", [
    (["--scenario", "nowhere"], "unknown scenario"),
    (["--p-miss", "1.5"], "argument --p-miss: must be in [0, 1)"),
    (["--landmarks", "lidar", "--clutter", "1"], "act on the oracle"),
    (["--landmarks", "camera"], "invalid choice"),
])
def test_compare_perception_flags_reject_bad_input(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--runs", "1", "--no-figures", "--no-progress", *argv])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err
