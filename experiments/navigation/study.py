"""``lmkf-gym policy-study``: does the estimator change what a learned policy achieves?

Two parts, resumable (every finished training run and every finished evaluation is stored and
skipped on a rerun; an interrupted training continues from its last checkpoint; each run is
evaluated as soon as it is trained, seed by seed, so an interrupted study has whole seeds):

(a) one PPO policy per estimator of ``--estimators`` (default lmkf, ekf_compass, ekf) and training
    seed of ``--seeds`` (default 0 1 2), trained with :func:`experiments.navigation.train.train`
    on ``--train-difficulty`` (``--curriculum``: first ``--curriculum-timesteps`` on level 0, then
    the rest on the training level starting from that policy; ``--imitate-episodes N``: PPO starts
    from a policy imitating the follower on N training worlds, :mod:`experiments.navigation.imitate`,
    the recipe that learned level 1), each evaluated on its own estimator;
(b) the policies trained on ``lmkf`` evaluated under every estimator of ``lmkf.ESTIMATORS`` (the
    policy fixed, the estimate varied);

all on the same held-out worlds and noise seeds of each level of ``--eval-levels`` (default 1 2):
episode i of a level is ``reset(seed=i)`` of the test split, for every policy and estimator.

Statistics (:mod:`experiments.navigation.stats`): per policy, success rate, collision rate, time to
goal and true cross-track error with 95 % bootstrap intervals over episodes; per estimator and
level, the interquartile mean of the rates over training seeds with a bootstrap interval over seeds.
Learning curves (success and return against timesteps, one line per estimator, shaded between
the seeds' minimum and maximum) as PNG. The tables are written as Markdown to
``<out>/policy_results.md`` (and ``--results-md PATH``).

Layout of ``--out`` (default ``runs/policy_study``)::

    train/<estimator>_seed<S>/          lmkf-gym train run directories (done.json when finished)
    train/<estimator>_seed<S>_imitation/ the imitation start (with --imitate-episodes)
    eval/<policy>__<estimator>__d<L>.csv one row per episode (written when the evaluation finished)
    learning_curves.png, policy_results.md, summary.json
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
import uuid

import numpy as np

import lmkf_gym.lmkf as lmkf
from lmkf_gym.experiments.cli.args import nonnegative_int, output_dir, positive_int
from lmkf_gym.experiments.cli.jsonable import jsonable
from lmkf_gym.experiments.navigation.evaluate import evaluate, write_episodes
from lmkf_gym.experiments.navigation.imitate import imitate
from lmkf_gym.experiments.navigation.select import select
from lmkf_gym.experiments.navigation.stats import iqm_ci, summarise
from lmkf_gym.experiments.navigation.study_report import learning_curves_figure, read_evals, write_report
from lmkf_gym.experiments.navigation.study_report import typed_row as _typed
from lmkf_gym.experiments.navigation.train import train
from lmkf_gym.experiments.sweeps.command import check_scheduler_address, connect_scheduler

DEFAULT_ESTIMATORS = ("lmkf", "ekf_compass", "ekf")


def _run_dir(out, estimator, seed):
    return os.path.join(out, "train", f"{estimator}_seed{seed}")


def _eval_path(out, policy_name, estimator, level):
    return os.path.join(out, "eval", f"{policy_name}__{estimator}__d{level}.csv")


def _chosen(run, select_episodes, verbose=True) -> str:
    """The run's policy to use: its validation-selected checkpoint (``<run>/best``) when
    ``select_episodes`` > 0 (:mod:`experiments.navigation.select`), else its final policy."""
    if not select_episodes or not os.path.exists(os.path.join(run, "done.json")):
        return run

    select(run, episodes=select_episodes, verbose=verbose)
    return os.path.join(run, "best")


#: the imitation data of training seed S are the train-split worlds IMITATION_SEED_STRIDE * S + i
IMITATION_SEED_STRIDE = 100_000


def train_one(out, estimator, seed, *, timesteps, train_difficulty, curriculum, curriculum_timesteps, n_envs,
              verbose=True, select_episodes=0, cross_track_weight=0.0, imitate_episodes=0, imitate_epochs=30,
              collision_penalty=None, init_from=None, **ppo_overrides) -> str:
    """Train (or resume, or skip) one run; returns the policy directory to evaluate (the run's,
    or its ``best`` checkpoint with ``select_episodes`` > 0). ``cross_track_weight`` and
    ``collision_penalty`` (None: the env's) shape the training on ``train_difficulty`` (with a
    curriculum, not its level-0 stage; with imitation, the cross-track weight is also the reward
    the imitation's critic is fitted to). ``imitate_episodes`` > 0: PPO starts from the follower
    imitated on that many training worlds of ``train_difficulty``. ``init_from``: PPO starts from
    ``<init_from>/<estimator>_seed<seed>``, the same seed's policy of an earlier stage (a
    curriculum stage by stage: each stage one study, its ``train/`` the next one's ``init_from``)."""
    run = _run_dir(out, estimator, seed)
    shaping = {}
    if cross_track_weight:
        shaping["cross_track_weight"] = float(cross_track_weight)
    if collision_penalty is not None:
        shaping["collision_penalty"] = float(collision_penalty)
    shaped = dict(env_kwargs=shaping) if shaping else {}
    if init_from:
        start = os.path.join(init_from, f"{estimator}_seed{seed}")
        train(estimator, timesteps=timesteps, n_envs=n_envs, seed=seed, out=run, difficulty=train_difficulty,
              init_policy=start, verbose=verbose, **shaped, **ppo_overrides)
    elif imitate_episodes:   # imitate and train each skip what they have finished (their done.json)
        start = run + "_imitation"
        imitate(start, estimator, train_difficulty, episodes=imitate_episodes, seed=IMITATION_SEED_STRIDE * seed,
                epochs=imitate_epochs, cross_track_weight=cross_track_weight, verbose=verbose)
        train(estimator, timesteps=timesteps, n_envs=n_envs, seed=seed, out=run, difficulty=train_difficulty,
              init_policy=start, verbose=verbose, **shaped, **ppo_overrides)
    elif curriculum and train_difficulty > 0:
        first = run + "_level0"
        train(estimator, timesteps=curriculum_timesteps, n_envs=n_envs, seed=seed, out=first, difficulty=0,
              verbose=verbose, **ppo_overrides)
        train(estimator, timesteps=timesteps - curriculum_timesteps, n_envs=n_envs, seed=seed, out=run,
              difficulty=train_difficulty, init_policy=_chosen(first, select_episodes, verbose), verbose=verbose,
              **shaped, **ppo_overrides)
    else:
        train(estimator, timesteps=timesteps, n_envs=n_envs, seed=seed, out=run, difficulty=train_difficulty,
              verbose=verbose, **shaped, **ppo_overrides)
    return _chosen(run, select_episodes, verbose)


def evaluate_one(out, run, policy_name, estimator, level, episodes, workers, verbose=True) -> list[dict]:
    """Evaluate (or read back) one policy under one estimator on one level's test worlds."""
    path = _eval_path(out, policy_name, estimator, level)
    if os.path.exists(path):
        with open(path) as f:
            rows = list(csv.DictReader(f))
        if len(rows) == episodes:
            return [_typed(r) for r in rows]
    t0 = time.perf_counter()
    rows = evaluate(run, estimator, difficulty=level, world_split="test", episodes=episodes, workers=workers)
    write_episodes(path + ".tmp", rows)
    os.replace(path + ".tmp", path)
    if verbose:
        print(f"[policy-study] evaluated {policy_name} on {estimator}, level {level}: "
              f"{100 * np.mean([r['success'] for r in rows]):.0f}% success ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    return rows


def run_study(out="runs/policy_study", *, estimators=DEFAULT_ESTIMATORS, seeds=(0, 1, 2), timesteps=1_500_000,
              train_difficulty=0, curriculum=False, curriculum_timesteps=1_000_000, eval_levels=(1, 2),
              episodes=100, n_envs=2, workers=1, eval_estimators=None, only_finished=False, verbose=True,
              select_episodes=0, cross_track_weight=0.0, imitate_episodes=0, imitate_epochs=30, client=None,
              collision_penalty=None, init_from=None, **ppo_overrides) -> dict:
    """Train what is missing, evaluate what is missing, and summarise everything finished.

    Seed by seed, estimator by estimator: a run is evaluated (and the summary rewritten) as soon
    as it is trained. ``only_finished``: train nothing, evaluate only finished runs (for a report
    while runs go on). ``eval_levels`` empty: train only (a curriculum's earlier stage, ``init_from``
    of the next). ``client``: a dask.distributed Client; each (estimator, seed) run, its
    training and its evaluations, is one task (:func:`run_one`) on its cluster, whose workers
    must see ``out`` (a shared filesystem), and the summary is rewritten as each task finishes.
    """
    eval_estimators = tuple(eval_estimators or lmkf.ESTIMATORS)
    for field, names in (("estimators", estimators), ("eval_estimators", eval_estimators)):
        lmkf.check_names(names, field=field)
    for lv in eval_levels:
        if lv not in (0, 1, 2):
            raise ValueError(f"eval_levels must be among 0, 1, 2, got {lv!r}")
    if sum(map(bool, (imitate_episodes, curriculum, init_from))) > 1:
        raise ValueError("imitate_episodes, curriculum and init_from are different starts for PPO; choose one")
    if init_from and not only_finished:
        missing = [f"{e}_seed{s}" for s in seeds for e in estimators
                   if not os.path.exists(os.path.join(init_from, f"{e}_seed{s}", "done.json"))]
        if missing:
            raise ValueError(f"init_from {init_from!r} has no finished run {', '.join(missing)} "
                             f"(<init_from>/<estimator>_seed<S>/done.json)")
    if imitate_episodes < 0:
        raise ValueError(f"imitate_episodes must be >= 0, got {imitate_episodes}")
    train_kw = dict(timesteps=timesteps, train_difficulty=train_difficulty, curriculum=curriculum,
                    curriculum_timesteps=curriculum_timesteps, n_envs=n_envs, verbose=verbose,
                    select_episodes=select_episodes, cross_track_weight=cross_track_weight,
                    imitate_episodes=imitate_episodes, imitate_epochs=imitate_epochs,
                    collision_penalty=collision_penalty, init_from=init_from, **ppo_overrides)
    eval_kw = dict(eval_estimators=eval_estimators, eval_levels=tuple(eval_levels), episodes=episodes,
                   eval_workers=workers, select_episodes=select_episodes, verbose=verbose)
    jobs = [(est, seed) for seed in seeds for est in estimators]
    runs, evals, summary = {}, {}, None

    def absorb(done):
        nonlocal summary
        if done is None:  # not finished (only_finished)
            return
        (est, seed), run, run_evals = done
        runs[(est, seed)] = run
        evals.update(run_evals)
        summary = summarise_study(out, dict(sorted(runs.items())), dict(sorted(evals.items())), estimators,
                                  eval_levels)

    if client is None:
        for est, seed in jobs:
            absorb(run_one(out, est, seed, train_kw=None if only_finished else train_kw, **eval_kw))
    else:
        # optional extra: dask (lmkf-gym[dist])
        from distributed import as_completed

        futures = [client.submit(run_one, out, est, seed, train_kw=None if only_finished else train_kw, **eval_kw,
                                 key=f"policy-study-{est}-seed{seed}-{uuid.uuid4().hex[:8]}", pure=False)
                   for est, seed in jobs]
        for fut in as_completed(futures):
            absorb(fut.result())
    return summary if summary is not None else summarise_study(out, runs, evals, estimators, eval_levels)


def run_one(out, est, seed, *, train_kw, eval_estimators, eval_levels, episodes, eval_workers, select_episodes,
            verbose=True):
    """One (estimator, seed) run: train it (``train_kw`` None: train nothing), then evaluate it on
    its own estimator (an ``lmkf`` policy also under every estimator of ``eval_estimators``) on every
    level (``eval_workers`` processes; not ``workers``, which dask's ``submit`` takes). Each piece
    skips what is stored (a finished run's done.json, a finished evaluation's CSV), so a rerun
    resumes; one task of ``--scheduler``'s cluster.

    Returns ``((est, seed), run_dir, {(policy_name, estimator, level): rows})``, or None if the
    run is not finished."""
    if train_kw is not None:
        train_one(out, est, seed, **train_kw)
    run = _run_dir(out, est, seed)
    if not os.path.exists(os.path.join(run, "done.json")):
        return None
    policy, name = _chosen(run, select_episodes, verbose), f"{est}_seed{seed}"
    evals = {}
    # its own estimator always (the statistics over seeds read only those), an lmkf policy also
    # under every other estimator of eval_estimators (the policy fixed, the estimate varied)
    for target in dict.fromkeys((est,) + (tuple(eval_estimators) if est == "lmkf" else ())):
        for lv in eval_levels:
            evals[(name, target, lv)] = evaluate_one(out, policy, name, target, lv, episodes, eval_workers, verbose)
    return (est, seed), run, evals


def summarise_study(out, runs, evals, estimators, eval_levels) -> dict:
    """Per-run tables, IQM over seeds, learning curves; writes summary.json and policy_results.md."""
    per_run = {f"{k[0]}|{k[1]}|{k[2]}": summarise(v) for k, v in evals.items()}
    summary = dict(runs={f"{e}_seed{s}": r for (e, s), r in runs.items()}, per_run=per_run,
                   iqm=seed_iqms(per_run, sorted(runs), estimators, eval_levels), eval_levels=list(eval_levels))
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "summary.json"), "w") as f:  # strict JSON: a metric without episodes is null
        json.dump(jsonable(summary), f, indent=1, allow_nan=False)
    if runs:
        fig = learning_curves_figure(runs)
        fig.savefig(os.path.join(out, "learning_curves.png"), dpi=110)
    with open(os.path.join(out, "policy_results.md"), "w") as f:
        f.write(markdown(summary, runs))
    return summary


def seed_iqms(per_run, runs, estimators, eval_levels) -> dict:
    """``{"<est>|<metric>|<level>": {iqm, low, high, runs}}``: for each estimator, metric (success
    and collision rate) and level, the IQM over the training seeds of ``runs`` ((estimator, seed)
    pairs) of each policy's rate on its own estimator (``per_run["<est>_seed<S>|<est>|<level>"]``),
    one level being one task, with its stratified-bootstrap interval (:func:`stats.iqm_ci`)."""
    out = {}
    for est in estimators:
        seeds = sorted(s for (e, s) in runs if e == est)
        if not seeds:
            continue
        for metric in ("success_rate", "collision_rate"):
            for lv in eval_levels:
                m = np.array([[per_run[f"{est}_seed{s}|{est}|{lv}"][metric]] for s in seeds])
                out[f"{est}|{metric}|{lv}"] = dict(zip(("iqm", "low", "high"), iqm_ci(m)), runs=len(seeds))
    return out


def _fmt(s, key, scale=1.0, digits=1):
    v = s[key]
    lo, hi = s["ci95"][key]
    if not math.isfinite(v):
        return "n/a"
    return f"{v * scale:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def markdown(summary, runs) -> str:
    lines = ["| policy | evaluated on | level | episodes | success % | collisions % | time to goal s | "
             "cross-track m |", "|---|---|---|---|---|---|---|---|"]
    for key, s in sorted(summary["per_run"].items()):
        pol, est, lv = key.split("|")
        lines.append(f"| {pol} | {est} | {lv} | {s['episodes']} | {_fmt(s, 'success_rate', 100, 0)} | "
                     f"{_fmt(s, 'collision_rate', 100, 0)} | {_fmt(s, 'mean_time_to_goal_s')} | "
                     f"{_fmt(s, 'mean_cross_track_m', 1, 2)} |")
    lines += ["", "Interquartile mean over training seeds of each policy's rate on its own estimator, per level, "
              "with a 95 % bootstrap interval over seeds (rliable's statistic, computed by "
              "experiments.navigation.stats.iqm_ci; with 3 seeds the IQM is their mean):", "",
              "| trained and evaluated on | level | seeds | success % | collisions % |", "|---|---|---|---|---|"]
    keys = sorted({tuple(k.split("|")[::2]) for k in summary["iqm"]}, key=lambda k: (k[1], k[0]))
    for est, lv in keys:
        s, c = summary["iqm"][f"{est}|success_rate|{lv}"], summary["iqm"][f"{est}|collision_rate|{lv}"]
        lines.append(f"| {est} | {lv} | {s['runs']} | {100 * s['iqm']:.0f} [{100 * s['low']:.0f}, "
                     f"{100 * s['high']:.0f}] | {100 * c['iqm']:.0f} [{100 * c['low']:.0f}, {100 * c['high']:.0f}] |")
    lines += ["", "Training runs:", ""]
    for (est, seed), run in sorted(runs.items()):
        with open(os.path.join(run, "done.json")) as f:
            d = json.load(f)
        lines.append(f"- {est} seed {seed}: {d['timesteps']:,} steps, {d['train_seconds'] / 60:.0f} min wall, "
                     f"{d.get('cpu_seconds', float('nan')) / 60:.0f} CPU-min ({run})")
    return "\n".join(lines) + "\n"


def add_parser(sub) -> None:
    p = sub.add_parser("policy-study", help="PPO policies per estimator, evaluated on paired held-out worlds "
                                            "(resumable; needs the rl extra)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", type=output_dir, default=os.path.join("runs", "policy_study"))
    p.add_argument("--estimators", nargs="+", default=list(DEFAULT_ESTIMATORS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--timesteps", type=int, default=1_500_000, help="per training run (in all, with --curriculum)")
    p.add_argument("--train-difficulty", type=int, default=0)
    p.add_argument("--curriculum", action="store_true", help="level 0 first, then --train-difficulty")
    p.add_argument("--curriculum-timesteps", type=int, default=1_000_000)
    p.add_argument("--eval-levels", nargs="*", type=int, default=[1, 2],
                   help="test-world levels to evaluate each run on (none: train only)")
    p.add_argument("--eval-estimators", nargs="+", default=None,
                   help="estimators the lmkf policies are evaluated under besides lmkf (default: all of "
                        "lmkf.ESTIMATORS); every policy is evaluated on its own estimator")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--envs", type=int, default=2)
    p.add_argument("--workers", type=int, default=1, help="evaluation processes")
    p.add_argument("--only-finished", action="store_true", help="train nothing; evaluate and report finished runs")
    p.add_argument("--select-episodes", type=int, default=0,
                   help="choose each stage's best checkpoint on this many validation worlds (lmkf-gym "
                        "select-checkpoint) for the next stage and the evaluation; 0: the final policies")
    p.add_argument("--cross-track-weight", type=float, default=0.0,
                   help="cross-track shaping on --train-difficulty (not on a curriculum's level-0 stage)")
    p.add_argument("--lr", type=float, default=3e-4, help="PPO learning rate")
    p.add_argument("--checkpoint-every", type=int, default=100_000, help="timesteps between checkpoints")
    p.add_argument("--imitate-episodes", type=nonnegative_int, default=0,
                   help="start PPO from the follower imitated on this many training worlds (lmkf-gym imitate); "
                        "0: from scratch")
    p.add_argument("--imitate-epochs", type=positive_int, default=30)
    p.add_argument("--init-from", default=None, metavar="DIR",
                   help="start PPO from DIR/<estimator>_seed<S> (an earlier curriculum stage's train/ or "
                        "committed policies)")
    p.add_argument("--collision-penalty", type=float, default=None,
                   help="reward subtracted on hitting a tree in training on --train-difficulty (default: the env's, "
                        "100)")
    p.add_argument("--n-steps", type=positive_int, default=None, help="PPO rollout steps per sub-env (lmkf-gym train)")
    p.add_argument("--batch-size", type=positive_int, default=None, help="PPO minibatch (lmkf-gym train)")
    p.add_argument("--epochs", type=positive_int, default=None, help="PPO epochs a rollout (lmkf-gym train)")
    p.add_argument("--report", action="store_true",
                   help="train and evaluate nothing: the statistics over seeds (IQM, performance profiles, "
                        "probability of improvement over --baseline, each run against the follower) of the CSVs "
                        "in <out>/eval, whatever seeds exist, written to <out>/report/")
    p.add_argument("--baseline", default="ekf_compass", help="--report: the estimator the others are compared with")
    p.add_argument("--policies", default=None, metavar="DIR",
                   help="--report: the runs' directories <DIR>/<estimator>_seed<S> for the learning curves "
                        "(default <out>/train)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="dask.distributed scheduler tcp://HOST:PORT: each (estimator, seed) run and its evaluations "
                        "is one task on its cluster (the workers must see --out); absent: one run after another here")
    p.set_defaults(func=run)


def report(out, *, levels=(1, 2), baseline="ekf_compass", policies=None) -> dict:
    """``--report``: :func:`study_report.write_report` of ``<out>/eval`` into ``<out>/report``,
    with the learning curves of the runs in ``policies`` (default ``<out>/train``) that have one."""
    eval_dir = os.path.join(out, "eval")
    if not os.path.isdir(eval_dir):
        raise ValueError(f"--out {out!r} has no eval/ directory of per-episode CSVs to report on")
    lmkf.check_names((baseline,), field="baseline")
    policies = policies or os.path.join(out, "train")
    curves = {}
    for (est, seed) in sorted({(e, s) for (e, s, _lv) in read_evals(eval_dir)}):
        run = os.path.join(policies, f"{est}_seed{seed}")
        if os.path.exists(os.path.join(run, "curve.csv")):
            curves[(est, seed)] = run
    return write_report(eval_dir, os.path.join(out, "report"), levels=tuple(levels), baseline=baseline,
                        curves=curves)


def run(args) -> int:
    if args.report:
        r = report(args.out, levels=args.eval_levels, baseline=args.baseline, policies=args.policies)
        with open(os.path.join(args.out, "report", "report.md")) as f:
            print(f.read())
        counts = ", ".join(f"{e}: {v['success_rate']['runs']}" for e, v in sorted(r["estimators"].items()))
        print(f"written {args.out}/report/ (report.json, report.md, rliable.png, learning_curves.png); "
              f"seeds with every level evaluated: {counts or 'none'}")
        return 0
    client = connect_scheduler(check_scheduler_address(args.scheduler)) if args.scheduler else None
    if client is not None:
        print(f"[policy-study] dask at {client.scheduler.address}: {len(client.nthreads())} workers", flush=True)
    s = run_study(args.out, estimators=tuple(args.estimators), seeds=tuple(args.seeds), timesteps=args.timesteps,
                  train_difficulty=args.train_difficulty, curriculum=args.curriculum,
                  curriculum_timesteps=args.curriculum_timesteps, eval_levels=tuple(args.eval_levels),
                  episodes=args.episodes, n_envs=args.envs, workers=args.workers,
                  eval_estimators=args.eval_estimators, only_finished=args.only_finished,
                  select_episodes=args.select_episodes, cross_track_weight=args.cross_track_weight,
                  imitate_episodes=args.imitate_episodes, imitate_epochs=args.imitate_epochs,
                  collision_penalty=args.collision_penalty, init_from=args.init_from, n_steps=args.n_steps,
                  batch_size=args.batch_size, n_epochs=args.epochs,
                  learning_rate=args.lr, checkpoint_every=args.checkpoint_every, client=client)
    if client is not None:
        client.close()
    with open(os.path.join(args.out, "policy_results.md")) as f:
        print(f.read())
    print(f"written {args.out}/ (summary.json, policy_results.md, learning_curves.png, eval/*.csv); "
          f"{len(s['runs'])} finished runs")
    return 0
