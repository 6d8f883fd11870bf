"""``lmkf-gym bench env``: CarSlamNav steps/s per estimator next to the raw CarSensors env.

Both are timed in the same process, interleaved, on ``closed_loop`` from the start pose, with
Bailey's waypoint follower driving (on the true pose for the raw env, on the estimate for
CarSlamNav, with a 5 m lookahead), so both see the same physics, sensing and landmark density.
An episode that ends inside the timed steps (a crash) is reset and the timing goes on. Each env is timed
``--repeats`` times for ``--steps`` control steps after ``--warmup`` steps; the best rate of
the repeats is reported (the least disturbed by other processes on a shared machine). Each
estimator's round follows a raw-env round of its own, and the ratio to raw is the median of
these paired ratios, so a change of the machine's speed during the run (a shared host) does
not enter it the way the best raw rate of the whole run would.
Target: with LMKF the wrapper keeps >= 50 % of the raw env's rate. ``--cpu-time`` counts the
process's CPU time instead of wall time (on a shared machine, what a free core would give).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.bench.checks import Check
from lmkf_gym.experiments.bench import batched_env
from lmkf_gym.experiments.bench.rates import follow_vector, measure_ppo, rate
from lmkf_gym.experiments.cli.args import estimator_list, nonnegative_int, positive_int
from lmkf_gym.lmkf.noise import NoiseConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--estimators", type=estimator_list, default=",".join(lmkf.slam_estimators()),
                        help="comma-separated names of lmkf.ESTIMATORS (default: every one that builds a map)")
    parser.add_argument("--scenario", choices=("closed_loop", "open_loop"), default="closed_loop")
    parser.add_argument("--steps", type=positive_int, default=2000, help="timed control steps per repeat")
    parser.add_argument("--warmup", type=positive_int, default=200, help="untimed steps first")
    parser.add_argument("--repeats", type=positive_int, default=5,
                        help="timed repeats (best rate kept, median paired ratio)")
    parser.add_argument("--speed", type=float, default=3.0, help="commanded speed (m/s)")
    parser.add_argument("--random-worlds", action="store_true",
                        help="instead: the random-world SLAM env (lmkf) alone, in 1 and 2 envs (sync/async "
                             "make_vec, SB3 SubprocVecEnv), and the reset cost into a new world")
    parser.add_argument("--difficulty", type=int, choices=(0, 1, 2), default=1,
                        help="--random-worlds: the level of the worlds")
    parser.add_argument("--cpu-time", action="store_true",
                        help="closed-loop rates in CPU time of the process (time.process_time: what a free "
                             "core would give, on a loaded machine) instead of wall time; --random-worlds "
                             "always reports both")
    parser.add_argument("--ppo-steps", type=nonnegative_int, default=8192,
                        help="--random-worlds: also time a PPO training of this many env steps (collection and "
                             "updates, 2 workers; 0: skip; needs the rl extra)")
    parser.add_argument("--batched", action="store_true",
                        help="instead: the batched env at N = 1, 4, 16, 64 against one env (lmkf, level 1), the "
                             "physics ceiling (mujoco.rollout), PPO end to end with today's recipe and batched, RSS "
                             "at N = 64, and the ratios against issue 21's targets (experiments.bench.batched_env; "
                             "--steps, --repeats and --ppo-steps apply)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def measure(estimators, scenario="closed_loop", steps=2000, warmup=200, repeats=3, speed=3.0,
            clock=time.perf_counter) -> dict:
    """Best-of-``repeats`` steps/s of the raw env and of CarSlamNav per estimator (``clock``:
    ``time.process_time`` for CPU time)."""
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    import lmkf_gym.models as models
    from lmkf_gym.agents import EstimateFollower, WaypointFollower
    from lmkf_gym.envs.car_nav import CarSlamNavEnv
    from lmkf_gym.envs.car_sensors import CarSensorsEnv

    waypoints = models.load_scenario(scenario).waypoints
    noise = NoiseConfig()

    def raw():
        f = WaypointFollower(waypoints, speed)
        return (lambda: CarSensorsEnv(scenario, noise)), (lambda obs, info: f.act(info["true_pose"], 0.1)), f

    def slam(name):
        f = EstimateFollower(speed)
        return (lambda: CarSlamNavEnv(name, scenario, noise, at_waypoint_m=5.0, at_goal_m=1.0)), \
            (lambda obs, info: f.act(obs, 0.1)), f

    raw_best = 0.0
    best = {n: 0.0 for n in estimators}
    pairs = {n: [] for n in estimators}
    for _ in range(repeats):
        for name in estimators:  # a raw round right before each estimator's round: a pair
            make, act, driver = raw()
            r_raw = rate(make, act, steps, warmup, driver.reset, clock=clock)
            make, act, driver = slam(name)
            r_slam = rate(make, act, steps, warmup, driver.reset, clock=clock)
            raw_best, best[name] = max(raw_best, r_raw), max(best[name], r_slam)
            pairs[name].append(r_slam / r_raw)
    out = {"raw_steps_per_s": raw_best, "slam_steps_per_s": best}
    out["ratio_to_raw"] = {n: float(np.median(v)) for n, v in pairs.items()}
    out["ratio_range"] = {n: (float(min(v)), float(max(v))) for n, v in pairs.items()}
    out["lmkf_ratio_to_raw"] = out["ratio_to_raw"].get("lmkf")
    out["config"] = {"scenario": scenario, "steps": steps, "warmup": warmup, "repeats": repeats,
                     "speed_mps": speed, "control_period_s": noise.control_period_s,
                     "clock": "cpu" if clock is time.process_time else "wall"}
    return out


# -- random worlds ---------------------------------------------------------------------------
def measure_random_worlds(difficulty=1, steps=2000, repeats=3, n_resets=40) -> dict:
    """Steps/s of ``LMKF/CarSlamNav-v0`` (lmkf) on random worlds: one env next to the raw
    CarSensors env on the same worlds (paired rounds; also, in CPU time, the policy env
    :class:`envs.policy_nav.PolicyNavEnv` with the same follower against that raw
    round, and CarSlamNav against ``LMKF/CarNav-v0`` on the truth: the estimator's own cost),
    gymnasium's sync and async vector envs
    (shared memory) and SB3's SubprocVecEnv with 1 and 2 envs; the reset cost into a new world
    (the tree pool moved) next to building the env for that world from XML."""
    # deferred: loads gymnasium, kept out of the command's parser
    import gymnasium as gym

    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    import lmkf_gym.envs as envs  # noqa: F401  (registers the ids)
    from lmkf_gym.agents import EstimateFollower, WaypointFollower
    from lmkf_gym.envs.car_nav import CarNavEnv, CarSlamNavEnv
    from lmkf_gym.envs.car_sensors import CarSensorsEnv
    from lmkf_gym.envs.policy_nav import PolicyNavEnv

    kw = dict(scenario="random", difficulty=difficulty)
    state = {}

    def raw_act(obs, info):
        env = state["raw"]
        if state.get("raw_world") != env.world_seed:  # a new world: a follower for its route
            state["raw_world"] = env.world_seed
            state["raw_f"] = WaypointFollower(env.scenario.waypoints, 2.0)
        return state["raw_f"].act(info["true_pose"], 0.1)

    def make_raw():
        state["raw"] = CarSensorsEnv(**kw)
        state.pop("raw_world", None)
        return state["raw"]

    def policy_rate():
        f = EstimateFollower(2.0)
        pol = {}

        def make():
            pol["env"] = PolicyNavEnv("lmkf", difficulty)
            return pol["env"]

        def act(obs, info):  # the follower on the inner env's waypoint, as a policy action in [-1, 1]^2
            env = pol["env"]
            v, G = f.act(env.inner_obs, 0.1).tolist()
            return np.array([2.0 * v / env.v_max - 1.0, G / env.g_max])
        return rate(make, act, steps, 50, f.reset, clock=time.process_time)

    out = {"difficulty": difficulty, "steps": steps, "repeats": repeats}
    pairs, cpu_pairs, policy_cpu_pairs, nav_cpu_pairs, raw_best, slam_best = [], [], [], [], 0.0, 0.0
    for _ in range(repeats):
        rates = {}
        for clock in (time.perf_counter, time.process_time):
            r_raw = rate(make_raw, raw_act, steps, 50, clock=clock)
            f = EstimateFollower(2.0)
            r_slam = rate(lambda: CarSlamNavEnv("lmkf", **kw), lambda obs, info: f.act(obs, 0.1), steps, 50,
                           f.reset, clock=clock)
            rates[clock] = (r_raw, r_slam)
        (r_raw, r_slam), (c_raw, c_slam) = rates[time.perf_counter], rates[time.process_time]
        pairs.append(r_slam / r_raw)
        cpu_pairs.append(c_slam / c_raw)
        policy_cpu_pairs.append(policy_rate() / c_raw)  # against the raw round of the CPU-time pair
        f = EstimateFollower(2.0)  # the same task on the truth: what the estimator itself costs
        c_nav = rate(lambda: CarNavEnv(**kw), lambda obs, info: f.act(obs, 0.1), steps, 50, f.reset,
                      clock=time.process_time)
        nav_cpu_pairs.append(c_slam / c_nav)
        raw_best, slam_best = max(raw_best, r_raw), max(slam_best, r_slam)
    out.update(raw_steps_per_s=raw_best, slam_steps_per_s=slam_best, slam_ratio_to_raw=float(np.median(pairs)),
               slam_cpu_ratio_to_raw=float(np.median(cpu_pairs)),
               policy_cpu_ratio_to_raw=float(np.median(policy_cpu_pairs)),
               slam_cpu_ratio_to_nav_truth=float(np.median(nav_cpu_pairs)))

    vec = {}
    for mode in ("sync", "async"):
        for n in (1, 2):
            best = 0.0
            for _ in range(repeats):
                # copy=False: the follower reads the batch at once (a PPO buffer copies it anyway)
                venv = gym.make_vec("LMKF/CarSlamNav-v0", num_envs=n, vectorization_mode=mode,
                                    vector_kwargs={"copy": False}, **kw)
                try:
                    best = max(best, follow_vector(venv, n, steps))
                finally:
                    venv.close()
            vec[f"{mode}_{n}"] = best
    try:
        # optional extra: stable_baselines3 (lmkf-gym[rl])
        from stable_baselines3.common.vec_env import SubprocVecEnv

        def factory():
            return gym.make("lmkf_gym.envs:LMKF/CarSlamNav-v0", **kw)  # workers import envs

        for n in (1, 2):
            best = 0.0
            for _ in range(repeats):
                venv = SubprocVecEnv([factory] * n)
                venv.seed(0)
                try:
                    best = max(best, follow_vector(venv, n, steps, autoreset_next_step=False))
                finally:
                    venv.close()
            vec[f"sb3_subproc_{n}"] = best
    except ImportError:
        pass
    out["vector_steps_per_s"] = vec
    out["async_2_over_single"] = vec["async_2"] / slam_best
    out["async_ceiling"] = _async_ceiling(1.0 / slam_best, kw, steps, repeats)

    env = CarSlamNavEnv("lmkf", **kw)
    raw = CarSensorsEnv(**kw)
    env.reset(seed=0)
    raw.reset(seed=0)
    t_slam, t_raw, t_xml, cpu_slam = [], [], [], []
    for i in range(n_resets):
        t0, c0 = time.perf_counter(), time.process_time()
        env.reset(seed=1000 + i)
        t_slam.append(time.perf_counter() - t0)
        cpu_slam.append(time.process_time() - c0)  # CPU time: what a free core would take
        t0 = time.perf_counter()
        raw.reset(seed=1000 + i)
        t_raw.append(time.perf_counter() - t0)
        if i < 10:  # the old way: compile the world's model from XML
            sc = env.scenario
            t0 = time.perf_counter()
            fresh = CarSlamNavEnv("lmkf", sc, env.noise, max_speed_mps=env.max_speed_mps)
            fresh.reset(seed=i)
            t_xml.append(time.perf_counter() - t0)
    out["reset_ms"] = {"slam_median": 1e3 * float(np.median(t_slam)), "slam_max": 1e3 * float(np.max(t_slam)),
                       "slam_cpu_median": 1e3 * float(np.median(cpu_slam)),
                       "raw_median": 1e3 * float(np.median(t_raw)),
                       "rebuild_from_xml_median": 1e3 * float(np.median(t_xml))}
    return out


def _async_ceiling(step_s, kw, steps, repeats) -> dict:
    """The async vector env on a stand-in env that spins for one SLAM env step's time
    (:mod:`experiments.bench.vector_ceiling`): alone (the protocol's ceiling) and returning
    a recorded observation and info of CarSlamNav (what the env's own I/O adds)."""
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.car_nav import CarSlamNavEnv
    from lmkf_gym.experiments.bench import vector_ceiling

    env = CarSlamNavEnv("lmkf", **kw)
    try:
        env.reset(seed=0)
        obs, _, _, _, info = env.step(np.zeros(2))
        return vector_ceiling.measure(step_s, env.observation_space, obs, info, steps, repeats)
    finally:
        env.close()


def _main_random_worlds(args) -> int:
    res = measure_random_worlds(args.difficulty, args.steps, args.repeats)
    res["ppo"] = measure_ppo(args.difficulty, args.ppo_steps) if args.ppo_steps else None
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"bench env --random-worlds: difficulty {res['difficulty']}, lmkf, follower at 2 m/s, "
          f"{res['steps']} env steps x {res['repeats']} repeats (best)")
    print(f"  {'env':<34}{'steps/s':>10}{'vs 1 env':>10}")
    print(f"  {'CarSensors (raw), 1 env':<34}{res['raw_steps_per_s']:>10.0f}")
    print(f"  {'CarSlamNav, 1 env':<34}{res['slam_steps_per_s']:>10.0f}{1.0:>10.2f}"
          f"   {100 * res['slam_ratio_to_raw']:.0f} % of raw (median of paired rounds; target >= 60 %; "
          f"in CPU time {100 * res['slam_cpu_ratio_to_raw']:.0f} %)")
    print(f"  {'PolicyNavEnv (lmkf), 1 env':<34}{'':>10}{'':>10}   {100 * res['policy_cpu_ratio_to_raw']:.0f} % "
          f"of raw in CPU time (median of paired rounds; target >= 60 %)")
    print(f"  {'CarSlamNav vs CarNav on the truth':<34}{'':>10}{'':>10}   "
          f"{100 * res['slam_cpu_ratio_to_nav_truth']:.0f} % in CPU time (the same task and follower "
          f"without the estimator)")
    for key, sps in res["vector_steps_per_s"].items():
        print(f"  {key:<34}{sps:>10.0f}{sps / res['slam_steps_per_s']:>10.2f}")
    ok = "meets" if res["async_2_over_single"] >= 1.6 else "MISSES"
    print(f"  async vector env, 2 envs: {res['async_2_over_single']:.2f}x one env ({ok} the 1.6x target)")
    c = res["async_ceiling"]
    print(f"  the same async vector env on a stand-in env spinning {c['step_us']:.0f} us a step (one CarSlamNav "
          f"step): 2 envs {c['protocol']['async_2_over_single']:.2f}x one (the protocol's ceiling here), "
          f"{c['with_env_io']['async_2_over_single']:.2f}x with CarSlamNav's observation and info")
    print(f"  the protocol's own cost: {c['protocol_cost_us']:.0f} us a step of 2 async envs that do nothing; "
          f"2 envs >= 1.6x one needs an env step >= 4 x that = {c['step_needed_for_1_6x_us']:.0f} us "
          f"(CarSlamNav: {c['step_us']:.0f} us)")
    ppo = res["ppo"]
    if ppo is not None:
        print(f"  PPO end to end ({ppo['envs']} SubprocVecEnv workers, {ppo['timesteps']} steps, collection + "
              f"updates): {ppo['steps_per_s']:.0f} env steps/s wall, {ppo['steps_per_cpu_s']:.0f} per CPU-second")
    elif args.ppo_steps:
        print("  PPO end to end: skipped (needs the rl extra)")
    r = res["reset_ms"]
    print(f"  reset into a new world: {r['slam_median']:.1f} ms median wall, {r['slam_cpu_median']:.1f} ms CPU "
          f"(max {r['slam_max']:.1f}; raw env "
          f"{r['raw_median']:.1f} ms; building the env from XML instead {r['rebuild_from_xml_median']:.1f} ms); "
          f"target <= 20 ms")
    return 0


def checks(res: dict) -> list[Check]:
    """The default run's target: CarSlamNav with LMKF against the raw CarSensors env."""
    return [Check("env", "CarSlamNav with LMKF vs raw CarSensors, steps/s", res["lmkf_ratio_to_raw"], 0.5)]


def main(args) -> int:
    if getattr(args, "batched", False):
        return batched_env.main(args)
    if getattr(args, "random_worlds", False):
        return _main_random_worlds(args)
    estimators = args.estimators if isinstance(args.estimators, list) else args.estimators.split(",")
    res = measure(estimators, args.scenario, args.steps, args.warmup, args.repeats, args.speed,
                  clock=time.process_time if args.cpu_time else time.perf_counter)
    if args.json:  # exactly the keys
        print(json.dumps({k: res[k] for k in ("raw_steps_per_s", "slam_steps_per_s", "lmkf_ratio_to_raw")}))
        return 0
    dt = res["config"]["control_period_s"]
    print(f"bench env: {args.scenario}, {args.steps} steps x {args.repeats} repeats (best), v = {args.speed} m/s, "
          f"{'CPU' if res['config']['clock'] == 'cpu' else 'wall'} time")
    print(f"  {'env':<24}{'steps/s':>10}{'x real time':>13}{'vs raw':>9}  (paired ratios: median, range)")
    print(f"  {'CarSensors (raw)':<24}{res['raw_steps_per_s']:>10.0f}{res['raw_steps_per_s'] * dt:>13.0f}{1.0:>9.2f}")
    for name, sps in res["slam_steps_per_s"].items():
        lo, hi = res["ratio_range"][name]
        print(f"  {'CarSlamNav ' + name:<24}{sps:>10.0f}{sps * dt:>13.0f}{res['ratio_to_raw'][name]:>9.2f}"
              f"  {lo:.2f}-{hi:.2f}")
    if res["lmkf_ratio_to_raw"] is not None:
        ok = "meets" if res["lmkf_ratio_to_raw"] >= 0.5 else "MISSES"
        print(f"  LMKF wrapper keeps {100 * res['lmkf_ratio_to_raw']:.0f} % of the raw rate ({ok} the 50 % target)")
    return 0
