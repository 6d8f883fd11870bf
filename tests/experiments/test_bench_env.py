"""lmkf-gym bench env: the JSON keys of the issue (a smoke run, not a timed test)."""

import json

import pytest

from lmkf_gym.experiments.cli import main


def test_bench_env_json_has_the_documented_keys(capsys):
    assert main(["bench", "env", "--estimators", "lmkf,ekf", "--steps", "30", "--warmup", "5",
                 "--repeats", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"raw_steps_per_s", "slam_steps_per_s", "lmkf_ratio_to_raw"}
    assert set(res["slam_steps_per_s"]) == {"lmkf", "ekf"}
    assert res["raw_steps_per_s"] > 0 and all(v > 0 for v in res["slam_steps_per_s"].values())
    # one repeat: the ratio is LMKF's rate over the raw round paired with it, a round whose rate
    # is at most the best raw rate printed beside it
    assert 0 < res["slam_steps_per_s"]["lmkf"] / res["lmkf_ratio_to_raw"] <= res["raw_steps_per_s"] * (1 + 1e-12)


def test_bench_env_cpu_time_mode_times_with_the_process_clock(capsys, monkeypatch):
    import time

    from lmkf_gym.experiments.bench import env as bench_env

    clocks = []
    real = bench_env.rate
    monkeypatch.setattr(bench_env, "rate", lambda *a, clock=None, **k: clocks.append(clock) or real(*a, clock=clock, **k))
    assert main(["bench", "env", "--estimators", "lmkf", "--steps", "5", "--warmup", "1", "--repeats", "1",
                 "--cpu-time"]) == 0
    assert clocks == [time.process_time, time.process_time]  # the raw round and the lmkf round
    assert "CPU time" in capsys.readouterr().out


def test_ratio_to_raw_is_the_median_of_paired_rounds(monkeypatch):
    """Each estimator's round is divided by the raw round timed right before it; the best
    rates are reported beside the median of those paired ratios."""
    from lmkf_gym.experiments.bench import env as bench_env

    rates = iter([100.0, 50.0,   # repeat 1: raw, lmkf
                  200.0, 60.0,   # repeat 2 (the machine got faster for raw)
                  100.0, 40.0])  # repeat 3
    monkeypatch.setattr(bench_env, "rate", lambda *a, **k: next(rates))
    res = bench_env.measure(["lmkf"], steps=1, warmup=1, repeats=3)
    assert res["raw_steps_per_s"] == 200.0 and res["slam_steps_per_s"] == {"lmkf": 60.0}
    assert res["ratio_to_raw"] == {"lmkf": 0.4}            # median of 0.5, 0.3, 0.4
    assert res["ratio_range"] == {"lmkf": (0.3, 0.5)}
    assert res["lmkf_ratio_to_raw"] == 0.4


@pytest.mark.slow
def test_bench_env_random_worlds_reports_every_configuration():
    from lmkf_gym.experiments.bench import env as bench_env

    res = bench_env.measure_random_worlds(difficulty=0, steps=20, repeats=1, n_resets=3)
    assert res["raw_steps_per_s"] > 0 and res["slam_steps_per_s"] > 0 and res["slam_ratio_to_raw"] > 0
    assert res["slam_cpu_ratio_to_raw"] > 0 and res["policy_cpu_ratio_to_raw"] > 0
    assert res["slam_cpu_ratio_to_nav_truth"] > 0
    keys = {"sync_1", "sync_2", "async_1", "async_2"}
    assert keys <= set(res["vector_steps_per_s"]) and all(v > 0 for v in res["vector_steps_per_s"].values())
    assert res["async_2_over_single"] == pytest.approx(res["vector_steps_per_s"]["async_2"] / res["slam_steps_per_s"])
    c = res["async_ceiling"]
    assert c["step_us"] == pytest.approx(1e6 / res["slam_steps_per_s"])
    assert c["protocol"]["async_2_over_single"] > 0 and c["with_env_io"]["async_2_over_single"] > 0
    r = res["reset_ms"]
    assert 0 < r["slam_median"] <= r["slam_max"] and r["rebuild_from_xml_median"] > 0


@pytest.mark.slow
def test_bench_env_ppo_row_counts_whole_rollouts_and_its_rates_agree():
    pytest.importorskip("stable_baselines3")
    from lmkf_gym.experiments.bench import env as bench_env

    ppo = bench_env.measure_ppo(difficulty=0, steps=2048, n_envs=2)
    assert ppo["timesteps"] == 2048 and ppo["envs"] == 2  # one rollout of 2 x 1024
    assert ppo["steps_per_s"] == pytest.approx(ppo["timesteps"] / ppo["wall_s"])
    assert ppo["steps_per_s"] > 0 and ppo["steps_per_cpu_s"] > 0


def test_bench_env_batched_reports_every_row_and_says_when_the_batched_env_is_missing(monkeypatch):
    """A tiny run (N = 1, 2; no PPO): the one-env, SyncVectorEnv and ceiling rows are measured;
    without a registered vector_entry_point the batched rows, ratios and RSS are absent and the
    report says so instead of filling them; the ceiling's rollout does the same physics as a
    mj_step loop (the cars moved, and both end at the same place)."""
    from lmkf_gym.experiments.bench import batched_env

    monkeypatch.setattr(batched_env, "native_available", lambda: False)
    res = batched_env.measure(steps=8, repeats=1, ns=(1, 2), ppo_steps=0)
    assert res["single_steps_per_s"] > 0 and set(res["ceiling_steps_per_s"]) == {1, 2}
    assert all(v > 0 for v in res["sync_vector_steps_per_s"].values())
    assert res["batched_steps_per_s"] is None and res["rss_mib"] is None and "batched16_over_single" not in res
    text = batched_env.report(res)
    assert "NOT AVAILABLE" in text and "n/a" in text
    c = batched_env.ceiling_rates(2, 40)
    assert c["moved_m"] > 0.5 and c["rollout_vs_loop_m"] < 1e-9


def test_bench_env_batched_reports_the_batched_rows_beside_one_thread():
    """A tiny run with the batched env (N = 1, 2; no PPO; RSS at N = 2): the batched row at its
    2 threads and at 1 thread for every N, the gain column and RSS in the report."""
    from lmkf_gym.experiments.bench import batched_env

    res = batched_env.measure(steps=8, repeats=1, ns=(1, 2), ppo_steps=0, rss_steps=4, rss_n=2)
    assert set(res["batched_steps_per_s"]) == set(res["batched_1thread_steps_per_s"]) == {1, 2}
    assert all(v > 0 for v in res["batched_1thread_steps_per_s"].values())
    assert res["cpu_steps_per_s"]["batched_1thread"][2] > 0
    assert res["rss_mib"]["n"] == 2 and res["rss_mib"]["stepped"] > res["rss_mib"]["before"] > 0
    text = batched_env.report(res)
    assert "1 thread" in text and "gain" in text and "RSS at N=2" in text and "n/a" not in text
    assert batched_env.report(batched_env.from_json(json.dumps(res))) == text   # a --json run's report
    with pytest.raises(ValueError, match="mode must be"):
        batched_env.make_vector(1, "threads")


def test_bench_env_batched_verdicts_compare_with_the_targets():
    from lmkf_gym.experiments.bench.batched_env import _verdict

    assert _verdict(2.9, 3.0, 4.0) == "MISSES the 3x target"
    assert _verdict(3.5, 3.0, 4.0) == "meets the 3x target"
    assert _verdict(4.2, 3.0, 4.0) == "meets the stretch 4x"
