"""experiments.bench.unfs_proposal: paired UnFS replays with the sequential and the batch proposal."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lmkf"))
from lmkf_scenes import square_log  # noqa: E402

from lmkf_gym.experiments.bench.unfs_proposal import compare, main  # noqa: E402


def test_paired_runs_give_each_mode_its_own_result_and_the_paired_ratio():
    out = compare(square_log(400), runs=2)
    seq, bat = out["rmse"]["sequential"]["mean_m"], out["rmse"]["batch"]["mean_m"]
    assert 0 < seq < 5 and 0 < bat < 5
    assert seq != bat                        # several landmarks an epoch: the two forms differ
    lo, hi = out["ratio_batch_over_sequential"]["ci95"]
    assert lo <= out["ratio_batch_over_sequential"]["mean"] <= hi
    assert 0 <= out["batch_better_in"] <= 2


def test_runs_must_be_positive():
    with pytest.raises(SystemExit):
        main(["--runs", "0"])
