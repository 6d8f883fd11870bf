"""lmkf-gym compare: the CLI on a short route, its JSON, figures, determinism and bad input."""

import json

import pytest

from experiments.cli import main

SHORT = ["--scenario", "open_loop", "--route-length", "35", "--speed", "3"]
KEYS = {"estimator", "success_rate", "rmse_position_m", "mae_position_m", "rmse_landmarks_m", "nees_mean",
        "ms_per_step"}


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_compare_runs_1_json_on_a_short_route(tmp_path, capsys):
    res = _json(capsys, ["compare", *SHORT, "--estimators", "lmkf,ekf_compass", "--runs", "1", "--json",
                         "--no-progress", "--out", str(tmp_path)])
    assert set(res) == {"results", "config"}
    assert [r["estimator"] for r in res["results"]] == ["lmkf", "ekf_compass"]
    for r, d in zip(res["results"], res["config"]["details"]):
        assert set(r) == KEYS  # exactly the keys
        assert r["success_rate"] == 1.0  # 35 m with the paper's noise: both reach the goal
        assert 0 < r["rmse_position_m"] <= r["mae_position_m"] < 1.5
        assert r["rmse_landmarks_m"] > 0 and r["nees_mean"] > 0 and r["ms_per_step"] > 0
        assert d["estimator"] == r["estimator"] and d["collisions"] == 0
        lo, hi = d["nees_bounds_95"]
        assert 0 < lo < 2 < hi
    cfg = res["config"]
    assert cfg["runs"] == 1 and cfg["seed"] == 0 and cfg["route_length_m"] == pytest.approx(35.0)
    assert cfg["noise"]["sigma_theta_rad"] == pytest.approx(0.0174533, rel=1e-4)
    for path in cfg["figures"]:
        assert (tmp_path / path.split("/")[-1]).stat().st_size > 10_000


def test_same_seed_same_numbers_and_runs_are_paired(capsys):
    argv = ["compare", *SHORT, "--route-length", "20", "--estimators", "lmkf", "--runs", "2", "--seed", "7",
            "--json", "--no-progress", "--no-figures"]
    a = _json(capsys, argv)["results"][0]
    b = _json(capsys, argv)["results"][0]
    drop = ("ms_per_step",)
    assert {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}
    c = _json(capsys, argv[:-5] + ["--seed", "8", "--json", "--no-progress", "--no-figures"])["results"][0]
    assert c["rmse_position_m"] != a["rmse_position_m"]


def test_run_i_uses_the_same_noise_seed_for_every_estimator(monkeypatch, capsys):
    import experiments.navigation.compare as compare
    from envs.car_nav import CarSlamNavEnv

    calls = []
    real = compare.run_episode

    def spy(name, scenario, noise, seed, speed, **kw):
        calls.append((name, seed))
        return real(name, scenario, noise, seed, speed, **kw)

    monkeypatch.setattr(compare, "run_episode", spy)
    main(["compare", *SHORT, "--route-length", "8", "--estimators", "lmkf,ekf", "--runs", "2", "--seed", "5",
          "--json", "--no-progress", "--no-figures"])
    capsys.readouterr()
    assert sorted(calls) == [("ekf", 5), ("ekf", 6), ("lmkf", 5), ("lmkf", 6)]
    # the same seed gives every estimator the same readings (noise drawn by the env, not the filter)
    obs = [CarSlamNavEnv(name, "open_loop", route_length_m=8).reset(seed=5)[0] for name in ("lmkf", "ekf")]
    assert obs[0]["speed"] == obs[1]["speed"] and obs[0]["steering"] == obs[1]["steering"]


@pytest.mark.parametrize("argv,message", [
    (["--estimators", "lmkf,kalman9000"], "unknown estimator(s) 'kalman9000'; valid choices: lmkf, lmkf_corr"),
    (["--runs", "0"], "must be >= 1"),
    (["--runs", "two"], "expected an integer"),
    (["--speed", "-1"], "must be > 0.0"),
    (["--scenario", "moon"], "invalid choice"),
    (["--sigma-theta-deg", "nan"], "finite"),
])
def test_bad_arguments_exit_2_without_traceback(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["compare", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_speed_above_the_car_limit_is_an_argparse_style_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", *SHORT, "--speed", "9", "--estimators", "lmkf", "--runs", "1", "--no-progress",
              "--no-figures"])
    assert exc.value.code == 2
    assert "speed limit" in capsys.readouterr().err
