"""`lmkf-gym results nav`: the nav table of every perception mode of a database (the report keeps
to the paper's mode), one oracle and one lidar sweep of the nav preset in one database."""

import pytest

from lmkf_gym.experiments import cli


def _cli(*argv):
    try:
        return cli.main(list(argv))
    except SystemExit as exc:
        return exc.code


@pytest.mark.slow
def test_results_nav_prints_one_table_per_mode_with_its_own_episodes(tmp_path, capsys):
    db = str(tmp_path / "nav.db")
    common = ["sweep", "--preset", "nav", "--runs", "1", "--estimators", "lmkf", "--nav-route-m", "10",
              "--workers", "1", "--db", db, "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"),
              "--no-figures", "--no-progress"]
    assert _cli(*common) == 0
    assert _cli(*common, "--landmarks", "lidar") == 0
    capsys.readouterr()
    assert _cli("results", "nav", "--db", db) == 0
    out = capsys.readouterr().out
    assert out.count("## Navigation on the estimate, perception mode") == 2
    oracle, lidar = out.split("perception mode `lidar-unknown-ids`")
    assert "perception mode `oracle` (9 episodes)" in oracle and lidar.startswith(" (9 episodes)")
    for part in (oracle, lidar):   # 3 speeds x 3 sigmas, one episode each
        assert sum(line.startswith("| ") and line.endswith("| 1 |") for line in part.splitlines()) == 9
    assert _cli("results", "nav", "--db", db, "--mode", "lidar-unknown-ids") == 0
    assert capsys.readouterr().out.count("perception mode") == 1
    assert _cli("results", "nav", "--db", db, "--mode", "lidar") == 2
    err = capsys.readouterr().err
    assert "--mode must be one of" in err and "lidar-unknown-ids" in err and "oracle" in err


@pytest.mark.slow
def test_results_nav_prints_one_table_per_route_and_names_it(tmp_path, capsys):
    """A database with nav episodes on two routes (the stored closed loop and a scenario file):
    one table each, headed and described by its own route, never one table pooling both."""
    from lmkf_gym.models.scenarios import load_scenario

    world = tmp_path / "loop_copy.json"
    load_scenario("closed_loop").save(str(world))
    db = str(tmp_path / "nav.db")
    common = ["sweep", "--preset", "nav", "--runs", "1", "--estimators", "lmkf", "--nav-route-m", "10",
              "--workers", "1", "--db", db, "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o"),
              "--no-figures", "--no-progress"]
    assert _cli(*common) == 0
    assert _cli(*common, "--scenario", str(world)) == 0
    capsys.readouterr()
    assert _cli("results", "nav", "--db", db) == 0
    out = capsys.readouterr().out
    assert out.count("## Navigation on the estimate, perception mode `oracle`") == 2
    stored, json_world = out.split("perception mode `oracle`, loop_copy (9 episodes)")
    assert "perception mode `oracle`, closed_loop (9 episodes)" in stored
    assert "of the closed-loop route;" in stored and "loop_copy" not in stored
    assert f"of the route of `loop_copy` (`{world}`);" in json_world and "closed-loop route" not in json_world
    for part in (stored, json_world):   # 3 speeds x 3 sigmas, one episode each
        assert sum(line.startswith("| ") and line.endswith("| 1 |") for line in part.splitlines()) == 9
