"""A sweep too large to plan in memory is refused before any work (issue 22 sec. 2: `sweep --runs
1000000` reached 3 GB RSS while still planning)."""

from __future__ import annotations

from sweep_helpers import run_sweep


def test_a_sweep_too_large_to_plan_is_refused_before_any_work(tmp_path, capsys):
    db = tmp_path / "big.db"
    code = run_sweep(["--preset", "fig3", "--runs", "1000000", "--log-source", "tiny", "--db", str(db),
                      "--log-dir", str(tmp_path / "logs"), "--out", str(tmp_path / "o")], task="synthetic")
    err = capsys.readouterr().err
    assert code == 2 and "--runs 1000000: the sweep would plan" in err and "run it in parts of at most" in err
    assert not db.exists() and not (tmp_path / "logs").exists()
