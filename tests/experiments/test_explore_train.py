"""experiments.navigation.explore_train: a learned explorer is cloned from a baseline and fine-tuned
by PPO through the batched env; `lmkf-gym evaluate --task explore --policy DIR` drives it."""

import csv
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

SHORT = dict(time_limit_s=6.0)


def test_demonstrations_are_the_teachers_clean_actions_in_the_unit_box():
    from lmkf_gym.experiments.navigation.explore_train import collect
    obs, actions, returns, rows = collect("lmkf", "frontier", 2, 0, noise=0.1, env_kwargs=SHORT, verbose=False)
    assert actions.shape == (120, 2) and returns.shape == (120,) and len(rows) == 2
    assert np.all(np.abs(actions) <= 1.0)
    # the frontier explorer ramps its speed at 1 m/s^2 to 2 m/s: the level's limit, 1 in the box
    assert actions[0, 0] == pytest.approx(0.1 / 2.0) and actions[40, 0] == pytest.approx(1.0)
    assert obs["visited"].shape == (120, 256) and obs["pose"].shape == (120, 3)
    # returns-to-go: r_k + gamma G_k+1 from the episode's rewards, zero after its last step
    again = collect("lmkf", "frontier", 2, 0, noise=0.1, env_kwargs=SHORT, verbose=False)
    assert np.array_equal(again[1], actions) and np.array_equal(again[2], returns)  # seeded
    with pytest.raises(ValueError, match="teacher must be one of"):
        collect("lmkf", "follower", 1, 0)


def test_a_learned_explorer_is_cloned_fine_tuned_and_evaluated(tmp_path, capsys):
    from lmkf_gym.experiments import cli
    from lmkf_gym.experiments.navigation.explore_train import train_explorer
    out = tmp_path / "run"
    done = train_explorer(str(out), "lmkf", 0, teacher="frontier", demos=2, epochs=40, ppo_steps=512, num_envs=2,
                          env_kwargs=SHORT, verbose=False)
    # the clone fits the teacher's actions: its squared error well below their variance (what a
    # constant action would leave)
    from lmkf_gym.experiments.navigation.explore_train import collect
    _, labels, _, _ = collect("lmkf", "frontier", 2, 0, noise=0.1, env_kwargs=SHORT, verbose=False)
    assert done["action_mse"] < 0.25 * float(np.mean(labels.var(axis=0))) and done["ppo_steps"] == 512
    for stage in ("bc", "ppo"):
        assert json.loads((out / stage / "config.json").read_text())["stage"] == stage
    assert train_explorer(str(out), "lmkf", 0, verbose=False) == done          # finished: not redone
    eps = tmp_path / "eps.csv"
    assert cli.main(["evaluate", "--task", "explore", "--policy", str(out / "bc"), "--episodes", "2",
                     "--time-limit", "6", "--json", "--episodes-csv", str(eps)]) == 0
    s = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(open(eps)))
    assert s["episodes"] == 2 and [int(r["steps"]) for r in rows] == [60, 60]
    assert s["mean_trees_mapped"] > 0
