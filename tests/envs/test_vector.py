"""The batched env (envs.vector, issue 21 sec. 2): gym.make_vec(..., "vector_entry_point") gives
the same episodes, bit for bit, as gym.make per sub-env; both autoreset modes; vector wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import lmkf_gym.envs  # noqa: F401  (registers the ids)
from lmkf_gym.envs import VECTOR_ENTRY_POINTS
from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
from lmkf_gym.envs.vector import BatchedEnv


def _same(a, b, where):
    if isinstance(a, dict):
        assert set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
        return
    if isinstance(a, tuple):
        assert len(a) == len(b), where
        for j, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{j}]")
        return
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype == object:
        assert a.shape == b.shape, where
        for j, (x, y) in enumerate(zip(a.ravel(), b.ravel())):
            if x is None or y is None:
                assert x is None and y is None, where
            else:
                _same(x, y, f"{where}[{j}]")
        return
    assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype, a.shape, b.shape)
    assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), (where, a, b)


def _actions(space, rng, n):
    """Mostly forward, steering at random: the cars make progress, hit trees, reach goals."""
    lo, hi = space.low.astype(float), space.high.astype(float)
    a = rng.uniform(lo, hi, size=(n,) + lo.shape)
    a[:, 0] = lo[0] + (hi[0] - lo[0]) * rng.uniform(0.55, 1.0, size=n)
    return a.astype(space.dtype)


CASES = [  # (id, kwargs, autoreset mode): each axis at least once, sparingly
    ("LMKF/CarSlamNav-v0", dict(estimator="lmkf", scenario="random", difficulty=0, time_limit_s=12.0),
     AutoresetMode.NEXT_STEP),
    ("LMKF/CarSlamNav-v0", dict(estimator="ekf_compass", scenario="random", difficulty=1, time_limit_s=15.0,
                                landmark_source="lidar"), AutoresetMode.SAME_STEP),
    ("LMKF/CarSlamNav-v0", dict(estimator="unfs", scenario="random", difficulty=2, time_limit_s=10.0,
                                estimator_config={"n_particles": 5}), AutoresetMode.NEXT_STEP),
    ("LMKF/CarSlamNav-v0", dict(estimator="lmkf", scenario="closed_loop", route_length_m=40.0, time_limit_s=14.0,
                                landmark_source="lidar"), AutoresetMode.SAME_STEP),
    ("LMKF/CarNav-v0", dict(scenario="random", difficulty=1, time_limit_s=13.0), AutoresetMode.SAME_STEP),
    ("LMKF/PolicyNav-v0", dict(estimator="lmkf", difficulty=1, time_limit_s=11.0), AutoresetMode.NEXT_STEP),
]


@pytest.mark.parametrize("env_id,kwargs,mode", CASES, ids=[f"{c[0][5:]}-{c[1].get('estimator', 'truth')}-"
                                                            f"{c[1].get('difficulty', c[1].get('scenario'))}-"
                                                            f"{c[1].get('landmark_source', 'oracle')}-{c[2].value}"
                                                            for c in CASES])
def test_sub_env_i_equals_gym_make_reset_with_seed_i_bit_for_bit(env_id, kwargs, mode):
    """600 steps with several autoresets: observations, rewards, terminations, truncations and
    every info entry equal (np.array_equal, NaN = NaN) to a SyncVectorEnv of gym.make envs,
    i.e. to gym.make(id, **kwargs) with reset(seed=s + i) driven with the same actions."""
    n = 2
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                           autoreset_mode=mode, **kwargs)
    assert isinstance(batched, BatchedEnv) and batched.metadata["autoreset_mode"] == mode
    ref = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, **kwargs)] * n, autoreset_mode=mode)
    assert batched.single_observation_space == ref.single_observation_space
    assert batched.single_action_space == ref.single_action_space
    try:
        _same(batched.reset(seed=7), ref.reset(seed=7), "reset")
        rng = np.random.default_rng(0)
        ends = 0
        for k in range(600):
            a = _actions(batched.single_action_space, rng, n)
            got, want = batched.step(a), ref.step(a)
            _same(got, want, f"step {k}")
            assert batched.observation_space.contains(got[0])
            ends += int(np.sum(got[2] | got[3]))
        assert ends >= 2 * n, ends                 # autoresets happened
    finally:
        batched.close()
        ref.close()


@pytest.mark.parametrize("env_id", sorted(VECTOR_ENTRY_POINTS))
def test_make_vec_with_defaults_gives_the_batched_env(env_id):
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    single = gym.make(env_id)
    try:
        assert venv.single_observation_space == single.observation_space
        assert venv.single_action_space == single.action_space
        assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        obs, info = venv.reset(seed=0)
        assert venv.observation_space.contains(obs)
        for _ in range(3):
            obs, r, term, trunc, info = venv.step(venv.action_space.sample())
        assert r.shape == (3,) and term.dtype == np.bool_ and venv.observation_space.contains(obs)
    finally:
        venv.close()
        single.close()


def test_gymnasiums_vector_wrappers_work_on_the_batched_env():
    from gymnasium.wrappers.vector import FlattenObservation, NormalizeObservation, RecordEpisodeStatistics

    venv = gym.make_vec("LMKF/CarNav-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        scenario="random", time_limit_s=3.0)
    venv = NormalizeObservation(FlattenObservation(RecordEpisodeStatistics(venv)))
    obs, _ = venv.reset(seed=0)
    finished = []
    for _ in range(70):
        obs, r, term, trunc, info = venv.step(np.tile([1.5, 0.0], (2, 1)))
        assert np.all(np.isfinite(obs))
        if "episode" in info:
            finished += list(info["episode"]["l"][info["_episode"]])
    assert finished and all(length == 30 for length in finished)
    venv.close()


def test_same_step_autoreset_puts_the_final_observation_in_info():
    venv = gym.make_vec("LMKF/CarNav-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep", time_limit_s=0.5)
    venv.reset(seed=1)
    for k in range(5):
        obs, _, term, trunc, info = venv.step(np.tile([1.0, 0.0], (2, 1)))
    assert np.all(trunc) and info["_final_obs"].all()
    assert info["final_info"]["time_s"].tolist() == [0.5, 0.5] and np.all(info["time_s"] == 0.0)
    assert not np.array_equal(info["final_obs"][0]["speed"], obs["speed"][0])
    venv.close()


def test_bad_batched_arguments_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("LMKF/CarNav-v0", num_envs=0, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec("LMKF/CarNav-v0", num_envs=1, vectorization_mode="vector_entry_point", autoreset_mode="x")
    with pytest.raises(ValueError, match="physics_threads"):
        gym.make_vec("LMKF/CarNav-v0", num_envs=1, vectorization_mode="vector_entry_point", physics_threads=0)


def test_disabled_autoreset_with_a_reset_mask_equals_sync_vector_env():
    """DISABLED autoreset: the caller resets the finished sub-envs with options['reset_mask'];
    the same outputs as SyncVectorEnv of gym.make envs, and a step before the reset is refused."""
    kw = dict(scenario="random", difficulty=0, time_limit_s=2.0)
    n = 3
    batched = gym.make_vec("LMKF/CarNav-v0", num_envs=n, vectorization_mode="vector_entry_point",
                           autoreset_mode="Disabled", **kw)
    ref = gym.vector.SyncVectorEnv([lambda: gym.make("LMKF/CarNav-v0", **kw)] * n,
                                   autoreset_mode=AutoresetMode.DISABLED)
    try:
        _same(batched.reset(seed=3), ref.reset(seed=3), "reset")
        rng = np.random.default_rng(1)
        resets = 0
        for k in range(60):
            a = _actions(batched.single_action_space, rng, n)
            got, want = batched.step(a), ref.step(a)
            _same(got, want, f"step {k}")
            done = got[2] | got[3]
            if done.any():
                if resets == 0:
                    with pytest.raises(ValueError, match="reset them first"):
                        batched.step(a)
                _same(batched.reset(options={"reset_mask": done}), ref.reset(options={"reset_mask": done}),
                      f"reset {k}")
                resets += 1
        assert resets >= 2
    finally:
        batched.close()
        ref.close()


def test_each_step_returns_fresh_arrays_shared_with_no_sub_env_or_earlier_step():
    """The batch is built anew each step (NOTES.md: a reused batch breaks SAME_STEP): no
    observation key or info array shares memory with the step before, another key, or the
    sub-envs' own observations, so a caller may keep or modify what a step returned."""
    venv = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        scenario="random", difficulty=0)
    try:
        prev, _ = venv.reset(seed=0)
        for _ in range(3):
            obs, _, _, _, info = venv.step(np.tile([1.5, 0.0], (2, 1)))
            arrays = list(obs.values()) + [v for v in info.values() if isinstance(v, np.ndarray)]
            arrays += list(prev.values()) + [v for o in venv.unwrapped._env_obs for v in o.values()]
            for i, a in enumerate(arrays):
                for b in arrays[i + 1:]:
                    assert not np.shares_memory(a, b)
            prev = obs
    finally:
        venv.close()


def _row(x, i):
    """Sub-env i's part of a vector env's output (obs, rewards, ..., infos) as a batch of one:
    arrays sliced to [i:i+1], info keys whose ``_key`` mask is False at i dropped."""
    if isinstance(x, tuple):
        return tuple(_row(v, i) for v in x)
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            if k.startswith("_") and k[1:] in x:
                continue
            mask = x.get(f"_{k}")
            if mask is not None:
                if not mask[i]:
                    continue
                out[f"_{k}"] = mask[i:i + 1]
            out[k] = _row(v, i)
        return out
    return x[i:i + 1]


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=lambda m: m.value)
def test_two_threads_give_each_sub_env_as_if_alone(mode):
    """physics_threads=2 at N = 5 (whole sub-env steps on both threads), 70 steps
    with autoresets: sub-env i's row of every output equals, bit for bit, what gym.make with
    reset(seed=11 + i) gives when run ALONE, all its steps before the next sub-env's first: so
    no two sub-envs share state that changes a number, and each row is its own sub-env's,
    whatever the threads' timing."""
    env_id, n, steps = "LMKF/CarSlamNav-v0", 5, 70
    kw = dict(estimator="lmkf", scenario="random", difficulty=0, time_limit_s=3.0)
    rng = np.random.default_rng(3)
    venv = BatchedEnv([lambda: CarSlamNavEnv(**kw)] * n, autoreset_mode=mode, physics_threads=2)
    assert venv._n_threads == 2
    acts = [_actions(venv.single_action_space, rng, n) for _ in range(steps)]
    alone = []
    for i in range(n):                   # sub-env i alone: a vector env of one gym.make env
        ref = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, **kw)], autoreset_mode=mode)
        alone.append([_row(ref.reset(seed=11 + i), 0)] + [_row(ref.step(a[i:i + 1]), 0) for a in acts])
        ref.close()
    try:
        outs = [venv.reset(seed=11)] + [venv.step(a) for a in acts]
        ends = 0
        for k, out in enumerate(outs):
            for i in range(n):
                _same(_row(out, i), alone[i][k], f"step {k - 1} sub-env {i}")
            if k:
                ends += int(np.sum(out[2] | out[3]))
        assert ends >= 2 * n, ends
    finally:
        venv.close()


def test_a_bad_action_is_refused_before_any_sub_env_steps():
    """Bad actions of sub-envs 2 (speed NaN) and 3 (steering inf), two threads: sub-env 2's
    error every time, no sub-env advanced; the next step with good actions goes on."""
    venv = gym.make_vec("LMKF/CarNav-v0", num_envs=4, vectorization_mode="vector_entry_point", physics_threads=2)
    try:
        venv.reset(seed=0)
        good = np.tile([1.0, 0.0], (4, 1))
        bad = good.copy()
        bad[2, 0], bad[3, 1] = np.nan, np.inf
        for _ in range(5):
            with pytest.raises(ValueError, match=r"action\[0\] \(speed\) must be finite"):
                venv.step(bad)
            assert venv.unwrapped._elapsed.tolist() == [0, 0, 0, 0]
        _, _, _, _, info = venv.step(good)
        assert venv.unwrapped._elapsed.tolist() == [1, 1, 1, 1] and np.all(info["time_s"] > 0)
    finally:
        venv.close()


class _FailingPhysics(CarNavEnv):
    """A CarNav env whose physics raises on the 2nd step when ``fail`` is set."""

    def __init__(self, fail, **kw):
        super().__init__(**kw)
        self.fail, self.calls = fail, 0

    def step_physics(self):
        self.calls += 1
        if self.fail and self.calls == 2:
            raise RuntimeError(f"physics of {self.fail}")
        return super().step_physics()


def test_an_exception_in_the_physics_is_raised_for_the_lowest_index_after_every_car_stepped():
    """Sub-envs 1 and 3 of 6 raise in their 2nd physics step, on whichever thread runs it:
    sub-env 1's error every time, and only after every car's physics of that step ran."""
    for _ in range(4):
        venv = BatchedEnv([lambda i=i: _FailingPhysics({1: "one", 3: "three"}.get(i)) for i in range(6)],
                          physics_threads=2)
        try:
            venv.reset(seed=0)
            venv.step(np.tile([1.0, 0.0], (6, 1)))
            with pytest.raises(RuntimeError, match="physics of one"):
                venv.step(np.tile([1.0, 0.0], (6, 1)))
            assert [e.calls for e in venv.envs] == [2] * 6
        finally:
            venv.close()
