"""`--scheduler`: the same tasks on a dask.distributed cluster give the rows of the local run."""

import pytest

from test_sweep import result_rows, run_cli

distributed = pytest.importorskip("distributed")


def test_a_local_cluster_of_two_workers_gives_the_rows_of_the_local_run(tmp_path, capsys):
    common = ["--preset", "fig3", "--estimators", "lmkf,ekf", "--runs", "2"]
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=40) as cluster:
        assert run_cli(tmp_path, *common, "--scheduler", cluster.scheduler_address, db="dask.db") == 0
    assert "dask at tcp://" in capsys.readouterr().out
    assert run_cli(tmp_path, *common, "--workers", "2", db="local.db") == 0
    dask_rows, local_rows = result_rows(tmp_path / "dask.db"), result_rows(tmp_path / "local.db")
    assert len(dask_rows) == 2 * 2 * 2 and all(r[6] == "ok" for r in dask_rows)
    assert dask_rows == local_rows


def test_an_unreachable_scheduler_is_a_clear_error_before_any_work(tmp_path, capsys):
    code = run_cli(tmp_path, "--preset", "fig3", "--runs", "1", "--scheduler", "tcp://127.0.0.1:9")
    assert code == 2
    assert "cannot reach the dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
