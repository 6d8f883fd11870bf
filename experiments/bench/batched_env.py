"""``lmkf-gym bench env --batched``: the batched env against one env, the physics ceiling and PPO.

One run prints, side by side (issue 21 sec. 4; every rate in env steps per wall second, best of
``--repeats`` rounds, the rounds of all rows interleaved so that a change of the shared
machine's load hits every row alike):

* **one env**: ``CarSlamNavEnv("lmkf", scenario="random", difficulty=1)`` driven by
  :class:`agents.EstimateFollower` on its estimate (2 m/s), resets included;
* **batched env** at N = 1, 4, 16, 64: ``gym.make_vec("LMKF/CarSlamNav-v0", num_envs=N,
  vectorization_mode="vector_entry_point", ...)`` with the same kwargs, one follower per sub-env;
  printed as *not available* while that id registers no ``vector_entry_point`` (nothing else is
  put in its place). Beside it the same batched env with ``physics_threads=1`` (every sub-env
  stepped in this thread: what the two threads gain) and, for reference, gymnasium's
  ``SyncVectorEnv`` of N single envs (a Python loop: what batching has to beat);
* **physics ceiling** at the same N: the N cars of N level-1 worlds (the same pooled models the
  envs step) advanced by ``mujoco.rollout.Rollout(nthread=2)`` one control period (10 MuJoCo
  steps) per call with fixed controls (2 m/s, 0.15 rad: circles of about 17 m radius, inside the
  forest), the state carried from call to call: no sensors, no estimator, no Python per car.
  Beside it the same cars stepped by a Python loop of ``mj_step``;
* **PPO end to end** (``experiments.navigation.train.train`` on level-1 worlds, lmkf, seed 0,
  ``--ppo-steps`` env steps) with today's recipe (``--vec subproc``, 2 workers, the default
  hyperparameters) and with the batched env (``--vec batched``, 16 sub-envs, the batched
  recipe), each split into collecting rollouts and the PPO update;
* **RSS** of a fresh process after the imports, after building the batched env at N = 64 and
  after stepping it;
* every rate also per CPU-second of this process (all its threads; PPO: with its workers): on
  a shared machine the wall-clock rates follow the other jobs' load, CPU time says what a row
  costs;
* the **ratios** against the targets: batched N = 16 >= 3x one env (stretch 4x) and >= 60 % of
  the ceiling at N = 16; PPO batched >= 6x today's recipe (stretch 8x).
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import time

import numpy as np

from lmkf_gym.experiments.bench.rates import follow_vector, measure_ppo
from lmkf_gym.experiments.navigation.train import BATCHED_ENVS

NS = (1, 4, 16, 64)
DIFFICULTY = 1
CEILING_CONTROLS = (2.0, 0.15)  # rear speed (m/s) and steering (rad) held by every car
TARGETS = dict(batched_over_single=3.0, batched_over_single_stretch=4.0, batched_over_ceiling=0.6,
               ppo_speedup=6.0, ppo_speedup_stretch=8.0)


def _kw():
    return dict(scenario="random", difficulty=DIFFICULTY)


def rss_mib() -> float:
    """This process's resident set (MiB, ``/proc/self/statm``)."""
    gc.collect()
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def single_rate(steps: int) -> tuple[float, float]:
    """Env steps per wall second and per CPU second of this process of one CarSlamNav env (lmkf,
    level 1) driven by the follower (after 50 untimed steps; a finished episode is reset, timed)."""
    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.agents import EstimateFollower
    from lmkf_gym.envs.car_nav import CarSlamNavEnv

    f = EstimateFollower(2.0)
    env = CarSlamNavEnv("lmkf", **_kw())
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(50):
            obs, *_ = env.step(f.act(obs, 0.1))
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(f.act(obs, 0.1))
            if term or trunc:
                f.reset()
                obs, _ = env.reset()
        return steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)
    finally:
        env.close()


def native_available() -> bool:
    # deferred: loads gymnasium, kept out of the command's parser
    import gymnasium as gym

    import lmkf_gym.envs  # noqa: F401  (registers the ids)

    return gym.spec("LMKF/CarSlamNav-v0").vector_entry_point is not None


def make_vector(n: int, mode: str):
    """``n`` CarSlamNav (lmkf, level 1) sub-envs: the native batched env (``native``: its default
    2 threads; ``native1``: ``physics_threads=1``) or SyncVectorEnv (``sync``)."""
    # deferred: loads gymnasium, kept out of the command's parser
    import gymnasium as gym

    import lmkf_gym.envs  # noqa: F401

    if mode in ("native", "native1"):
        threads = {"physics_threads": 1} if mode == "native1" else {}
        return gym.make_vec("LMKF/CarSlamNav-v0", num_envs=n, vectorization_mode="vector_entry_point",
                            estimator="lmkf", **threads, **_kw())
    if mode != "sync":
        raise ValueError(f"mode must be 'native', 'native1' or 'sync', got {mode!r}")
    return gym.make_vec("LMKF/CarSlamNav-v0", num_envs=n, vectorization_mode="sync", vector_kwargs={"copy": False},
                        estimator="lmkf", **_kw())


def vector_rate(venv, n: int, steps: int) -> tuple[float, float]:
    """Env steps per wall second and per CPU second of this process (all its threads) of a
    vector env driven by one follower per sub-env (``steps`` env steps in all, after one untimed
    step per sub-env)."""
    follow_vector(venv, n, n)  # warm: the first step of each sub-env
    c0 = time.process_time()
    wall = follow_vector(venv, n, max(n, steps))
    return wall, n * max(1, max(n, steps) // n) / (time.process_time() - c0)


def _ceiling_cars(n: int):
    """``n`` cars in ``n`` level-1 worlds (train seeds 0..n-1): their pooled models, data and
    fixed controls."""
    # deferred: loads gymnasium, mujoco, kept out of the command's parser
    from lmkf_gym.envs.car_sensors import CarSensorsEnv

    envs = []
    for i in range(n):
        env = CarSensorsEnv(**_kw())
        env.reset(seed=i)
        env.physics.set_controls(*CEILING_CONTROLS)
        envs.append(env)
    return envs


def ceiling_rates(n: int, steps: int, repeats: int = 1) -> dict:
    """Control steps/s of ``n`` cars stepped by ``mujoco.rollout`` (the ceiling) and by a Python
    loop of ``mj_step`` (module docstring); ``steps`` control steps in all."""
    # deferred: loads mujoco, kept out of the command's parser
    import mujoco
    from mujoco import rollout

    envs = _ceiling_cars(n)
    models = [e.physics.model for e in envs]
    datas = [e.physics.data for e in envs]
    sub = envs[0]._substeps
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(models[0], spec)
    state0 = np.empty((n, nstate))
    for i, (m, d) in enumerate(zip(models, datas)):
        mujoco.mj_getState(m, d, state0[i], spec)
    control = np.repeat(np.stack([d.ctrl.copy() for d in datas])[:, None, :], sub, axis=1)
    periods = max(1, steps // n)
    best_roll, best_loop, cpu_roll, cpu_loop = 0.0, 0.0, 0.0, 0.0
    root = int(models[0].jnt_qposadr[mujoco.mj_name2id(models[0], mujoco.mjtObj.mjOBJ_JOINT, "root")])
    xy = slice(1 + root, 3 + root)  # the car's x, y in a FULLPHYSICS state (time, qpos, qvel, ...)
    with rollout.Rollout(nthread=2) as r:
        thread_data = [mujoco.MjData(models[0]) for _ in range(2)]
        out_state = np.empty((n, sub, nstate))
        out_sensor = np.empty((n, sub, models[0].nsensordata))
        for _ in range(repeats):
            state = state0.copy()
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(periods):
                r.rollout(models, thread_data, state, control, nstep=sub, state=out_state, sensordata=out_sensor)
                state[:] = out_state[:, -1]
            best_roll = max(best_roll, n * periods / (time.perf_counter() - t0))
            cpu_roll = max(cpu_roll, n * periods / (time.process_time() - c0))
            for m, d, s in zip(models, datas, state0):
                mujoco.mj_setState(m, d, s, spec)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(periods):
                for m, d in zip(models, datas):
                    mujoco.mj_step(m, d, nstep=sub)
            best_loop = max(best_loop, n * periods / (time.perf_counter() - t0))
            cpu_loop = max(cpu_loop, n * periods / (time.process_time() - c0))
    # the same physical work both ways: how far the cars moved, and how far apart the two ends are
    xy_roll, xy0 = state[:, xy], state0[:, xy]
    xy_loop = np.stack([d.qpos[root:root + 2] for d in datas])
    moved = float(np.mean(np.linalg.norm(xy_roll - xy0, axis=1)))
    apart = float(np.max(np.linalg.norm(xy_roll - xy_loop, axis=1)))
    for e in envs:
        e.close()
    return {"rollout": best_roll, "mj_step_loop": best_loop, "rollout_cpu": cpu_roll, "mj_step_loop_cpu": cpu_loop,
            "moved_m": moved, "rollout_vs_loop_m": apart}


def measure(steps: int = 2000, repeats: int = 2, ns=NS, ppo_steps: int = 8192, rss_steps: int = 2000,
            rss_n: int = 64) -> dict:
    """Every row of the module docstring (``ppo_steps=0`` skips PPO; RSS at ``rss_n`` sub-envs)."""
    native = native_available()
    out = {"difficulty": DIFFICULTY, "steps": steps, "repeats": repeats, "native_available": native,
           "cpu_count": os.cpu_count(), "load_avg_start": os.getloadavg()[0]}
    rows = ("single", "batched", "serial", "sync", "ceiling", "loop")
    wall = {r: {} for r in rows}  # row -> {N: best steps per wall second}
    cpu = {r: {} for r in rows}   # row -> {N: best steps per CPU second of this process}

    def keep(row, n, rates):
        wall[row][n] = max(wall[row].get(n, 0.0), rates[0])
        cpu[row][n] = max(cpu[row].get(n, 0.0), rates[1])

    vecs = {}
    try:
        for n in ns:
            if native:
                vecs[("native", n)] = make_vector(n, "native")
                vecs[("native1", n)] = make_vector(n, "native1")
            if n <= 16:
                vecs[("sync", n)] = make_vector(n, "sync")
        for _ in range(repeats):  # interleaved rounds: every row sees the same machine
            keep("single", 1, single_rate(steps))
            for n in ns:
                if native:
                    keep("batched", n, vector_rate(vecs[("native", n)], n, steps))
                    keep("serial", n, vector_rate(vecs[("native1", n)], n, steps))
                if ("sync", n) in vecs:
                    keep("sync", n, vector_rate(vecs[("sync", n)], n, steps))
                c = ceiling_rates(n, steps)
                keep("ceiling", n, (c["rollout"], c["rollout_cpu"]))
                keep("loop", n, (c["mj_step_loop"], c["mj_step_loop_cpu"]))
    finally:
        for v in vecs.values():
            v.close()
    single = wall["single"][1]
    out.update(single_steps_per_s=single, batched_steps_per_s=wall["batched"] if native else None,
               batched_1thread_steps_per_s=wall["serial"] if native else None,
               sync_vector_steps_per_s=wall["sync"], ceiling_steps_per_s=wall["ceiling"],
               mj_step_loop_steps_per_s=wall["loop"],
               cpu_steps_per_s={"single": cpu["single"][1], "batched": cpu["batched"] if native else None,
                                "batched_1thread": cpu["serial"] if native else None,
                                "sync": cpu["sync"], "ceiling": cpu["ceiling"], "loop": cpu["loop"]})
    if native and 16 in wall["batched"]:
        out["batched16_over_single"] = wall["batched"][16] / single
        out["batched16_over_ceiling"] = wall["batched"][16] / wall["ceiling"][16]
        out["cpu_batched16_over_single"] = cpu["batched"][16] / cpu["single"][1]
        out["cpu_batched16_over_ceiling"] = cpu["batched"][16] / cpu["ceiling"][16]
        out["batched16_over_1thread"] = wall["batched"][16] / wall["serial"][16]
    out["rss_mib"] = rss_at(rss_n, rss_steps) if native else None
    if ppo_steps:
        out["ppo"] = {"subproc": measure_ppo(DIFFICULTY, ppo_steps, 2, "subproc"),
                      "batched": measure_ppo(DIFFICULTY, ppo_steps, BATCHED_ENVS, "batched")}  # train's default
        sub, bat = out["ppo"]["subproc"], out["ppo"]["batched"]
        if sub and bat:
            out["ppo_speedup"] = bat["steps_per_s"] / sub["steps_per_s"]
            out["cpu_ppo_speedup"] = bat["steps_per_cpu_s"] / sub["steps_per_cpu_s"]
    out["load_avg_end"] = os.getloadavg()[0]
    out["targets"] = TARGETS
    return out


def rss_at(n: int, steps: int) -> dict:
    """RSS (MiB) of a fresh Python process before building the
    native batched env of ``n`` sub-envs (after importing the package), after building it, and
    after ``steps`` env steps (:func:`_rss_child`)."""
    # the child inherits PYTHONPATH, so it imports the lmkf_gym this process runs
    out = subprocess.run([sys.executable, "-m", "lmkf_gym.experiments.bench.batched_env", "rss", str(int(n)),
                          str(int(steps))], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _rss_child(n: int, steps: int) -> dict:
    import lmkf_gym.envs  # noqa: F401

    before = rss_mib()
    venv = make_vector(n, "native")
    try:
        built = rss_mib()
        vector_rate(venv, n, steps)
        stepped = rss_mib()
    finally:
        venv.close()
    return {"n": n, "before": before, "built": built, "stepped": stepped}


def _verdict(value, target, stretch=None) -> str:
    if value is None:
        return "not measured"
    if stretch is not None and value >= stretch:
        return f"meets the stretch {stretch:g}x"
    return ("meets" if value >= target else "MISSES") + f" the {target:g}" + ("x" if target > 1 else "") + " target"


def report(res: dict) -> str:
    """The printed table of :func:`measure`'s result."""
    lines = [f"bench env --batched: CarSlamNav (lmkf, level {res['difficulty']}, random worlds), follower at 2 m/s; "
             f"{res['steps']} env steps a row x {res['repeats']} interleaved rounds (best); "
             f"{res['cpu_count']} CPUs, load average {res['load_avg_start']:.1f} at the start, "
             f"{res['load_avg_end']:.1f} at the end"]
    single = res["single_steps_per_s"]
    c1 = res["cpu_steps_per_s"]["single"]
    lines.append(f"  {'one env':<44}{single:>10.0f} steps/s ({c1:.0f} per CPU-second: the one-thread rows ran at "
                 f"{single / c1:.2f} of a core, 1.00 on a free one)")
    if not res["native_available"]:
        lines.append("  batched env: NOT AVAILABLE (LMKF/CarSlamNav-v0 registers no vector_entry_point in this "
                     "checkout); no batched row, ratio or RSS is reported")
    lines.append(f"  {'N':>4}  {'batched':>10}{'vs one':>8}{'vs ceil':>9}  {'1 thread':>9}{'gain':>6}"
                 f"  {'SyncVectorEnv':>14}{'vs one':>8}  {'ceiling':>10}  {'mj_step loop':>13}")
    for n in sorted(res["ceiling_steps_per_s"]):
        b = (res["batched_steps_per_s"] or {}).get(n)
        b1 = (res.get("batched_1thread_steps_per_s") or {}).get(n)
        s = res["sync_vector_steps_per_s"].get(n)
        c, lp = res["ceiling_steps_per_s"][n], res["mj_step_loop_steps_per_s"][n]
        bcol = f"{b:>10.0f}{b / single:>8.2f}{b / c:>9.2f}" if b else f"{'n/a':>10}{'':>8}{'':>9}"
        tcol = f"{b1:>9.0f}{b / b1:>6.2f}" if b and b1 else f"{'n/a':>9}{'':>6}"
        scol = f"{s:>14.0f}{s / single:>8.2f}" if s else f"{'-':>14}{'':>8}"
        lines.append(f"  {n:>4}  {bcol}  {tcol}  {scol}  {c:>10.0f}  {lp:>13.0f}")
    lines.append("  (steps/s = env steps, or car control steps for the ceiling, per wall second; batched: its "
                 "default 2 threads; 1 thread: physics_threads=1, gain = batched over it; ceiling: "
                 "mujoco.rollout, 2 threads, fixed controls, no sensors or estimator)")
    if res.get("batched16_over_single") is not None:
        lines.append(f"  batched N=16: {res['batched16_over_single']:.2f}x one env "
                     f"({_verdict(res['batched16_over_single'], 3.0, 4.0)}), "
                     f"{100 * res['batched16_over_ceiling']:.0f} % of the ceiling "
                     f"({'meets' if res['batched16_over_ceiling'] >= 0.6 else 'MISSES'} the 60 % target); "
                     f"the 2 threads gain {res['batched16_over_1thread']:.2f}x over 1")
    if res.get("cpu_batched16_over_single") is not None:
        c = res["cpu_steps_per_s"]
        lines.append(f"  in CPU time of this process (what the run costs, whatever the load): one env "
                     f"{c['single']:.0f}, batched N=16 {c['batched'][16]:.0f} ({res['cpu_batched16_over_single']:.2f}x; "
                     f"1 thread {c['batched_1thread'][16]:.0f}), "
                     f"ceiling N=16 {c['ceiling'][16]:.0f} steps per CPU-second "
                     f"({100 * res['cpu_batched16_over_ceiling']:.0f} %)")
    if res.get("rss_mib"):
        r = res["rss_mib"]
        lines.append(f"  RSS at N={r['n']} (a fresh process): {r['before']:.0f} MiB after the imports, "
                     f"{r['built']:.0f} built, {r['stepped']:.0f} after stepping")
    ppo = res.get("ppo")
    if ppo:
        for key in ("subproc", "batched"):
            p = ppo[key]
            if p is None:
                lines.append(f"  PPO {key}: skipped (needs the rl extra)")
                continue
            how = "2 SubprocVecEnv workers (today's recipe)" if key == "subproc" else \
                f"{p['envs']} sub-envs in one process (the batched env)"
            lines.append(f"  PPO end to end, {how}: {p['steps_per_s']:.0f} env steps/s "
                         f"({p['timesteps']} steps in {p['wall_s']:.1f} s: collecting {p['collect_s']:.1f} s, "
                         f"updates {p['update_s']:.1f} s)")
        if res.get("ppo_speedup") is not None:
            lines.append(f"  PPO batched / today's recipe: {res['ppo_speedup']:.2f}x "
                         f"({_verdict(res['ppo_speedup'], 6.0, 8.0)}); per CPU-second (workers included) "
                         f"{res['cpu_ppo_speedup']:.2f}x")
    return "\n".join(lines)


def from_json(text: str) -> dict:
    """:func:`measure`'s result from its ``--json`` line (JSON makes the N keys strings)."""
    def ints(d):
        return {int(k) if isinstance(k, str) and k.isdigit() else k: ints(v) if isinstance(v, dict) else v
                for k, v in d.items()}
    return ints(json.loads(text))


def main(args) -> int:
    res = measure(args.steps, args.repeats, ppo_steps=args.ppo_steps)
    print(json.dumps(res) if args.json else report(res))
    return 0


if __name__ == "__main__":
    # python -m lmkf_gym.experiments.bench.batched_env rss N STEPS   (rss_at's child)
    # python -m lmkf_gym.experiments.bench.batched_env report FILE   (the report of a --json run)
    if len(sys.argv) == 3 and sys.argv[1] == "report":
        with open(sys.argv[2]) as f:
            print(report(from_json(f.read().strip().splitlines()[-1])))
    elif len(sys.argv) == 4 and sys.argv[1] == "rss":
        print(json.dumps(_rss_child(int(sys.argv[2]), int(sys.argv[3]))))
    else:
        raise SystemExit("usage: python -m lmkf_gym.experiments.bench.batched_env {rss N STEPS | report FILE}")
