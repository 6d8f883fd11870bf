"""lmkf-gym policy-study --report: the statistics over seeds from per-episode CSVs, and the
committed level-2 study's report recomputed from its committed CSVs."""

import csv
import json
import pathlib

import numpy as np
import pytest

from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.stats import iqm_ci, paired, probability_of_improvement, summarise
from lmkf_gym.experiments.navigation.study_report import read_rows, study_report

COLUMNS = ("episode", "world_seed", "success", "collision", "timeout", "estimator_failed", "time_s",
           "mean_cross_track_m")
ROOT = pathlib.Path(__file__).resolve().parents[2] / "docs" / "results" / "policy_level2"


def _write(path, outcomes):
    """An evaluation CSV of episodes 0.. with the given outcomes ('g' goal, 'c' collision, 't' timeout)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for i, o in enumerate(outcomes):
            w.writerow(dict(episode=i, world_seed=1000 + i, success=o == "g", collision=o == "c", timeout=o == "t",
                            estimator_failed=False, time_s=100.0 + i, mean_cross_track_m=0.1))


def _fixture(tmp_path):
    """lmkf: 3 seeds at both levels (+ seed 3 at level 2 only), ekf_compass: 2 seeds; collisions
    differ from the failures (some are time-outs), so a collision statistic computed from the
    success rates differs."""
    ev = tmp_path / "eval"
    ev.mkdir()
    lmkf = {0: ("gggggggggg", "ggcccttttt"), 1: ("gggggggggc", "gcccccccct"), 2: ("ggggggggtt", "gggggccttt")}
    for s, (l1, l2) in lmkf.items():
        _write(ev / f"lmkf_seed{s}__lmkf__d1.csv", l1)
        _write(ev / f"lmkf_seed{s}__lmkf__d2.csv", l2)
    _write(ev / "lmkf_seed3__lmkf__d2.csv", "gggggggggg")  # level 1 missing: not in the statistics over seeds
    for s, (l1, l2) in {0: ("gggggggggg", "ggggggcccc"), 1: ("gggggggggg", "gggggggttc")}.items():
        _write(ev / f"ekf_compass_seed{s}__ekf_compass__d1.csv", l1)
        _write(ev / f"ekf_compass_seed{s}__ekf_compass__d2.csv", l2)
    _write(ev / "follower__lmkf__d2.csv", "gggccccccc")
    return ev, lmkf


def test_the_report_counts_seeds_with_every_level_and_takes_each_metric_from_its_own_column(tmp_path):
    ev, lmkf = _fixture(tmp_path)
    r = study_report(ev, n_boot=500)
    s, c = r["estimators"]["lmkf"]["success_rate"], r["estimators"]["lmkf"]["collision_rate"]
    assert s["seeds"] == [0, 1, 2] and s["runs"] == 3
    succ = np.array([[o.count("g") / 10 for o in lmkf[k]] for k in (0, 1, 2)])
    coll = np.array([[o.count("c") / 10 for o in lmkf[k]] for k in (0, 1, 2)])
    assert np.array(s["scores"]) == pytest.approx(succ) and np.array(c["scores"]) == pytest.approx(coll)
    assert s["iqm"]["iqm"] == pytest.approx(iqm_ci(succ, n_boot=500)[0])
    assert c["iqm"]["iqm"] == pytest.approx(iqm_ci(coll, n_boot=500)[0])
    assert c["iqm"]["iqm"] != pytest.approx(1 - s["iqm"]["iqm"])  # time-outs are neither
    assert s["iqm_by_level"]["2"]["iqm"] == pytest.approx(np.mean(succ[:, 1]))  # 3 runs: IQM = mean
    lo, hi = s["iqm_by_level"]["2"]["low"], s["iqm_by_level"]["2"]["high"]
    assert lo < s["iqm_by_level"]["2"]["iqm"] < hi  # the seeds differ: a resampling bootstrap has width
    assert "lmkf_seed3|lmkf|2" in r["per_run"]  # still reported as a run


def test_the_probability_of_improvement_counts_fewer_collisions_as_better(tmp_path):
    ev, _ = _fixture(tmp_path)
    r = study_report(ev, n_boot=500)
    poi = r["poi"]["lmkf>ekf_compass"]
    m = {est: {k: np.array(r["estimators"][est][k]["scores"]) for k in ("success_rate", "collision_rate")}
         for est in ("lmkf", "ekf_compass")}
    assert poi["success_rate"]["p"] == pytest.approx(
        probability_of_improvement(m["lmkf"]["success_rate"], m["ekf_compass"]["success_rate"], n_boot=10)[0])
    # lmkf collides more at level 2 in every pair of runs, ties at level 1: P(fewer collisions) < 1/2
    assert poi["collision_rate"]["p"] < 0.5
    assert list(r["poi"]) == ["lmkf>ekf_compass"]


def test_each_run_is_paired_with_the_follower_on_its_episodes(tmp_path):
    ev, _ = _fixture(tmp_path)
    r = study_report(ev, n_boot=500)
    p = r["per_run"]["lmkf_seed0|lmkf|2"]["paired_with_follower"]
    assert p["success_rate_diff"] == pytest.approx(-0.1) and p["only_this_reached"] == 0
    assert "paired_with_follower" not in r["per_run"]["lmkf_seed0|lmkf|1"]  # no follower CSV at level 1


def test_report_command_writes_strict_json_and_figures_and_refuses_a_missing_eval_dir(tmp_path, capsys):
    from lmkf_gym.experiments.cli import main

    ev, _ = _fixture(tmp_path)
    assert main(["policy-study", "--report", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "seeds with every level evaluated: ekf_compass: 2, lmkf: 3" in out
    json.loads((tmp_path / "report" / "report.json").read_text(),
               parse_constant=lambda c: pytest.fail(f"{c} in report.json"))
    assert (tmp_path / "report" / "rliable.png").stat().st_size > 10_000
    with pytest.raises(SystemExit) as e:
        main(["policy-study", "--report", "--out", str(tmp_path / "nothing")])
    assert e.value.code == 2 and "has no eval/ directory" in capsys.readouterr().err


def test_a_stage_started_from_missing_runs_is_refused_before_training(tmp_path):
    from lmkf_gym.experiments.navigation.study import run_study

    with pytest.raises(ValueError, match=r"init_from .* has no finished run lmkf_seed3"):
        run_study(str(tmp_path / "s"), estimators=("lmkf",), seeds=(3,), init_from=str(tmp_path), timesteps=64,
                  eval_levels=(), verbose=False)
    with pytest.raises(ValueError, match="choose one"):
        run_study(str(tmp_path / "s"), init_from=str(tmp_path), imitate_episodes=2, verbose=False)
    assert not (tmp_path / "s" / "train").exists()


@pytest.mark.parametrize("study", ["policy_level2", "policy_study"])
def test_the_committed_report_is_that_of_its_committed_episodes(study):
    """docs/results/<study>/report/report.json (the level-2 study; the level-1 study of 2026-12-16)
    is what study_report computes from the committed CSVs of <study>/eval."""
    root = ROOT.parent / study
    report = json.loads((root / "report" / "report.json").read_text(),
                        parse_constant=lambda c: pytest.fail(f"{c} in report.json"))
    again = study_report(root / "eval")
    assert report == json.loads(json.dumps(jsonable(again), allow_nan=False))  # every statistic, from the CSVs
    # alone (a metric without episodes, e.g. the time to goal of a run that reached none, is null)
    for key, run in report["per_run"].items():
        name, est, lv = key.split("|")
        rows = read_rows(root / "eval" / f"{name}__{est}__d{lv}.csv")
        assert len(rows) == 100 and run["success_rate"] == summarise(rows)["success_rate"]
        ref = root / "eval" / f"follower__{est}__d{lv}.csv"
        if study == "policy_level2" or ref.exists():  # the level-2 study pairs every run with the follower
            follower = read_rows(ref)
            assert [r["world_seed"] for r in rows] == [r["world_seed"] for r in follower]
            assert run["paired_with_follower"]["success_rate_diff"] == pytest.approx(
                paired(rows, follower)["success_rate_diff"])


def test_every_policy_is_evaluated_on_its_own_estimator_whatever_eval_estimators_says(tmp_path, monkeypatch):
    """run_one: an ekf_compass policy on ekf_compass only, an lmkf policy on lmkf and on the other
    estimators asked for; the stored CSVs are read back, nothing is evaluated again."""
    import lmkf_gym.experiments.navigation.study as study

    monkeypatch.setattr(study, "evaluate", lambda *a, **k: pytest.fail(f"evaluated again: {a}"))
    for est in ("lmkf", "ekf_compass"):
        run = tmp_path / "train" / f"{est}_seed0"
        run.mkdir(parents=True)
        (run / "done.json").write_text("{}")
    (tmp_path / "eval").mkdir()
    for name in ("lmkf_seed0__lmkf", "lmkf_seed0__ekf_compass", "ekf_compass_seed0__ekf_compass"):
        _write(tmp_path / "eval" / f"{name}__d2.csv", "gc")
    kw = dict(train_kw=None, eval_levels=(2,), episodes=2, eval_workers=1, select_episodes=0, verbose=False)
    _, _, ev = study.run_one(str(tmp_path), "ekf_compass", 0, eval_estimators=("lmkf",), **kw)
    assert list(ev) == [("ekf_compass_seed0", "ekf_compass", 2)]
    _, _, ev = study.run_one(str(tmp_path), "lmkf", 0, eval_estimators=("ekf_compass",), **kw)
    assert list(ev) == [("lmkf_seed0", "lmkf", 2), ("lmkf_seed0", "ekf_compass", 2)]


def test_the_follower_target_counts_runs_against_the_follower_on_the_same_worlds(tmp_path):
    ev, _ = _fixture(tmp_path)
    r = study_report(ev, n_boot=500)
    # follower on lmkf, level 2: 3 goals of 10; the runs' goals 2, 1, 5 and (seed 3, level 2 only) 10
    t = r["vs_follower"]["lmkf|2"]
    assert t["follower_success_rate"] == pytest.approx(0.3) and t["seeds"] == [0, 1, 2, 3]
    assert t["at_least_follower"] == 2 and t["runs"] == 4
    assert t["diff_iqm"]["iqm"] == pytest.approx(np.mean([-0.1, 0.2]))  # the middle two of -0.2, -0.1, 0.2, 0.7
    assert t["diff_iqm"]["low"] < t["diff_iqm"]["iqm"] < t["diff_iqm"]["high"]
    assert t["shown_above"] == 1 and t["shown_below"] == 0  # only seed 3's +70 pts is outside its interval
    assert set(r["vs_follower"]) == {"lmkf|2"}  # no follower CSV at level 1, none for ekf_compass
