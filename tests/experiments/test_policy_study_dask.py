"""lmkf-gym policy-study --scheduler: each (estimator, seed) run is a task on a dask cluster."""

import pytest

distributed = pytest.importorskip("distributed")
pytest.importorskip("stable_baselines3")

from lmkf_gym.experiments.navigation.study import run_study  # noqa: E402

TINY = dict(estimators=("lmkf", "ekf"), seeds=(0,), timesteps=64, eval_levels=(0,), episodes=1, n_envs=1,
            eval_estimators=("lmkf",), verbose=False, n_steps=64, batch_size=32, n_epochs=1)


@pytest.mark.slow
def test_a_local_cluster_of_two_workers_gives_the_local_study_and_resumes(tmp_path):
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        s = run_study(str(tmp_path / "dask"), client=client, **TINY)
        assert set(s["runs"]) == {"lmkf_seed0", "ekf_seed0"}
        csvs = sorted((tmp_path / "dask" / "eval").glob("*.csv"))
        stamps = [p.stat().st_mtime_ns for p in csvs]
        assert len(csvs) == 2
        again = run_study(str(tmp_path / "dask"), client=client, **TINY)  # resumed: nothing retrained or re-run
        assert again["per_run"] == s["per_run"] and [p.stat().st_mtime_ns for p in csvs] == stamps
    local = run_study(str(tmp_path / "local"), **TINY)
    assert local["per_run"] == s["per_run"]  # the same seeds give the same policies and episodes


def test_an_unreachable_scheduler_is_a_clear_error_before_any_training(tmp_path, capsys):
    from lmkf_gym.experiments.cli import main

    out = tmp_path / "study"
    with pytest.raises(SystemExit) as e:
        main(["policy-study", "--out", str(out), "--timesteps", "64", "--scheduler", "tcp://127.0.0.1:9"])
    assert e.value.code == 2
    assert "cannot reach the dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (out / "train").exists()
    with pytest.raises(SystemExit):
        main(["policy-study", "--out", str(out), "--scheduler", "nohost"])
    assert "malformed scheduler address" in capsys.readouterr().err
