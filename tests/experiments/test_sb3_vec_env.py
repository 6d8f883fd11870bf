"""experiments.navigation.sb3_vec_env / batched: a Gymnasium vector env (gymnasium's SyncVectorEnv
or the native batched env) as SB3's VecEnv, against SB3's own DummyVecEnv."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize  # noqa: E402

from lmkf_gym.experiments.navigation.batched import make_policy_vector  # noqa: E402
from lmkf_gym.experiments.navigation.sb3_vec_env import SB3VecEnv  # noqa: E402
from lmkf_gym.envs.policy_nav import PolicyNavEnv  # noqa: E402

#: episodes of ~40-80 steps: the first 6 m of open_loop in 8 s; crashes, goals and time limits all occur
SHORT = dict(scenario="open_loop", route_length_m=6.0, time_limit_s=8.0, max_speed_mps=3.0)
N, STEPS = 3, 150


def _actions(seed=0):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.0, 1.0, size=(STEPS, N, 2)).astype(np.float32)
    a[:, :, 0] = np.abs(a[:, :, 0])  # mostly forward: goals as well as time limits
    return a


def _assert_obs_equal(a, b):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _run(venv, actions):
    venv.seed(5)
    obs = [venv.reset()]
    out = []
    for a in actions:
        o, r, d, infos = venv.step(a)
        obs.append(o)
        out.append((r, d, infos))
    venv.close()
    return obs, out


@pytest.mark.parametrize("mode,autoreset", [("sync", AutoresetMode.SAME_STEP), ("sync", AutoresetMode.DISABLED),
                                           ("native", AutoresetMode.SAME_STEP)])
def test_the_adapter_over_a_vector_env_steps_as_sb3s_dummy_vec_env(mode, autoreset):
    """Observations, rewards, dones, the final observation and TimeLimit.truncated of finished
    episodes, and the env's info, equal DummyVecEnv's over several autoresets, through VecNormalize
    (also its normalised terminal_observation): over gymnasium's SyncVectorEnv (both autoreset
    modes the adapter takes) and over the native batched env."""
    actions = _actions()
    make = lambda: PolicyNavEnv("lmkf", 0, **SHORT)  # noqa: E731
    ref = VecNormalize(DummyVecEnv([make] * N), norm_obs=True, norm_reward=False)
    ours = VecNormalize(SB3VecEnv(make_policy_vector("lmkf", 0, N, mode=mode, autoreset_mode=autoreset, **SHORT)),
                        norm_obs=True, norm_reward=False)
    (obs_a, out_a), (obs_b, out_b) = _run(ref, actions), _run(ours, actions)
    for oa, ob in zip(obs_a, obs_b):
        _assert_obs_equal(oa, ob)
    kinds = set()
    for (ra, da, ia), (rb, db, ib) in zip(out_a, out_b):
        assert rb.dtype == np.float32 and db.dtype == bool
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        for i in range(N):
            assert ia[i]["TimeLimit.truncated"] == ib[i]["TimeLimit.truncated"]
            for key in ("reward_progress", "goal_reached", "collision", "time_limit"):
                assert ia[i][key] == ib[i][key], key
            np.testing.assert_array_equal(ia[i]["true_pose"], ib[i]["true_pose"])
            assert ("terminal_observation" in ia[i]) == ("terminal_observation" in ib[i]) == bool(da[i])
            if da[i]:
                _assert_obs_equal(ia[i]["terminal_observation"], ib[i]["terminal_observation"])
                kinds.add("goal" if ia[i]["goal_reached"] else "time" if ia[i]["TimeLimit.truncated"] else "other")
    assert {"goal", "time"} <= kinds  # both ends happened (and were compared)


def test_the_adapter_refuses_next_step_autoreset_naming_the_modes():
    venv = gym.vector.SyncVectorEnv([lambda: PolicyNavEnv("lmkf", 0, **SHORT)])
    with pytest.raises(ValueError, match="SAME_STEP.*DISABLED.*NEXT_STEP"):
        SB3VecEnv(venv)
    venv.close()


@pytest.mark.parametrize("mode", ["native", "sync"])
def test_the_adapter_reaches_the_sub_envs_attributes_and_reset_infos(mode):
    venv = SB3VecEnv(make_policy_vector("lmkf", 0, 2, mode=mode, **SHORT))
    assert venv.get_attr("v_max") == [3.0, 3.0] and venv.get_attr("estimator_name", indices=[1]) == ["lmkf"]
    assert venv.render_mode is None and venv.env_is_wrapped(gym.Wrapper) == [False, False]
    venv.seed(11)
    venv.reset()
    assert [i["world_seed"] for i in venv.reset_infos] == [PolicyNavEnv("lmkf", 0, **SHORT).reset(seed=s)[1]["world_seed"]
                                                          for s in (11, 12)]
    assert venv.env_method("action", np.array([1.0, 0.0]))[0] == pytest.approx([3.0, 0.0])
    venv.close()


def test_make_policy_vector_rejects_bad_arguments_clearly():
    with pytest.raises(ValueError, match="mode must be one of"):
        make_policy_vector("lmkf", 0, 2, mode="threads")
    with pytest.raises(ValueError, match="num_envs"):
        make_policy_vector("lmkf", 0, 0)
    with pytest.raises(ValueError, match=r"estimator: unknown estimator\(s\) 'kalman'; valid choices: lmkf, .*truth"):
        make_policy_vector("kalman", 0, 2)


def test_vec_monitor_over_the_adapter_counts_episodes_with_the_task_outcome():
    venv = VecMonitor(SB3VecEnv(make_policy_vector("lmkf", 0, N, **SHORT)), info_keywords=("goal_reached", "collision"))
    venv.seed(0)
    venv.reset()
    eps = []
    for a in _actions(2):
        _, _, done, infos = venv.step(a)
        eps += [infos[i]["episode"] for i in np.flatnonzero(done)]
    venv.close()
    assert len(eps) >= N and all({"r", "l", "goal_reached", "collision"} <= set(e) for e in eps)
