"""experiments.navigation.train / evaluate: PPO runs are written, resumed, reproducible, and learn."""

import json
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from lmkf_gym.experiments.navigation.train import read_curve, train  # noqa: E402

TINY = dict(n_steps=64, batch_size=32, n_epochs=2, checkpoint_every=64, verbose=False)
#: an easy fixed world: the first metres of the stored open_loop route, a short time limit
EASY = dict(scenario="open_loop", max_speed_mps=3.0)


@pytest.mark.slow
def test_train_writes_the_run_and_skips_a_finished_one(tmp_path, capsys):
    from lmkf_gym.experiments.cli import main

    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--estimator", "lmkf", "--timesteps", "128", "--envs", "1",
                 "--n-steps", "256", "--checkpoint-every", "64", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "steps/s" in printed and "finished" in printed  # progress by default
    for name in ("policy.json", "weights.pt", "optimizer.pt", "arrays.npz", "curve.csv", "config.json", "done.json",
                 "checkpoints/ckpt_256/policy.json", "checkpoints/ckpt_256/weights.pt"):
        assert (out / name).stat().st_size > 0, name
    done = json.loads((out / "done.json").read_text())
    assert done["timesteps"] == 256  # whole rollouts: one of 256 steps x 1 env
    assert main(["train", "--estimator", "lmkf", "--timesteps", "128", "--envs", "1", "--out", str(out)]) == 0
    assert "already finished" in capsys.readouterr().out


def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    train("lmkf", timesteps=128, n_envs=1, out=str(out), vec="dummy", **TINY)
    (out / "done.json").unlink()  # as if killed after the checkpoint at 128 steps
    (out / "policy.json").unlink()
    done = train("lmkf", timesteps=256, n_envs=1, out=str(out), vec="dummy", **TINY)
    assert done["resumed_from"] == 128 and done["timesteps"] == 256
    curve = read_curve(out / "curve.csv")
    assert list(curve["timesteps"]) == [64, 128, 192, 256]
    assert np.all(np.diff(curve["wall_s"]) > 0)


def _params(run):
    import torch

    return [p.numpy().copy() for p in torch.load(run / "weights.pt", weights_only=True).values()]


@pytest.mark.slow
def test_same_seed_gives_the_same_curve_and_weights_in_and_out_of_subprocesses(tmp_path):
    """Two SubprocVecEnv runs, one DummyVecEnv run and one batched run (the sub-envs in this
    process through experiments.navigation.sb3_vec_env) of seed 3 agree exactly (the workers'
    results are gathered in worker order, one torch thread); seed 4 differs. The batched run's
    episode returns are summed in float32 by SB3's VecMonitor (Monitor sums float64), so its
    curve's mean return agrees to float32 rounding."""
    kw = dict(timesteps=256, n_envs=2, env_kwargs=dict(EASY, route_length_m=6.0, time_limit_s=8.0), **TINY)
    runs = {}
    for name, seed, vec in (("a", 3, "subproc"), ("b", 3, "subproc"), ("dummy", 3, "dummy"), ("batched", 3, "batched"),
                            ("other", 4, "dummy")):
        train("lmkf", seed=seed, out=str(tmp_path / name), vec=vec, **kw)
        runs[name] = (read_curve(tmp_path / name / "curve.csv"), _params(tmp_path / name))
    assert np.nansum(runs["a"][0]["rollout_episodes"]) > 0  # episodes did finish: the curve says something
    for name in ("b", "dummy", "batched"):
        for key in ("episodes", "success_rate", "collision_rate"):
            np.testing.assert_array_equal(runs["a"][0][key], runs[name][0][key])
        if name == "batched":
            np.testing.assert_allclose(runs["a"][0]["mean_return"], runs[name][0]["mean_return"], rtol=1e-6)
        else:
            np.testing.assert_array_equal(runs["a"][0]["mean_return"], runs[name][0]["mean_return"])
        for p, q in zip(runs["a"][1], runs[name][1]):
            np.testing.assert_array_equal(p, q)
    assert any(not np.array_equal(p, q) for p, q in zip(runs["a"][1], runs["other"][1]))
    assert json.loads((tmp_path / "batched" / "config.json").read_text())["vec"] == "batched"


def test_bad_arguments_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"estimator: unknown estimator\(s\) 'kalman'; valid choices: lmkf, .*truth"):
        train("kalman", timesteps=64, out=str(tmp_path / "a"), verbose=False)
    with pytest.raises(ValueError, match="difficulty must be one of"):
        train("lmkf", timesteps=64, difficulty=7, out=str(tmp_path / "b"), verbose=False)
    with pytest.raises(ValueError, match="timesteps"):
        train("lmkf", timesteps=0, out=str(tmp_path / "c"), verbose=False)
    with pytest.raises(ValueError, match="unknown PPO settings"):
        train("lmkf", timesteps=64, out=str(tmp_path / "d"), verbose=False, n_step=3)


@pytest.mark.slow
def test_evaluate_json_has_the_documented_keys_and_pairs_worlds(tmp_path, capsys):
    from lmkf_gym.experiments.cli import main

    run = tmp_path / "run"
    train("lmkf", timesteps=64, n_envs=1, out=str(run), vec="dummy", **TINY)
    assert main(["evaluate", "--policy", str(run), "--estimator", "lmkf", "--world-split", "test",
                 "--difficulty", "0", "--episodes", "2", "--json",
                 "--episodes-csv", str(tmp_path / "eps.csv")]) == 0
    s = json.loads(capsys.readouterr().out)
    assert {"success_rate", "collision_rate", "mean_time_to_goal_s", "mean_cross_track_m", "episodes"} <= set(s)
    assert s["episodes"] == 2
    from lmkf_gym.envs.worlds import WORLD_SPLITS
    from lmkf_gym.experiments.navigation.evaluate import evaluate

    rows = evaluate("follower", "lmkf", episodes=2)
    seeds = [r["world_seed"] for r in rows]
    lo, hi = WORLD_SPLITS["test"]
    assert len(set(seeds)) == 2 and all(lo <= w < hi for w in seeds)  # two held-out worlds
    assert seeds == [r["world_seed"] for r in evaluate("follower", "ekf", episodes=2)]  # paired
    assert all(r["success"] for r in rows)  # the follower drives these open level-0 worlds
    assert (tmp_path / "eps.csv").read_text().count("\n") == 3
    # paired with itself: no difference, and the CLI prints it
    assert main(["evaluate", "--policy", "follower", "--difficulty", "0", "--episodes", "2",
                 "--episodes-csv", str(tmp_path / "f.csv")]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--policy", "follower", "--difficulty", "0", "--episodes", "2", "--json",
                 "--paired-with", str(tmp_path / "f.csv")]) == 0
    p = json.loads(capsys.readouterr().out)["paired"]
    assert p["both_reached"] == 2 and p["time_to_goal_diff_s"] == 0.0
    assert main(["evaluate", "--policy", "follower", "--episodes", "3", "--paired-with", str(tmp_path / "f.csv")]) == 2


def test_evaluate_rejects_a_directory_without_a_policy(tmp_path):
    from lmkf_gym.experiments.navigation.evaluate import evaluate

    with pytest.raises(ValueError, match="no policy.json"):
        evaluate(str(tmp_path), "lmkf", episodes=1)


@pytest.mark.slow
def test_a_short_training_on_an_easy_world_raises_the_return(tmp_path):
    """4096 steps through the default batched env (2 sub-envs in one process, the SB3 adapter,
    VecNormalize) on the first 15 m of open_loop, 17.5 s to drive them (about 15 CPU s): in the
    first 8 rollouts half the episodes reach the goal (+100), in the last 8 all do (seed 0; seeds
    2 and 3 pass the same bounds, seed 1 raises the return by 35 but not the success rate; with
    one DummyVecEnv env, the test before the batched env, seed 0 goes from 0 % to 64 %)."""
    out = tmp_path / "learn"
    train("lmkf", timesteps=4096, n_envs=2, seed=0, out=str(out), vec="batched", checkpoint_every=10 ** 9,
          verbose=False, env_kwargs=dict(EASY, route_length_m=15.0, time_limit_s=17.5), n_steps=64, batch_size=64)
    c = read_curve(out / "curve.csv")
    first, last = c["mean_return"][:8], c["mean_return"][-8:]
    assert np.nanmean(last) > np.nanmean(first) + 30.0, (first, last)
    assert np.nanmean(c["success_rate"][-8:]) > np.nanmean(c["success_rate"][:8]) + 0.3


@pytest.mark.slow
def test_policy_study_trains_evaluates_pairs_and_resumes(tmp_path):
    from lmkf_gym.experiments.navigation.study import run_study

    out = tmp_path / "study"
    kw = dict(estimators=("lmkf", "ekf"), seeds=(0,), timesteps=64, eval_levels=(0,), episodes=1, n_envs=1,
              eval_estimators=("lmkf", "ekf_compass"), verbose=False, n_steps=64, batch_size=32, n_epochs=1)
    s = run_study(str(out), **kw)
    assert set(s["runs"]) == {"lmkf_seed0", "ekf_seed0"}
    # the lmkf policy under every listed estimator, the others on their own
    assert set(s["per_run"]) == {"lmkf_seed0|lmkf|0", "lmkf_seed0|ekf_compass|0", "ekf_seed0|ekf|0"}
    assert set(s["iqm"]) == {"lmkf|success_rate|0", "lmkf|collision_rate|0", "ekf|success_rate|0",
                             "ekf|collision_rate|0"}
    for name in ("summary.json", "policy_results.md", "learning_curves.png"):
        assert (out / name).stat().st_size > 0
    csvs = sorted((out / "eval").glob("*.csv"))
    stamps = [p.stat().st_mtime_ns for p in csvs]
    assert run_study(str(out), **kw)["per_run"] == s["per_run"]  # nothing retrained or re-run
    assert [p.stat().st_mtime_ns for p in csvs] == stamps
    with pytest.raises(ValueError, match="^estimators: unknown estimator"):
        run_study(str(out), **dict(kw, estimators=("nope",)))


@pytest.mark.slow
def test_policy_study_curriculum_selects_each_stage_on_validation_and_shapes_only_the_last(tmp_path):
    from lmkf_gym.experiments.navigation.study import run_study

    out = tmp_path / "study"
    s = run_study(str(out), estimators=("lmkf",), seeds=(0,), timesteps=128, curriculum=True, curriculum_timesteps=64,
                  train_difficulty=1, eval_levels=(0,), episodes=1, n_envs=1, eval_estimators=("lmkf",), verbose=False,
                  select_episodes=1, cross_track_weight=0.5, n_steps=64, batch_size=32, n_epochs=1, checkpoint_every=64)
    run = out / "train" / "lmkf_seed0"
    level0 = json.loads((out / "train" / "lmkf_seed0_level0" / "config.json").read_text())
    level1 = json.loads((run / "config.json").read_text())
    assert level0["env_kwargs"] is None and level1["env_kwargs"] == {"cross_track_weight": 0.5}
    assert level1["init_policy"].endswith("lmkf_seed0_level0/best")
    assert (run / "best" / "selection.json").exists() and set(s["per_run"]) == {"lmkf_seed0|lmkf|0"}


def test_a_runs_cpu_time_does_not_include_what_its_process_spent_before(tmp_path):
    t0 = time.process_time()
    while time.process_time() - t0 < 4.0:  # a process that has already worked (policy-study trains several runs)
        pass
    done = train("lmkf", timesteps=64, n_envs=1, out=str(tmp_path / "run"), vec="dummy", **TINY)
    assert 0.0 < done["cpu_seconds"] < 3.5, done


@pytest.mark.slow
def test_policy_study_imitation_start_is_per_seed_and_ppo_continues_from_it(tmp_path):
    from lmkf_gym.experiments.navigation.study import IMITATION_SEED_STRIDE, run_study

    out = tmp_path / "study"
    kw = dict(estimators=("lmkf",), seeds=(1,), timesteps=64, train_difficulty=0, eval_levels=(0,), episodes=1,
              n_envs=1, eval_estimators=("lmkf",), verbose=False, imitate_episodes=1, imitate_epochs=1,
              cross_track_weight=0.5, n_steps=64, batch_size=32, n_epochs=1)
    s = run_study(str(out), **kw)
    start = json.loads((out / "train" / "lmkf_seed1_imitation" / "config.json").read_text())
    ppo = json.loads((out / "train" / "lmkf_seed1" / "config.json").read_text())
    assert start["seed"] == IMITATION_SEED_STRIDE and start["env_kwargs"] == {"cross_track_weight": 0.5}
    assert ppo["init_policy"].endswith("lmkf_seed1_imitation") and ppo["env_kwargs"] == {"cross_track_weight": 0.5}
    assert set(s["per_run"]) == {"lmkf_seed1|lmkf|0"}
    with pytest.raises(ValueError, match="choose one"):
        run_study(str(tmp_path / "x"), **dict(kw, curriculum=True))
    with pytest.raises(ValueError, match="^eval_estimators: unknown estimator"):
        run_study(str(tmp_path / "x"), **dict(kw, eval_estimators=("nope",)))


@pytest.mark.slow
def test_the_committed_policy_study_tables_are_those_of_its_committed_episodes():
    """docs/results/policy_study: summary.json (the tables of policy_results.md) recomputed from
    the committed per-episode CSVs, and the episodes paired (world seed i of the test split)."""
    import csv
    import pathlib

    from lmkf_gym.experiments.navigation.stats import iqm_ci, summarise
    from lmkf_gym.experiments.navigation.study import _typed

    root = pathlib.Path(__file__).resolve().parents[2] / "docs" / "results" / "policy_study"
    summary = json.loads((root / "summary.json").read_text())
    assert len(summary["per_run"]) == 18 and summary["eval_levels"] == [1, 2]
    seeds_of_episode = set()
    for key, s in summary["per_run"].items():
        pol, est, lv = key.split("|")
        with open(root / "eval" / f"{pol}__{est}__d{lv}.csv") as f:
            rows = [_typed(r) for r in csv.DictReader(f)]
        assert len(rows) == 100
        seeds_of_episode.add((lv, tuple(int(r["world_seed"]) for r in rows)))
        again = summarise(rows)
        for metric in ("success_rate", "collision_rate", "mean_cross_track_m"):
            assert again[metric] == pytest.approx(s[metric], abs=1e-12), (key, metric)
    assert len(seeds_of_episode) == 2  # every policy of a level drove the same 100 worlds
    for est in ("lmkf", "ekf_compass", "ekf"):
        for lv in (1, 2):
            for metric in ("success_rate", "collision_rate"):
                rates = [[summary["per_run"][f"{est}_seed{k}|{est}|{lv}"][metric]] for k in range(3)]
                assert iqm_ci(rates)[0] == pytest.approx(summary["iqm"][f"{est}|{metric}|{lv}"]["iqm"])
    json.loads((root / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))


def test_paired_differences_match_a_direct_count_and_refuse_unpaired_episodes():
    from lmkf_gym.experiments.navigation.stats import paired

    def ep(i, success, collision, t):
        return dict(episode=i, world_seed=100 + i, success=success, collision=collision, time_s=t)

    a = [ep(0, True, False, 50.0), ep(1, True, False, 60.0), ep(2, False, True, 10.0), ep(3, True, False, 70.0)]
    b = [ep(0, True, False, 55.0), ep(1, False, False, 99.0), ep(2, True, False, 80.0), ep(3, True, False, 72.0)]
    p = paired(a, b)
    assert p["episodes"] == 4 and p["both_reached"] == 2
    assert p["only_this_reached"] == 1 and p["only_reference_reached"] == 1
    assert p["success_rate_diff"] == pytest.approx(0.0) and p["collision_rate_diff"] == pytest.approx(0.25)
    assert p["time_to_goal_diff_s"] == pytest.approx(((50 - 55) + (70 - 72)) / 2)
    lo, hi = p["time_to_goal_diff_s_ci95"]
    assert -5.0 <= lo <= hi <= -2.0  # the bootstrap of two differences stays between them
    # CSV rows (strings) give the same
    as_text = [{k: str(v) for k, v in r.items()} for r in b]
    assert paired(a, as_text)["time_to_goal_diff_s"] == p["time_to_goal_diff_s"]
    with pytest.raises(ValueError, match="same episodes"):
        paired(a, [dict(r, world_seed=1) for r in b])
    with pytest.raises(ValueError, match="same episodes"):
        paired(a, b[:3])


def test_iqm_and_bootstrap_intervals_match_direct_computations():
    from scipy.stats import trim_mean

    from lmkf_gym.experiments.navigation.stats import bootstrap_ci, iqm, iqm_ci

    scores = np.array([[0.9, 0.5], [0.7, 0.1], [1.0, 0.6]])
    assert iqm(scores) == pytest.approx(trim_mean(scores.ravel(), 0.25))
    est, lo, hi = iqm_ci(scores, n_boot=500)
    assert lo <= est <= hi and 0.1 <= lo and hi <= 1.0
    m, lo, hi = bootstrap_ci([1, 0, 1, 1, 0, 1, 1, 1, 0, 1] * 10, n_boot=2000)
    # normal approximation of a proportion 0.7 over 100 draws: +-1.96 * sqrt(0.21 / 100) = +-0.09
    assert m == pytest.approx(0.7) and lo == pytest.approx(0.61, abs=0.03) and hi == pytest.approx(0.79, abs=0.03)


def test_sigterm_stops_a_run_with_its_policy_and_a_rerun_resumes(tmp_path):
    import os
    import signal

    out = tmp_path / "run"
    import lmkf_gym.experiments.navigation.train as tr

    original = tr._write_curve

    def write_and_kill(path, rows):
        original(path, rows)
        if len(rows) == 1:
            os.kill(os.getpid(), signal.SIGTERM)

    tr._write_curve = write_and_kill
    try:
        res = train("lmkf", timesteps=64 * 8, n_envs=1, out=str(out), vec="dummy", **TINY)
    finally:
        tr._write_curve = original
    assert res["stopped"] and res["timesteps"] < 64 * 8
    assert (out / "policy.json").exists() and not (out / "done.json").exists()
    done = train("lmkf", timesteps=64 * 8, n_envs=1, out=str(out), vec="dummy", **TINY)
    assert done["resumed_from"] == res["timesteps"] and done["timesteps"] >= 64 * 8


def test_the_committed_policies_load_and_act_on_the_policy_observation():
    import pathlib

    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    root = pathlib.Path(__file__).resolve().parents[2] / "agents" / "policies"
    for name, estimator in (("lmkf_seed0", "lmkf"), ("truth_seed0", "truth")):
        policy = PPOPolicy.load(str(root / name))
        assert policy.config["estimator"] == estimator and policy.config["difficulty"] == 0
        env = PolicyNavEnv(estimator, 0, "test")
        obs, _ = env.reset(seed=0)
        a = policy.act(obs)
        assert a.shape == (2,) and np.all(np.abs(a) <= 1.0)
        np.testing.assert_array_equal(a, policy.act(obs))  # deterministic
        env.close()


def test_linear_learning_rate_reaches_its_final_value_and_survives_a_resume(tmp_path):
    """--lr-final: the optimiser's rate falls on the line from lr at step 0 to lr_final at the
    run's last step, also after a resume (SB3 computes the fraction from the run's total)."""
    from stable_baselines3 import PPO

    from lmkf_gym.experiments.navigation.train import LinearRate

    rate = LinearRate(3e-4, 1e-5)
    assert rate(1.0) == pytest.approx(3e-4) and rate(0.0) == pytest.approx(1e-5)
    assert rate(0.5) == pytest.approx(0.5 * (3e-4 + 1e-5))
    out = tmp_path / "run"
    kw = dict(n_envs=1, out=str(out), vec="dummy", learning_rate=3e-4, learning_rate_final=1e-5, **TINY)
    train("lmkf", timesteps=128, **kw)  # "interrupted" at 128: resumed below to 512
    (out / "done.json").unlink()
    train("lmkf", timesteps=512, **kw)
    import torch

    adam = torch.load(out / "optimizer.pt", weights_only=True)
    # the last update runs after the last rollout, with nothing left: the final rate
    assert adam["param_groups"][0]["lr"] == pytest.approx(1e-5, rel=1e-9)
    assert json.loads((out / "config.json").read_text())["ppo"]["learning_rate_final"] == 1e-5


@pytest.mark.slow
def test_select_checkpoint_evaluates_every_checkpoint_on_validation_worlds_and_copies_the_best(tmp_path, capsys):
    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.envs.worlds import WORLD_SPLITS
    from lmkf_gym.experiments.cli import main
    from lmkf_gym.experiments.navigation.evaluate import evaluate

    out = tmp_path / "run"
    train("lmkf", timesteps=128, n_envs=1, out=str(out), vec="dummy", **TINY)  # ckpt_64, ckpt_128 + final
    assert main(["select-checkpoint", str(out), "--episodes", "2"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("validation worlds") == 2 and "best:" in printed  # final == ckpt_128: evaluated once
    chosen = json.loads((out / "best" / "selection.json").read_text())
    assert chosen["world_split"] == "validation" and chosen["candidates"] == 2
    rows = (out / "selection.csv").read_text().splitlines()[1:]
    # the chosen one is the best row by the stated rule, and its numbers are reproduced by evaluate
    again = evaluate(str(out / "best"), "lmkf", difficulty=0, world_split="validation", episodes=2)
    assert sum(e["success"] for e in again) / 2 == chosen["success_rate"]
    lo, hi = WORLD_SPLITS["validation"]
    assert all(lo <= e["world_seed"] < hi for e in again)
    assert all(not (WORLD_SPLITS["test"][0] <= e["world_seed"] < WORLD_SPLITS["test"][1]) for e in again)
    assert PPOPolicy.load(str(out / "checkpoints" / "ckpt_64")).obs_stats.keys() == {
        "goal", "heading_var", "landmarks", "landmarks_mask", "position_cov", "speed", "steering", "waypoints"}
    assert len(rows) == 2
    # a rerun evaluates nothing again
    assert main(["select-checkpoint", str(out), "--episodes", "2"]) == 0
    assert "validation worlds" not in capsys.readouterr().out
    from lmkf_gym.experiments.navigation.select import select

    with pytest.raises(ValueError, match="no config.json"):
        select(str(tmp_path))


def test_init_log_std_sets_the_starting_action_spread(tmp_path):
    import torch

    out = tmp_path / "run"
    train("lmkf", timesteps=64, n_envs=1, out=str(out), vec="dummy", init_log_std=-1.5,
          **dict(TINY, n_epochs=1, learning_rate=1e-12))  # a vanishing step: log std stays where it was set
    log_std = torch.load(out / "weights.pt", weights_only=True)["log_std"]
    assert log_std.numpy() == pytest.approx([-1.5, -1.5], abs=1e-6)
    assert json.loads((out / "config.json").read_text())["init_log_std"] == -1.5


@pytest.mark.slow
def test_imitate_fits_the_follower_and_gives_a_policy_train_can_start_from(tmp_path):
    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.experiments.navigation.imitate import collect, fit, imitate

    obs, actions, returns, eps = collect("lmkf", 0, episodes=1, seed=3, noise=0.1, verbose=False)
    assert eps[0]["success"] and len(actions) == eps[0]["steps"] == len(returns)
    assert np.all(np.abs(actions) <= 1.0)
    model, venv, losses = fit(obs, actions, returns, "lmkf", 0, epochs=40, log_std=-1.6, verbose=False)
    # a fresh PPO actor outputs ~0 (SB3 initialises the action layer with gain 0.01): the fit must beat that
    assert losses["action_mse"] < 0.25 * float(np.mean(actions ** 2))
    assert venv.obs_rms["waypoints"].mean == pytest.approx(obs["waypoints"].mean(axis=0))
    assert model.policy.log_std.detach().numpy() == pytest.approx([-1.6, -1.6])
    venv.close()
    out = tmp_path / "bc"
    imitate(str(out), "lmkf", 0, episodes=1, epochs=2, verbose=False)
    assert (out / "done.json").exists() and PPOPolicy.load(str(out)).act(
        {k: v[0] for k, v in obs.items()}).shape == (2,)
    done = train("lmkf", timesteps=64, n_envs=1, out=str(tmp_path / "ft"), vec="dummy", init_policy=str(out),
                 **TINY)
    assert done["timesteps"] == 64


def test_imitate_takes_the_env_options_of_train_and_evaluate(tmp_path, capsys):
    """`lmkf-gym imitate --landmarks lidar --world-kwargs JSON`: the follower's demonstrations on
    lidar landmarks (the env keywords recorded in config.json, as train records them); a bad
    --world-kwargs is a clear error before any episode runs."""
    from lmkf_gym.experiments.cli import main
    from lmkf_gym.experiments.navigation.imitate import collect

    out = tmp_path / "bc"
    assert main(["imitate", "--difficulty", "0", "--episodes", "1", "--epochs", "1", "--landmarks", "lidar",
                 "--world-kwargs", '{"clutter_per_100m": 5}', "--cross-track-weight", "0.5", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["env_kwargs"] == {"landmark_source": "lidar", "world_kwargs": {"clutter_per_100m": 5},
                                    "cross_track_weight": 0.5}
    # the demonstrations are those of lidar-mode episodes: another map than the oracle's
    lidar = collect("lmkf", 0, episodes=1, seed=0, noise=0.0, env_kwargs={"landmark_source": "lidar"}, verbose=False)
    oracle = collect("lmkf", 0, episodes=1, seed=0, noise=0.0, verbose=False)
    assert not np.array_equal(lidar[0]["landmarks"][:50], oracle[0]["landmarks"][:50])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:   # the CLI's clear-error exit
        main(["imitate", "--episodes", "1", "--world-kwargs", "[1]", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "--world-kwargs must be a JSON object" in capsys.readouterr().err and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_the_committed_level1_policy_drives_a_held_out_forest_world_to_the_goal():
    """agents/policies/lmkf_d1_seed0 on test world 0 of level 1 (as in policy_results.md's
    evaluation, episode 0): goal reached, no tree hit, close to the route."""
    import pathlib

    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.experiments.navigation.evaluate import run_episode
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    root = pathlib.Path(__file__).resolve().parents[2] / "agents" / "policies"
    policy = PPOPolicy.load(str(root / "lmkf_d1_seed0"))
    env = PolicyNavEnv("lmkf", 1, "test")
    ep = run_episode(env, policy.act, seed=0)
    env.close()
    assert ep["success"] and not ep["collision"], ep
    assert ep["route_length_m"] >= 300.0 and ep["mean_cross_track_m"] < 0.5


@pytest.mark.slow
def test_the_committed_lidar_policy_drives_a_held_out_forest_world_on_lidar_landmarks():
    """agents/policies/lmkf_d1_lidar_seed0 (trained with landmark_source="lidar") on test world 0
    of level 1 in lidar mode, as episode 0 of docs/results/policy_lidar: the same world and
    outcome, to the goal without a collision."""
    import csv
    import pathlib

    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.experiments.navigation.evaluate import run_episode
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    repo = pathlib.Path(__file__).resolve().parents[2]
    policy = PPOPolicy.load(str(repo / "agents" / "policies" / "lmkf_d1_lidar_seed0"))
    assert policy.config["env_kwargs"]["landmark_source"] == "lidar" and policy.config["difficulty"] == 1
    with open(repo / "docs" / "results" / "policy_lidar" / "lmkf_d1_lidar_seed0__lidar.csv") as f:
        row = next(csv.DictReader(f))
    env = PolicyNavEnv("lmkf", 1, "test", landmark_source="lidar")
    ep = run_episode(env, policy.act, seed=0)
    env.close()
    assert ep["success"] and not ep["collision"], ep
    assert str(ep["world_seed"]) == row["world_seed"] and row["success"] == "True"
    assert ep["route_length_m"] >= 300.0 and ep["mean_cross_track_m"] < 0.5


@pytest.mark.slow
def test_the_committed_batched_level1_policy_drives_a_held_out_forest_world_to_the_goal():
    """agents/policies/lmkf_d1_batched_seed0 (the level-1 recipe trained through the batched env,
    docs/results/policy_batched) on test world 0 of level 1, as episode 0 of its evaluation CSV:
    the same world and outcome, to the goal without a collision."""
    import csv
    import pathlib

    from lmkf_gym.agents.ppo_policy import PPOPolicy
    from lmkf_gym.experiments.navigation.evaluate import run_episode
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    repo = pathlib.Path(__file__).resolve().parents[2]
    policy = PPOPolicy.load(str(repo / "agents" / "policies" / "lmkf_d1_batched_seed0"))
    assert policy.config["vec"] == "batched" and policy.config["envs"] == 16 and policy.config["difficulty"] == 1
    with open(repo / "docs" / "results" / "policy_batched" / "lmkf_d1_batched_seed0__test.csv") as f:
        row = next(csv.DictReader(f))
    env = PolicyNavEnv("lmkf", 1, "test")
    ep = run_episode(env, policy.act, seed=0)
    env.close()
    assert ep["success"] and not ep["collision"], ep
    assert str(ep["world_seed"]) == row["world_seed"] and row["success"] == "True"
    assert ep["route_length_m"] >= 300.0 and ep["mean_cross_track_m"] < 0.5


@pytest.mark.slow
def test_policy_study_stage_by_stage_starts_each_seed_from_its_earlier_stage_and_shapes_it(tmp_path):
    from lmkf_gym.experiments.navigation.study import run_study

    tiny = dict(estimators=("lmkf",), seeds=(1,), timesteps=64, n_envs=1, verbose=False, n_steps=64, batch_size=32,
                n_epochs=1)
    first = run_study(str(tmp_path / "s1"), eval_levels=(), train_difficulty=1, **tiny)
    assert set(first["runs"]) == {"lmkf_seed1"} and first["per_run"] == {}  # trained, not evaluated
    second = run_study(str(tmp_path / "s2"), init_from=str(tmp_path / "s1" / "train"), train_difficulty=2,
                       collision_penalty=300.0, cross_track_weight=1.0, eval_levels=(2,), episodes=1,
                       eval_estimators=("lmkf",), **tiny)
    config = json.loads((tmp_path / "s2" / "train" / "lmkf_seed1" / "config.json").read_text())
    assert config["init_policy"] == str(tmp_path / "s1" / "train" / "lmkf_seed1")
    assert config["difficulty"] == 2
    assert config["env_kwargs"] == {"cross_track_weight": 1.0, "collision_penalty": 300.0}
    assert set(second["per_run"]) == {"lmkf_seed1|lmkf|2"}
