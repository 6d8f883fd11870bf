"""The figure of docs/results/active_slam.md: one held-out test world (episode 0, lmkf), each agent's
true trajectory coloured by the information gain of the surrounding 2 s, and the map error and number of mapped
landmarks against time. Also prints the results table from the committed JSON summaries.

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/active_slam/figures.py
"""

import csv
import glob
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmkf_gym.envs.explore import CarExploreEnv  # noqa: E402
from lmkf_gym.experiments.navigation.explore_eval import AGENTS, run_episode  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def traces(estimator="lmkf", seed=0):
    out = {}
    for agent in AGENTS:
        env = CarExploreEnv(estimator, world_split="test")
        tr = []
        row = run_episode(env, agent, seed, 0, trace=tr)
        out[agent] = (np.array(tr, dtype=float), row, np.asarray(env.scenario.landmarks))
        env.close()
    return out


def _gain_2s(t):
    """Information gain summed over the surrounding 2 s (20 steps): a step's gain sits on the
    observation epochs, which a per-step colour would hide between them."""
    return np.convolve(t[:, 3], np.ones(20), mode="same")


def figure(tr) -> plt.Figure:
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    vmax = max(np.quantile(np.abs(_gain_2s(t)), 0.98) for t, _, _ in tr.values())
    for ax, (agent, (t, row, trees)) in zip(axes, tr.items()):
        ax.plot(trees[:, 0], trees[:, 1], "k^", ms=4, label="trees")
        sc = ax.scatter(t[:, 1], t[:, 2], c=_gain_2s(t), cmap="coolwarm_r", vmin=-vmax, vmax=vmax, s=3)
        ax.set_title(f"{agent}: {row['trees_mapped']}/{row['trees_total']} trees within 0.5 m")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    fig.colorbar(sc, ax=axes[2], label="information gain over 2 s (nats)")
    ax = axes[3]
    for agent, (t, _, _) in tr.items():
        ax.plot(t[:, 0], t[:, 4], label=f"{agent}: map RMSE (m)")
        ax.plot(t[:, 0], t[:, 5] / 10.0, "--", label=f"{agent}: landmarks mapped / 10")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    ax.set_title("map error and map size against time")
    fig.tight_layout()
    return fig


def table() -> str:
    lines = ["| agent | estimator | episodes | trees within 0.5 m | fraction | map RMSE (m) | ATE (m) | "
             "area (m^2) | collisions | final NEES |", "|---" * 10 + "|"]
    for path in sorted(glob.glob(os.path.join(HERE, "*.json"))):
        agent, est = os.path.basename(path)[:-5].split("_", 1) if not os.path.basename(path).startswith("info_greedy") \
            else ("info_greedy", os.path.basename(path)[len("info_greedy_"):-5])
        s = json.load(open(path))
        cell = lambda k, f="{:.2f}": (f.format(s[f"mean_{k}"]) + " [" + ", ".join(f.format(v) for v in s["ci95"][f"mean_{k}"]) + "]")  # noqa: E731,E501
        lines.append(f"| {agent} | {est} | {s['episodes']} | {cell('trees_mapped')} | {cell('trees_mapped_fraction')} | "
                     f"{cell('map_rmse_m')} | {cell('ate_m')} | {cell('area_covered_m2', '{:.0f}')} | "
                     f"{cell('collisions')} | {cell('final_nees')} |")
    return "\n".join(lines)


def estimator_table(n: int = 10) -> str:
    """Agents x estimators on the same first ``n`` test worlds (episodes 0..n-1, paired)."""
    lines = [f"| agent | estimator | trees within 0.5 m (mean of {n} worlds) | map RMSE (m) | ATE (m) | collisions | "
             "final NEES |", "|---" * 6 + "|"]
    for agent in ("frontier", "info_greedy"):
        for est in ("lmkf", "lmkf_corr", "ekf_compass", "ekf"):
            path = os.path.join(HERE, f"{agent}_{est}.csv")
            if not os.path.exists(path):
                continue
            rows = [r for r in csv.DictReader(open(path)) if int(r["episode"]) < n]
            m = lambda k: np.nanmean([float(r[k]) for r in rows])  # noqa: E731
            lines.append(f"| {agent} | {est} | {m('trees_mapped'):.2f} | {m('map_rmse_m'):.3f} | {m('ate_m'):.3f} | "
                         f"{m('collisions'):.1f} | {m('final_nees'):.2f} |")
    return "\n".join(lines)


def lmkf_paired(n: int = 30) -> str:
    """Every agent (PPO seed 0 too, when its CSV exists) on lmkf on the same first ``n`` test worlds."""
    lines = [f"| agent (lmkf, first {n} test worlds) | trees within 0.5 m | worlds with >= the frontier's trees | "
             "collisions (sum) | area (m^2) |", "|---" * 5 + "|"]
    load = lambda name: [r for r in csv.DictReader(open(os.path.join(HERE, f"{name}_lmkf.csv")))  # noqa: E731
                         if int(r["episode"]) < n]
    ref = {r["episode"]: float(r["trees_mapped"]) for r in load("frontier")}
    for agent in ("random", "frontier", "info_greedy", "ppo0"):
        if not os.path.exists(os.path.join(HERE, f"{agent}_lmkf.csv")):
            continue
        rows = load(agent)
        ge = sum(float(r["trees_mapped"]) >= ref[r["episode"]] for r in rows)
        lines.append(f"| {agent} | {np.mean([float(r['trees_mapped']) for r in rows]):.2f} | {ge}/{len(rows)} | "
                     f"{sum(int(r['collisions']) for r in rows)} | "
                     f"{np.mean([float(r['area_covered_m2']) for r in rows]):.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys
    if "--tables" not in sys.argv:
        figure(traces()).savefig(os.path.join(HERE, "active_slam.png"), dpi=90)
    print(table())
    print()
    print(estimator_table())
    print()
    print(lmkf_paired())
