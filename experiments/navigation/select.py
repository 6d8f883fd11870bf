"""``lmkf-gym select-checkpoint``: the best checkpoint of a training run, chosen on validation worlds.

PPO with one seed does not improve monotonically: a run's success rate can fall by ten points
between two checkpoints (``docs/results/policy_results.md``: 94 % at 301k steps, 85 % at 877k).
This command evaluates every checkpoint ``<run>/checkpoints/ckpt_<t>/`` of a run (and its
final policy) with the deterministic policy on ``--episodes`` worlds of the
``validation`` split (:data:`envs.worlds.WORLD_SPLITS`: seeds beyond both the training and the
test range, so the choice never sees a test world), on the run's own estimator and difficulty
unless given, and copies the best into ``<run>/best/`` (its data-only policy files,
:mod:`agents.policy_files`, ``config.json``, and ``selection.json`` saying which checkpoint it is
and why).

Best = the highest success rate; ties go to fewer collisions, then to the shorter mean time to
goal (the task's second measure: at 100 % success on every late checkpoint, it is what still
tells them apart), then to the earlier checkpoint (less training). Every checkpoint's validation numbers are written to ``<run>/selection.csv``
(one row a checkpoint, appended as each finishes, so an interrupted selection resumes where it
stopped). Report test-world numbers only for the selected policy, evaluated afterwards with
``lmkf-gym evaluate --policy <run>/best --world-split test``.
"""

from __future__ import annotations

import csv
import json
import os
import shutil

from lmkf_gym.experiments.cli.args import positive_int
from lmkf_gym.experiments.navigation.evaluate import evaluate
from lmkf_gym.experiments.navigation.train import checkpoint_steps, write_csv

SELECTION_FIELDS = ("checkpoint", "timesteps", "episodes", "success_rate", "collision_rate", "mean_time_to_goal_s",
                    "mean_cross_track_m")


def checkpoints(run: str) -> list[tuple[int, str]]:
    """(timesteps, path) of the run's checkpoints with their statistics, and of its final policy."""
    from lmkf_gym.agents import policy_files  # after parsing: lmkf_gym.agents imports the envs (mujoco)

    ckdir = os.path.join(run, "checkpoints")
    out = [(t, os.path.join(ckdir, f"ckpt_{t}")) for t in checkpoint_steps(ckdir)]
    done = os.path.join(run, "done.json")
    if policy_files.is_saved(run) and os.path.exists(done):
        with open(done) as f:
            steps = int(json.load(f)["timesteps"])
        if steps not in {t for t, _ in out}:
            out.append((steps, run))
    return sorted(out)


def _key(row) -> tuple:
    ttg = row["mean_time_to_goal_s"]
    ttg = float(ttg) if ttg not in ("", None) else float("inf")
    return (-float(row["success_rate"]), float(row["collision_rate"]), ttg, int(row["timesteps"]))


def select(run: str, *, episodes: int = 50, estimator: str | None = None, difficulty: int | None = None,
           workers: int = 1, verbose: bool = True) -> dict:
    """Evaluate the run's checkpoints on validation worlds and copy the best to ``<run>/best``."""
    from lmkf_gym.agents import policy_files  # after parsing: lmkf_gym.agents imports the envs (mujoco)

    cfg_path = os.path.join(run, "config.json")
    if not os.path.exists(cfg_path):
        raise ValueError(f"run {run!r} has no config.json (a directory written by `lmkf-gym train`)")
    with open(cfg_path) as f:
        config = json.load(f)
    estimator = estimator or config["estimator"]
    difficulty = int(config["difficulty"] if difficulty is None else difficulty)
    found = checkpoints(run)
    if not found:
        raise ValueError(f"run {run!r} has no checkpoints (checkpoints/ckpt_<t>/) and no finished policy "
                         f"({policy_files.SPEC_FILE})")
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    table = os.path.join(run, "selection.csv")
    rows = []
    if os.path.exists(table):
        with open(table) as f:
            rows = [r for r in csv.DictReader(f) if int(r["episodes"]) == int(episodes)]
    done = {int(r["timesteps"]) for r in rows}
    for steps, path in found:
        if steps in done:
            continue
        eps = evaluate(path, estimator, difficulty=difficulty, world_split="validation", episodes=episodes,
                       workers=workers)
        reached = [e["time_s"] for e in eps if e["success"]]
        row = dict(checkpoint=os.path.relpath(path, run), timesteps=steps, episodes=len(eps),
                   success_rate=sum(e["success"] for e in eps) / len(eps),
                   collision_rate=sum(e["collision"] for e in eps) / len(eps),
                   mean_time_to_goal_s=sum(reached) / len(reached) if reached else "",
                   mean_cross_track_m=sum(e["mean_cross_track_m"] for e in eps) / len(eps))
        rows.append(row)
        write_csv(table, SELECTION_FIELDS, rows)
        if verbose:
            print(f"[select {os.path.basename(os.path.normpath(run))}] {steps:>9,d} steps: success "
                  f"{100 * row['success_rate']:5.1f}%  collisions {100 * row['collision_rate']:5.1f}%  "
                  f"({len(eps)} validation worlds)", flush=True)
    rows = [r for r in rows if int(r["timesteps"]) in {t for t, _ in found}]
    best = min(rows, key=_key)
    src = dict((t, p) for t, p in found)[int(best["timesteps"])]
    dest = os.path.join(run, "best")
    policy_files.copy(src, dest)
    shutil.copyfile(cfg_path, os.path.join(dest, "config.json"))
    chosen = dict(checkpoint=best["checkpoint"], timesteps=int(best["timesteps"]), estimator=estimator,
                  difficulty=difficulty, world_split="validation", episodes=int(best["episodes"]),
                  success_rate=float(best["success_rate"]), collision_rate=float(best["collision_rate"]),
                  rule="highest validation success; ties: fewer collisions, then shorter mean time to goal, "
                       "then fewer timesteps",
                  candidates=len(rows))
    with open(os.path.join(dest, "selection.json"), "w") as f:
        json.dump(chosen, f, indent=1)
    if verbose:
        print(f"[select] best: {chosen['checkpoint']} ({chosen['timesteps']:,} steps, validation success "
              f"{100 * chosen['success_rate']:.0f}%, collisions {100 * chosen['collision_rate']:.0f}%) -> {dest}",
              flush=True)
    return chosen


def add_parser(sub) -> None:
    p = sub.add_parser("select-checkpoint", help="choose a training run's best checkpoint on validation worlds "
                                                 "(needs the rl extra)", description=__doc__.splitlines()[0])
    p.add_argument("run", help="a run directory of `lmkf-gym train`")
    p.add_argument("--episodes", type=positive_int, default=50, help="validation worlds per checkpoint")
    p.add_argument("--estimator", default=None, help="default: the run's own")
    p.add_argument("--difficulty", type=int, choices=(0, 1, 2), default=None, help="default: the run's own")
    p.add_argument("--workers", type=positive_int, default=1, help="evaluation processes")
    p.set_defaults(func=run)


def run(args) -> int:
    select(args.run, episodes=args.episodes, estimator=args.estimator, difficulty=args.difficulty,
           workers=args.workers)
    return 0
