"""`lmkf-gym evaluate --landmarks lidar --world-kwargs JSON`: the follower on lidar landmarks in
cluttered procedural worlds, and clear errors for bad options (no PPO, so no rl extra needed)."""

import json

from lmkf_gym.experiments import cli


def main(argv):
    try:
        return cli.main(argv)
    except SystemExit as exc:  # argparse-style errors exit with 2
        return exc.code


def test_evaluate_takes_lidar_landmarks_and_world_kwargs(tmp_path, capsys):
    csv = tmp_path / "eps.csv"
    argv = ["evaluate", "--policy", "follower", "--estimator", "lmkf", "--difficulty", "0", "--episodes", "2",
            "--landmarks", "lidar", "--world-kwargs", '{"clutter_per_100m": 10}', "--json",
            "--episodes-csv", str(csv)]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["episodes"] == 2 and s["success_rate"] == 1.0   # level 0 with the paper's noise: easy
    first = csv.read_text()
    assert main(argv) == 0                                     # same seeds, same episodes
    capsys.readouterr()
    assert csv.read_text() == first
    plain = tmp_path / "plain.csv"
    assert main(["evaluate", "--policy", "follower", "--estimator", "lmkf", "--difficulty", "0", "--episodes", "2",
                 "--json", "--episodes-csv", str(plain)]) == 0
    capsys.readouterr()
    # the same worlds (world seeds), another perception and world: other episodes
    rows = [line.split(",") for line in first.splitlines()[1:]]
    rows_plain = [line.split(",") for line in plain.read_text().splitlines()[1:]]
    assert [r[1] for r in rows] == [r[1] for r in rows_plain] and first != plain.read_text()


def test_evaluate_refuses_bad_world_options_with_a_message(capsys):
    base = ["evaluate", "--policy", "follower", "--episodes", "1"]
    assert main([*base, "--world-kwargs", "not json"]) == 2
    assert "--world-kwargs must be a JSON object" in capsys.readouterr().err
    assert main([*base, "--world-kwargs", "[1, 2]"]) == 2
    assert "--world-kwargs must be a JSON object" in capsys.readouterr().err
    assert main([*base, "--world-kwargs", '{"clutter": 1}']) == 2
    err = capsys.readouterr().err
    assert "unknown world_kwargs ['clutter']" in err and "clutter_per_100m" in err
    assert main([*base, "--world-kwargs", '{"clutter_per_100m": -3}']) == 2
    assert "clutter_per_100m" in capsys.readouterr().err


def test_train_and_evaluate_read_the_same_env_options():
    """One parser for both commands: the same keywords from the same flags."""
    import argparse

    from lmkf_gym.experiments.navigation.env_options import add_env_arguments, env_kwargs_from_args

    p = argparse.ArgumentParser()
    add_env_arguments(p)
    assert env_kwargs_from_args(p.parse_args([])) == {}
    got = env_kwargs_from_args(p.parse_args(["--landmarks", "lidar", "--world-kwargs", '{"clutter_per_100m": 5}']))
    assert got == {"landmark_source": "lidar", "world_kwargs": {"clutter_per_100m": 5}}
    from lmkf_gym.experiments.navigation import train  # importable without the rl extra

    top = argparse.ArgumentParser()
    train.add_parser(top.add_subparsers())
    args = top.parse_args(["train", "--estimator", "lmkf", "--landmarks", "lidar", "--world-kwargs",
                           '{"clutter_per_100m": 5}', "--cross-track-weight", "0.5"])
    assert train._env_kwargs(args) == {"landmark_source": "lidar", "world_kwargs": {"clutter_per_100m": 5},
                                       "cross_track_weight": 0.5}
    assert train._env_kwargs(top.parse_args(["train", "--estimator", "lmkf"])) is None
