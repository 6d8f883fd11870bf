"""``lmkf-gym train``: train a PPO navigation policy on a SLAM estimate, resumably.

stable-baselines3 PPO (``MultiInputPolicy``, 128x128 tanh MLP for the policy and the value
function) over ``--envs`` sub-envs of :class:`envs.policy_nav.PolicyNavEnv` (a new
random world of the chosen difficulty at every reset, train split), observations normalised on
line (``VecNormalize``, observations only, clipped at 10 sigma), actions in [-1, 1]. Progress is
printed at every rollout. ``--vec`` chooses how the sub-envs run (:func:`make_vec_env`):
``batched`` (the default: all in this process, one batch a step, through
:class:`experiments.navigation.sb3_vec_env.SB3VecEnv`), ``subproc`` (SB3 ``SubprocVecEnv``, a
process each: the recipe before the batched env) or ``dummy`` (SB3 ``DummyVecEnv``).

Output directory (``--out``, default ``runs/ppo/<estimator>_d<L>_seed<S>``)::

    config.json          the command's arguments and the PPO hyperparameters
    curve.csv            one row a rollout: timesteps, wall seconds, episodes so far, mean return,
                         success and collision rates of the episodes finished in that rollout
    checkpoints/         ckpt_<timesteps>/ every --checkpoint-every steps, each a policy directory
                         (the last one is where a resumed run continues)
    policy.json, weights.pt, optimizer.pt, arrays.npz
                         the final policy and its observation statistics, as data only
                         (:mod:`agents.policy_files`; also written when the run is stopped with
                         SIGTERM: it ends the rollout, saves a checkpoint and the policy, and writes
                         no done.json, so a rerun resumes)
    done.json            the finished-run marker (timesteps, training seconds, of which collecting rollouts:
                         collect_seconds; the rest is the PPO update); a run with it is
                         not retrained

Reproducibility: ``--seed S`` seeds Python, numpy and torch (``stable_baselines3.common.utils.
set_random_seed``), the action space and sub-env i's first reset with S + i (later worlds are drawn
from each sub-env's own generator); every process uses one torch thread
(``torch.set_num_threads(1)``) and the sub-envs' results are gathered in sub-env order, so the same
command on the same machine gives the same curve, and ``batched``, ``subproc`` and ``dummy`` give
the same weights (tested). A *resumed* run continues from the last checkpoint's weights, Adam state
and statistics with fresh worlds and the command's hyperparameters, so it is not bit-identical to
an uninterrupted one.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import sys
import threading
import time

import numpy as np

from lmkf_gym.experiments.cli.args import RL_INSTALL_HINT, output_dir
from lmkf_gym.experiments.navigation.env_options import add_env_arguments, env_kwargs_from_args

#: the rollout is ROLLOUT_STEPS samples in all: n_steps = ROLLOUT_STEPS // envs per worker unless given
ROLLOUT_STEPS = 2048
#: the batched recipe (``--vec batched``): rollouts of BATCHED_ROLLOUT_STEPS samples (16 sub-envs x
#: 256 steps), minibatches of 1024, 5 epochs. With all sub-envs in one process the PPO update is
#: the learner's cost: on this machine it took 845 ms of CPU for 4096 samples at minibatch 256 x
#: 10 epochs (206 us a sample, more than half an env step), 629 ms at 1024 x 10 and 240 ms at
#: 1024 x 5 (59 us a sample; one torch thread; 2 threads cost 6-20x the CPU on the loaded machine)
#: (docs/navigation.md, "The batched recipe")
BATCHED_ROLLOUT_STEPS = 4096
BATCHED_PPO = dict(batch_size=1024, n_epochs=5)
PPO_DEFAULTS = dict(n_steps=None, batch_size=256, n_epochs=10, learning_rate=3e-4, learning_rate_final=None, gamma=0.99,
                    gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, net_arch=(128, 128))
#: ``--envs`` by default: sub-envs of the batched env, SubprocVecEnv workers (one per core)
BATCHED_ENVS, SUBPROC_ENVS = 16, 2
#: ``--vec``: one process (the default), SB3 worker processes, or SB3's in-process loop
VEC_KINDS = ("batched", "subproc", "dummy")
INFO_KEYWORDS = ("goal_reached", "collision")  # copied into each episode's statistics
CURVE_FIELDS = ("timesteps", "wall_s", "cpu_s", "episodes", "mean_return", "success_rate", "collision_rate", "rollout_episodes")


class LinearRate:
    """PPO's learning rate decayed linearly from ``start`` at step 0 to ``end`` at the run's last
    step (SB3 calls a schedule with the fraction of training remaining, 1 -> 0, computed from the
    run's total timesteps, so a resumed run continues on the same line)."""

    def __init__(self, start: float, end: float):
        self.start, self.end = float(start), float(end)

    def __call__(self, progress_remaining: float) -> float:
        return self.end + (self.start - self.end) * float(progress_remaining)

    def __repr__(self) -> str:
        return f"LinearRate({self.start:g} -> {self.end:g})"


def default_out(estimator: str, difficulty: int, seed: int) -> str:
    return os.path.join("runs", "ppo", f"{estimator}_d{difficulty}_seed{seed}")


def _worker_factory(estimator, difficulty, rank, seed, env_kwargs=None):
    def make():
        # optional extras: stable_baselines3, torch (lmkf-gym[rl])
        import torch
        from stable_baselines3.common.monitor import Monitor

        # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
        from lmkf_gym.envs.policy_nav import PolicyNavEnv

        torch.set_num_threads(1)
        env = Monitor(PolicyNavEnv(estimator, difficulty, "train", **(env_kwargs or {})),
                      info_keywords=INFO_KEYWORDS)
        env.action_space.seed(seed + rank)
        return env
    return make


def make_vec_env(estimator: str, difficulty: int, n_envs: int, seed: int, vec: str = "batched", env_kwargs=None):
    """``n_envs`` train-split sub-envs as an SB3 vector env (module docstring, ``--vec``):
    ``batched`` (one process: the native batched env of ``LMKF/PolicyNav-v0``,
    :func:`experiments.navigation.batched.make_policy_vector`, through
    :class:`~experiments.navigation.sb3_vec_env.SB3VecEnv` and SB3's ``VecMonitor``),
    ``subproc`` (SB3 SubprocVecEnv workers, one process each) or ``dummy`` (SB3 DummyVecEnv)."""
    # optional extra: stable_baselines3 (lmkf-gym[rl])
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {list(VEC_KINDS)}, got {vec!r}")
    if vec == "batched":
        # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
        from lmkf_gym.experiments.navigation.batched import make_policy_vector
        from lmkf_gym.experiments.navigation.sb3_vec_env import SB3VecEnv

        venv = make_policy_vector(estimator, difficulty, n_envs, "train", **(env_kwargs or {}))
        return VecMonitor(SB3VecEnv(venv), info_keywords=INFO_KEYWORDS)
    fns = [_worker_factory(estimator, difficulty, i, seed, env_kwargs) for i in range(n_envs)]
    if vec == "subproc" and n_envs > 1:
        return SubprocVecEnv(fns, start_method="forkserver")
    return DummyVecEnv(fns)


def _own_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def _cpu_seconds(venv, since: float = 0.0) -> float:
    """User + system CPU seconds of this process since ``since`` (its own CPU time when the
    training started: a process that trains several runs, ``policy-study``, counts each run's
    own) and of the vector env's worker processes (``/proc/<pid>/stat``); the training's cost
    independent of how loaded the machine is."""
    total = _own_cpu_seconds() - since
    tick = os.sysconf("SC_CLK_TCK")
    while hasattr(venv, "venv"):
        venv = venv.venv
    for proc in getattr(venv, "processes", []):
        try:
            with open(f"/proc/{proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return total


def _atomic_write(path, text):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def checkpoint_steps(ckdir) -> list[int]:
    """Timesteps of the complete checkpoints in ``ckdir`` (directories ``ckpt_<t>`` with their
    ``policy.json``, written last), in increasing order. A run whose checkpoints are only in
    stable-baselines3's pickled format (``ckpt_<t>.zip``) is refused with a ValueError."""
    from lmkf_gym.agents import policy_files  # after parsing: lmkf_gym.agents imports the envs (mujoco)
    if not os.path.isdir(ckdir):
        return []
    names = os.listdir(ckdir)
    steps = sorted(int(name[5:]) for name in names if name.startswith("ckpt_") and name[5:].isdigit()
                   and policy_files.is_saved(os.path.join(ckdir, name)))
    if not steps and any(name.startswith("ckpt_") and name.endswith(".zip") for name in names):
        raise ValueError(f"{ckdir}: the checkpoints are pickled ckpt_<t>.zip files ({policy_files.PICKLE_WARNING}); "
                         "convert the ones you trust: lmkf-gym convert-policy CKPT.zip --out "
                         f"{os.path.join(ckdir, 'ckpt_<t>')} --trust-pickle")
    return steps


def _latest_checkpoint(ckdir):
    steps = checkpoint_steps(ckdir)
    return steps[-1] if steps else None


def train(estimator="lmkf", *, timesteps=1_500_000, n_envs=2, seed=0, out=None, difficulty=0,
          checkpoint_every=100_000, init_policy=None, init_log_std=None, vec="batched", verbose=True,
          env_kwargs=None, **ppo_overrides) -> dict:
    """Train (or resume, or skip if finished) one PPO run; returns ``done.json``'s content."""
    # optional extras: stable_baselines3, torch (lmkf-gym[rl])
    from lmkf_gym.agents import policy_files  # after parsing: lmkf_gym.agents imports the envs (mujoco)
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    # deferred: loads gymnasium, mujoco, scipy, kept out of the command's parser
    from lmkf_gym.envs.policy_nav import PolicyNavEnv
    from lmkf_gym.models.random_worlds import DIFFICULTY_LEVELS

    PolicyNavEnv(estimator, difficulty, **(env_kwargs or {})).close()  # validates the names before any process starts
    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {list(VEC_KINDS)}, got {vec!r}")
    if init_policy:
        policy_files.check(init_policy)  # data-only format, before any process starts
    if int(timesteps) < 1 or int(n_envs) < 1 or int(checkpoint_every) < 1:
        raise ValueError(f"timesteps, envs and checkpoint_every must be >= 1, got {timesteps}, {n_envs}, "
                         f"{checkpoint_every}")
    hp = dict(PPO_DEFAULTS, **(BATCHED_PPO if vec == "batched" else {}))
    hp.update({k: v for k, v in ppo_overrides.items() if v is not None})  # None: the default
    if hp["n_steps"] is None:
        rollout = BATCHED_ROLLOUT_STEPS if vec == "batched" else ROLLOUT_STEPS
        hp["n_steps"] = max(1, rollout // max(1, int(n_envs)))
    unknown = set(hp) - set(PPO_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown PPO settings {sorted(unknown)}; valid: {sorted(PPO_DEFAULTS)}")
    out = out or default_out(estimator, difficulty, seed)
    os.makedirs(os.path.join(out, "checkpoints"), exist_ok=True)
    done_path = os.path.join(out, "done.json")
    tag = f"[train {estimator} d{difficulty} seed{seed}]"
    if os.path.exists(done_path):
        with open(done_path) as f:
            done = json.load(f)
        if verbose:
            print(f"{tag} already finished ({done['timesteps']} steps): {out}", flush=True)
        return done
    config = dict(estimator=estimator, difficulty=difficulty, timesteps=int(timesteps), envs=int(n_envs), seed=int(seed),
                  vec=vec,
                  init_policy=init_policy, init_log_std=init_log_std, env_kwargs=env_kwargs, ppo={k: (list(v) if isinstance(v, tuple) else v) for k, v in hp.items()},
                  level=DIFFICULTY_LEVELS.get(difficulty), torch_threads=1, torch_version=torch.__version__)
    _atomic_write(os.path.join(out, "config.json"), json.dumps(config, indent=1, default=str))

    torch.set_num_threads(1)
    set_random_seed(seed)
    ckdir = os.path.join(out, "checkpoints")
    resume = _latest_checkpoint(ckdir)
    venv = make_vec_env(estimator, difficulty, n_envs, seed, vec=vec, env_kwargs=env_kwargs)
    curve_path = os.path.join(out, "curve.csv")
    rows = []
    wall0 = cpu0 = 0.0
    own_cpu0 = _own_cpu_seconds()
    start = os.path.join(ckdir, f"ckpt_{resume}") if resume is not None else init_policy
    if start:
        venv = policy_files.restore_vecnormalize(venv, start, training=True)
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
    policy_kwargs = dict(net_arch=dict(pi=list(hp["net_arch"]), vf=list(hp["net_arch"])))
    ppo_kw = {k: v for k, v in hp.items() if k not in ("net_arch", "learning_rate_final")}
    if hp["learning_rate_final"] is not None:
        ppo_kw["learning_rate"] = LinearRate(hp["learning_rate"], hp["learning_rate_final"])
    model = PPO("MultiInputPolicy", venv, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs, **ppo_kw)
    if start:
        policy_files.load_weights_into(model, start)
    if resume is not None:
        model.num_timesteps = resume
        with open(curve_path) as f:
            rows = [r for r in csv.DictReader(f) if int(r["timesteps"]) <= resume]
        wall0 = float(rows[-1]["wall_s"]) if rows else 0.0
        cpu0 = float(rows[-1]["cpu_s"]) if rows else 0.0
        if verbose:
            print(f"{tag} resuming from the checkpoint at {resume} steps", flush=True)
    elif init_log_std is not None:  # the Gaussian's spread at the start (SB3 starts at log std 0: std 1 of [-1, 1])
        with torch.no_grad():
            model.policy.log_std.fill_(float(init_log_std))
    venv.seed(seed if resume is None else seed + 7919 * (resume // max(1, checkpoint_every)))

    t_start = time.perf_counter()
    state = dict(last_ckpt=resume or 0, n_eps=int(rows[-1]["episodes"]) if rows else 0, stop=False, collect_s=0.0)

    def _stop(_signum, _frame):  # SIGTERM: end the rollout, save, no done.json (a rerun resumes)
        state["stop"] = True

    previous_handler = signal.signal(signal.SIGTERM, _stop) if threading.current_thread() is threading.main_thread() \
        else None

    class Progress(BaseCallback):
        def _on_rollout_start(self) -> None:
            self._eps = []
            self._t_rollout = time.perf_counter()

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    self._eps.append((float(ep["r"]), bool(info.get("goal_reached")), bool(info.get("collision"))))
            return not state["stop"]

        def _on_rollout_end(self) -> None:
            state["collect_s"] += time.perf_counter() - self._t_rollout  # the rest of the loop is the update
            eps = self._eps
            state["n_eps"] += len(eps)
            wall = wall0 + time.perf_counter() - t_start
            row = dict(timesteps=int(self.num_timesteps), wall_s=round(wall, 2),
                       cpu_s=round(cpu0 + _cpu_seconds(self.training_env, own_cpu0), 1), episodes=state["n_eps"],
                       mean_return=float(np.mean([e[0] for e in eps])) if eps else float("nan"),
                       success_rate=float(np.mean([e[1] for e in eps])) if eps else float("nan"),
                       collision_rate=float(np.mean([e[2] for e in eps])) if eps else float("nan"),
                       rollout_episodes=len(eps))
            rows.append(row)
            _write_curve(curve_path, rows)
            if verbose:
                steps_done = self.num_timesteps - (resume or 0)
                rate = steps_done / max(1e-9, time.perf_counter() - t_start)
                print(f"{tag} {self.num_timesteps:>9,d}/{int(timesteps):,d} steps  {rate:5.0f} steps/s  "
                      f"return {row['mean_return']:7.1f}  success {100 * row['success_rate']:5.1f}%  "
                      f"collisions {100 * row['collision_rate']:5.1f}%  ({len(eps)} episodes)  "
                      f"{_hms(wall)} wall, {_hms(row['cpu_s'])} CPU", flush=True)
            if self.num_timesteps - state["last_ckpt"] >= checkpoint_every:
                policy_files.save(os.path.join(ckdir, f"ckpt_{self.num_timesteps}"), self.model,
                                  self.model.get_vec_normalize_env())
                state["last_ckpt"] = self.num_timesteps

    remaining = int(timesteps) - int(model.num_timesteps)
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Progress(), reset_num_timesteps=False)
    if previous_handler is not None:
        signal.signal(signal.SIGTERM, previous_handler)
    train_s = wall0 + time.perf_counter() - t_start
    if state["stop"]:
        policy_files.save(os.path.join(ckdir, f"ckpt_{model.num_timesteps}"), model, venv)
        policy_files.save(out, model, venv)
        venv.close()
        if verbose:
            print(f"{tag} stopped (SIGTERM) at {model.num_timesteps} steps after {_hms(train_s)}: {out} holds "
                  f"that policy; the same command resumes", flush=True)
        return dict(timesteps=int(model.num_timesteps), train_seconds=round(train_s, 1), stopped=True)
    policy_files.save(out, model, venv)
    cpu_s = cpu0 + _cpu_seconds(venv, own_cpu0)
    venv.close()
    done = dict(timesteps=int(model.num_timesteps), train_seconds=round(train_s, 1), cpu_seconds=round(cpu_s, 1),
                collect_seconds=round(state["collect_s"], 2), resumed_from=resume,
                cpu_count=os.cpu_count(), load_avg_at_end=os.getloadavg()[0])
    _atomic_write(done_path, json.dumps(done, indent=1))
    if verbose:
        print(f"{tag} finished: {done['timesteps']} steps in {_hms(train_s)}; written {out}", flush=True)
    return done


def write_csv(path, fieldnames, rows) -> None:
    """Write ``rows`` (dicts) as CSV through a temporary file and a rename: a reader never sees
    half a file, and a kill mid-write leaves the previous one."""
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _write_curve(path, rows):
    write_csv(path, CURVE_FIELDS, rows)


def read_curve(path) -> dict:
    """``curve.csv`` as arrays by column."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] not in ("", "nan") else math.nan for r in rows]) for k in CURVE_FIELDS}


def _hms(seconds) -> str:
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train a PPO navigation policy on a SLAM estimate (needs the rl extra)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("ppo",), default="ppo")
    p.add_argument("--estimator", default="lmkf", help="a name of lmkf.ESTIMATORS, or 'truth' (the upper bound)")
    p.add_argument("--difficulty", type=int, default=0, help="world level 0, 1 or 2")
    p.add_argument("--timesteps", type=int, default=1_500_000)
    p.add_argument("--envs", type=int, default=None,
                   help=f"sub-envs (default {BATCHED_ENVS} with --vec batched: all in this process; "
                        f"{SUBPROC_ENVS} with subproc or dummy)")
    p.add_argument("--vec", choices=VEC_KINDS, default="batched",
                   help="batched: every sub-env in this process, one batch a step (the native batched env, "
                        "envs.vector); subproc: SB3 SubprocVecEnv, one process a sub-env; dummy: SB3 DummyVecEnv")
    p.add_argument("--n-steps", type=int, default=None,
                   help=f"PPO rollout steps per sub-env (default {BATCHED_ROLLOUT_STEPS} / envs with --vec batched, "
                        f"{ROLLOUT_STEPS} / envs otherwise)")
    p.add_argument("--batch-size", type=int, default=None,
                   help=f"PPO minibatch (default {BATCHED_PPO['batch_size']} with --vec batched, "
                        f"{PPO_DEFAULTS['batch_size']} otherwise)")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"PPO epochs a rollout (default {BATCHED_PPO['n_epochs']} with --vec batched, "
                        f"{PPO_DEFAULTS['n_epochs']} otherwise)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=output_dir, default=None, help="run directory (default runs/ppo/<estimator>_d<L>_seed<S>)")
    p.add_argument("--checkpoint-every", type=int, default=100_000, help="timesteps between checkpoints")
    p.add_argument("--init-policy", default=None, help="start from this run's policy (curriculum)")
    p.add_argument("--init-log-std", type=float, default=None,
                   help="set the policy's action log standard deviation at the start (e.g. -1: std 0.37 of the "
                        "[-1, 1] box; SB3's default start is 0, std 1); a curriculum stage into a forest with "
                        "trees 1.5 m from the route crashes on std-1 steering noise")
    p.add_argument("--lr", type=float, default=PPO_DEFAULTS["learning_rate"], help="PPO learning rate (at the start)")
    p.add_argument("--lr-final", type=float, default=None,
                   help="decay the learning rate linearly to this value at the last step (default: constant)")
    p.add_argument("--ent-coef", type=float, default=PPO_DEFAULTS["ent_coef"], help="PPO entropy bonus")
    p.add_argument("--cross-track-weight", type=float, default=0.0,
                   help="reward shaping: subtract this times the true cross-track error (m, capped at "
                        "CarNavEnv.cross_track_cap_m = 2) per second (CarNavEnv.cross_track_weight; default 0, "
                        "the env's reward)")
    p.add_argument("--collision-penalty", type=float, default=None,
                   help="reward subtracted on hitting a tree (CarNavEnv.collision_penalty; default: the env's, "
                        "100)")
    add_env_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def _env_kwargs(args) -> dict | None:
    kw = env_kwargs_from_args(args)
    if args.cross_track_weight:
        kw["cross_track_weight"] = args.cross_track_weight
    if args.collision_penalty is not None:
        kw["collision_penalty"] = args.collision_penalty
    return kw or None


def run(args) -> int:
    env_kwargs = _env_kwargs(args)  # a bad --world-kwargs: ValueError before torch is imported
    try:
        # optional extras: stable_baselines3, torch (lmkf-gym[rl])
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        print(f"lmkf-gym train needs the rl extra: {RL_INSTALL_HINT}", file=sys.stderr)
        return 2
    n_envs = args.envs if args.envs is not None else (BATCHED_ENVS if args.vec == "batched" else SUBPROC_ENVS)
    train(args.estimator, timesteps=args.timesteps, n_envs=n_envs, seed=args.seed, out=args.out, vec=args.vec,
          difficulty=args.difficulty, checkpoint_every=args.checkpoint_every, init_policy=args.init_policy,
          init_log_std=args.init_log_std,
          verbose=not args.quiet, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
          learning_rate=args.lr, learning_rate_final=args.lr_final,
          ent_coef=args.ent_coef,
          env_kwargs=env_kwargs)
    return 0
