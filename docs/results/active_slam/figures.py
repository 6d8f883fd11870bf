"""The figures and tables of docs/results/active_slam.md (issue 25), from the committed CSV / JSON files.

* ``active_slam.png``: held-out test world 0 on lmkf, each agent's true trajectory coloured by the
  information gain of the surrounding 2 s (the learned explorer: lmkf seed 0 of ``FIGURE_RECIPE``
  after PPO, when its policy directory is in runs/explore/).
* ``map_error_time.png``: the map RMSE of the mapped landmarks and their number against time, mean
  over the first ``TIME_WORLDS`` test worlds, per agent on lmkf.
* The tables (printed): baselines x estimators on the 100 test worlds; the learned explorers (bc
  and after PPO) per estimator, IQM over seeds x worlds with stratified-bootstrap intervals
  (:func:`experiments.navigation.stats.iqm_ci`, rliable's estimator); the target check (learned on
  lmkf against the frontier explorer on the same worlds: paired differences).

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/figures.py            # figures + tables
    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/figures.py --tables   # tables only
"""

import csv
import glob
import json
import os
import re
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmkf_gym.envs.explore import CarExploreEnv  # noqa: E402
from lmkf_gym.experiments.navigation.explore_eval import AGENTS, run_episode  # noqa: E402
from lmkf_gym.experiments.navigation.stats import bootstrap_ci, iqm_ci  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ESTIMATORS = ("lmkf", "lmkf_corr", "ekf_compass", "ekf")
#: the learned explorers' recipes (ppo_explore.py): results in ppo/ (base) and ppo_toc/ (toc)
RECIPES = ("base", "toc")
#: the recipe whose seed-0 lmkf explorer the figures show
FIGURE_RECIPE = os.environ.get("FIGURE_RECIPE", "toc")
TIME_WORLDS = 10
#: the env's default contact penalty per step (envs.explore.CarExploreEnv) and its step (s)
COLLISION_PENALTY, DT = 10.0, 0.1


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def column(rs, key):
    return np.array([float(r[key]) for r in rs])


def fmt(est, lo, hi, f="{:.2f}"):
    return f"{f.format(est)} [{f.format(lo)}, {f.format(hi)}]"


# --- baselines ---------------------------------------------------------------------------------

def baseline_table() -> str:
    lines = ["| estimator | agent | episodes | trees within 0.5 m | fraction | map RMSE (m) | ATE (m) | "
             "area (m^2) | collisions / episode | final NEES |", "|---" * 10 + "|"]
    for est in ESTIMATORS:
        for agent in AGENTS:
            path = os.path.join(HERE, f"{agent}_{est}.json")
            if not os.path.exists(path):
                continue
            s = json.load(open(path))
            cell = lambda k, f="{:.2f}": fmt(s[f"mean_{k}"], *s["ci95"][f"mean_{k}"], f=f)  # noqa: E731
            lines.append(f"| {est} | {agent} | {s['episodes']} | {cell('trees_mapped')} | "
                         f"{cell('trees_mapped_fraction')} | {cell('map_rmse_m')} | {cell('ate_m')} | "
                         f"{cell('area_covered_m2', '{:.0f}')} | {cell('collisions')} | {cell('final_nees')} |")
    return "\n".join(lines)


def estimator_table(n: int = 10) -> str:
    """Baselines x estimators on the same first ``n`` test worlds (episodes 0..n-1, paired)."""
    lines = [f"| agent | estimator | trees within 0.5 m (mean of {n} worlds) | map RMSE (m) | ATE (m) | collisions | "
             "final NEES |", "|---" * 7 + "|"]
    for agent in AGENTS:
        for est in ESTIMATORS:
            path = os.path.join(HERE, f"{agent}_{est}.csv")
            if not os.path.exists(path):
                continue
            rs = [r for r in rows(path) if int(r["episode"]) < n]
            m = lambda k: np.nanmean(column(rs, k))  # noqa: E731
            lines.append(f"| {agent} | {est} | {m('trees_mapped'):.2f} | {m('map_rmse_m'):.3f} | {m('ate_m'):.3f} | "
                         f"{int(column(rs, 'collisions').sum())} | {m('final_nees'):.2f} |")
    return "\n".join(lines)


# --- learned explorers -------------------------------------------------------------------------

def _suffix(recipe: str) -> str:
    return "" if recipe == "base" else f"_{recipe}"


def learned_runs(stage: str, est: str, recipe: str = "base") -> dict:
    """{seed: episode rows} of the learned explorers of ``stage`` (bc / ppo) on ``est``."""
    out = {}
    for path in sorted(glob.glob(os.path.join(HERE, f"ppo{_suffix(recipe)}", f"{stage}_{est}_seed*.csv"))):
        seed = int(re.search(r"_seed(\d+)\.csv$", path).group(1))
        if os.path.exists(path[:-4] + ".json"):   # a finished evaluation
            out[seed] = rows(path)
    return out


def contact_s(rs) -> np.ndarray:
    """Seconds in contact with a tree per episode: the contact penalty's share of the return,
    (info_gain - return) / penalty steps of DT."""
    return (column(rs, "info_gain") - column(rs, "return")) / COLLISION_PENALTY * DT


def _matrix(runs: dict, key: str) -> np.ndarray:
    """(seeds, worlds) scores; every run must hold the same episodes."""
    eps = [tuple(int(r["world_seed"]) for r in rs) for rs in runs.values()]
    if len(set(eps)) != 1:
        raise ValueError("the learned runs do not hold the same test worlds")
    return np.array([contact_s(rs) if key == "contact_s" else column(rs, key) for rs in runs.values()])


def learned_table() -> str:
    lines = ["| estimator | recipe | stage | seeds | trees within 0.5 m: IQM [95 % CI] | per-seed means | "
             "collisions / episode: mean [95 % CI] | collision-free episodes | contact (s / episode) | area (m^2): IQM | "
             "map RMSE (m): mean of seeds | ATE (m): mean of seeds |", "|---" * 12 + "|"]
    for est, recipe, stage in ((e, r, s) for e in ESTIMATORS for r in RECIPES for s in ("bc", "ppo")):
        runs = learned_runs(stage, est, recipe)
        if not runs:
            continue
        trees = _matrix(runs, "trees_mapped")
        coll = _matrix(runs, "collisions")
        area = _matrix(runs, "area_covered_m2")
        c = bootstrap_ci(coll.ravel())
        rmse = np.mean([np.nanmean(column(rs, "map_rmse_m")) for rs in runs.values()])
        ate = np.mean([np.nanmean(column(rs, "ate_m")) for rs in runs.values()])
        lines.append(f"| {est} | {recipe} | {stage} | {len(runs)} | {fmt(*iqm_ci(trees))} | "
                     f"{', '.join(f'{m:.2f}' for m in trees.mean(axis=1))} | {fmt(*c)} | "
                     f"{np.mean(coll == 0):.2f} | {_matrix(runs, 'contact_s').mean():.1f} | {iqm_ci(area)[0]:.0f} | "
                     f"{rmse:.2f} | {ate:.2f} |")
    return "\n".join(lines)


def target_check(est: str = "lmkf", stage: str = "ppo", recipe: str = "base") -> str:
    """The issue's target: the learned explorer on ``est`` maps at least as many trees within 0.5 m
    as the frontier explorer on the same worlds, with no more collisions."""
    runs = learned_runs(stage, est, recipe)
    ref_path = os.path.join(HERE, f"frontier_{est}.csv")
    if not runs or not os.path.exists(ref_path):
        return f"(no {recipe} {stage} runs on {est} or no frontier_{est}.csv yet)"
    ref = rows(ref_path)
    n = min(len(ref), min(len(rs) for rs in runs.values()))
    ref = ref[:n]
    fr_trees, fr_coll = column(ref, "trees_mapped"), column(ref, "collisions")
    lines = [f"Recipe {recipe}, stage {stage}. Frontier explorer on {est}, {n} test worlds: {fr_trees.mean():.2f} trees within 0.5 m, "
             f"{int(fr_coll.sum())} collisions in total, {contact_s(ref).sum():.1f} s in contact.", "",
             "| seed | trees within 0.5 m | paired difference to frontier [95 % CI over worlds] | "
             "worlds with >= frontier's trees | collisions (sum) | episodes with a collision | contact (s, sum) | "
             "trees met | collisions met |", "|---" * 9 + "|"]
    diffs, met = [], 0
    for seed, rs in sorted(runs.items()):
        rs = rs[:n]
        if [r["world_seed"] for r in rs] != [r["world_seed"] for r in ref]:
            raise ValueError(f"seed {seed}: not the frontier's worlds")
        t, c = column(rs, "trees_mapped"), column(rs, "collisions")
        d = t - fr_trees
        diffs.append(d)
        ok_t, ok_c = d.mean() >= 0, c.sum() <= fr_coll.sum()
        met += ok_t and ok_c
        lines.append(f"| {seed} | {t.mean():.2f} | {fmt(*bootstrap_ci(d))} | {int(np.sum(d >= 0))}/{n} | "
                     f"{int(c.sum())} | {int(np.sum(c > 0))} | {contact_s(rs).sum():.0f} | {'yes' if ok_t else 'no'} | {'yes' if ok_c else 'no'} |")
    dm = np.mean(diffs, axis=0)   # per world, mean over seeds
    lines += ["", f"Over the {len(runs)} seeds: paired difference (learned - frontier, mean over seeds per world) "
              f"{fmt(*bootstrap_ci(dm))} trees; IQM of the learned explorer's trees "
              f"{fmt(*iqm_ci(np.array(diffs) + fr_trees))} against the frontier's mean {fr_trees.mean():.2f}; "
              f"seeds meeting both halves: {met}/{len(runs)}."]
    return "\n".join(lines)


# --- figures -----------------------------------------------------------------------------------

def _agents():
    """(label, agent) pairs: the baselines and, when trained, the learned lmkf explorer of seed 0."""
    out = [(a, a) for a in AGENTS]
    learned = f"runs/explore/lmkf_seed0{_suffix(FIGURE_RECIPE)}/ppo"
    if os.path.isdir(learned):
        out.append((f"learned ({FIGURE_RECIPE}, seed 0)", learned))
    return out


def trace(agent, estimator="lmkf", seed=0):
    env = CarExploreEnv(estimator, world_split="test")
    tr = []
    row = run_episode(env, agent, seed, seed, trace=tr)
    trees = np.asarray(env.scenario.landmarks)
    env.close()
    return np.array(tr, dtype=float), row, trees


def _gain_2s(t):
    """Information gain summed over the surrounding 2 s (20 steps): a step's gain sits on the
    observation epochs, which a per-step colour would hide between them."""
    return np.convolve(t[:, 3], np.ones(20), mode="same")


def trajectory_figure(agents) -> plt.Figure:
    tr = {label: trace(agent) for label, agent in agents}
    fig, axes = plt.subplots(1, len(tr), figsize=(4.5 * len(tr), 4.4), squeeze=False)
    vmax = max(np.quantile(np.abs(_gain_2s(t)), 0.98) for t, _, _ in tr.values())
    for ax, (label, (t, row, trees)) in zip(axes[0], tr.items()):
        ax.plot(trees[:, 0], trees[:, 1], "k^", ms=4)
        sc = ax.scatter(t[:, 1], t[:, 2], c=_gain_2s(t), cmap="coolwarm_r", vmin=-vmax, vmax=vmax, s=3)
        ax.set_title(f"{label}: {row['trees_mapped']}/{row['trees_total']} trees within 0.5 m, "
                     f"{row['collisions']} coll.", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0, 0].set_ylabel("y (m)")
    fig.colorbar(sc, ax=axes[0, -1], label="information gain over 2 s (nats)")
    fig.suptitle("test world 0, lmkf: true paths coloured by the estimator's information gain (blue: entropy fell), "
                 "trees black", fontsize=10)
    fig.tight_layout()
    return fig


def time_figure(agents, worlds=TIME_WORLDS) -> plt.Figure:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for label, agent in agents:
        ts = [trace(agent, seed=w)[0] for w in range(worlds)]
        k = min(len(t) for t in ts)
        time = ts[0][:k, 0]
        rmse = np.nanmean(np.array([t[:k, 4] for t in ts]), axis=0)
        mapped = np.mean(np.array([t[:k, 5] for t in ts]), axis=0)
        a1.plot(time, rmse, label=label)
        a2.plot(time, mapped, label=label)
    a1.set(xlabel="time (s)", ylabel="map RMSE of the mapped landmarks (m)", title=f"map error, mean of {worlds} test worlds")
    a2.set(xlabel="time (s)", ylabel="landmarks mapped", title=f"map size, mean of {worlds} test worlds")
    a1.legend(fontsize=8)
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    if "--tables" not in sys.argv:
        agents = _agents()
        trajectory_figure(agents).savefig(os.path.join(HERE, "active_slam.png"), dpi=80)
        time_figure(agents).savefig(os.path.join(HERE, "map_error_time.png"), dpi=80)
    print(baseline_table())
    print()
    print(estimator_table())
    print()
    print(learned_table())
    print()
    for recipe in RECIPES:
        print(target_check(recipe=recipe))
        print()
