"""experiments.navigation.train: a very short PPO training on CarSlamNav runs to the end and evaluates."""

import json

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")


def test_short_ppo_training_runs_to_the_end_and_compares_with_the_follower(tmp_path, capsys):
    from experiments.navigation.train import main

    assert main(["--timesteps", "128", "--n-steps", "64", "--batch-size", "32", "--route-length", "12",
                 "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "ppo" in out and "waypoint_follower" in out
    for name in ("ppo_carslamnav.zip", "vecnormalize.pkl", "learning_curve.csv", "learning_curve.png",
                 "result.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    res = json.loads((tmp_path / "result.json").read_text())
    assert res["timesteps"] >= 128
    assert set(res["evaluation"]) == {"ppo", "waypoint_follower"}
    assert res["evaluation"]["waypoint_follower"]["success_rate"] == 1.0


def test_bad_arguments_exit_2(capsys):
    from experiments.navigation.train import main

    with pytest.raises(SystemExit) as exc:
        main(["--timesteps", "0"])
    assert exc.value.code == 2
