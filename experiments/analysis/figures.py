"""Figures of the sweeps, laid out like the paper's figs. 3-7: one function per figure, taking
results (a :class:`experiments.analysis.dataset.Dataset`, or curves for fig. 3) and returning a
matplotlib Figure; the CLI saves them.

Conventions: a line per estimator (fixed colours, :data:`experiments.analysis.dataset.ORDER`), a panel
per speed or path; error bars are +- one standard deviation over the runs (the spread
sigma_RMSE of the paper's figs. 6 and 7) unless the caption says otherwise; the panel title
gives the number of runs (min-max over the points when they differ).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmkf_gym.experiments.sweeps.presets import (COMPASS_BIAS_DEG, HARD_IRON, NAV_SIGMAS_DEG, NAV_SPEEDS_MPS,
                                                 SIGMAS_DEG, SIGMA_V_MPS, SPEEDS_MPS)
from lmkf_gym.experiments.analysis.dataset import Dataset, LABELS, ORDER, PAPER_MODE, load, order_key, stat

#: a fixed colour and marker per estimator, by its place in the registry (lmkf.ESTIMATORS)
_PALETTE = ("tab:blue", "tab:cyan", "tab:purple", "tab:red", "tab:orange", "tab:green", "tab:olive",
            "tab:brown", "tab:gray", "tab:pink")
_SYMBOLS = ("o", "s", "v", "^", "D", "P", "x", "*", "h", "<")
COLORS = {name: _PALETTE[i % len(_PALETTE)] for i, name in enumerate(ORDER)}
MARKERS = {name: _SYMBOLS[i % len(_SYMBOLS)] for i, name in enumerate(ORDER)}
PATH_TITLES = {"closed_loop": "closed-loop path (1350 m, 139 landmarks)",
               "open_loop": "open-loop path (577 m, 63 landmarks)"}


WHITE_COMPASS = dict(compass_bias_deg=0.0, hard_iron_x=0.0, hard_iron_y=0.0)  # the paper's compass


def _style(est):
    return dict(color=COLORS.get(est, "k"), marker=MARKERS.get(est, "."), label=LABELS.get(est, est))


def _runs_label(ns) -> str:
    ns = [n for n in ns if n]
    if not ns:
        return "no runs"
    return f"{min(ns)} runs" if min(ns) == max(ns) else f"{min(ns)}-{max(ns)} runs"


def _sigma_conds(sig):
    return dict(sigma_theta_deg=sig, sigma_G_deg=sig)


def _grid_vs_sigma(ds, estimators, rows, cols, row_conds, col_conds, metric, reduce, ylabel, title,
                   col_titles, row_titles, logy=True):
    height = 3.3 * len(rows) + 0.4
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(5.2 * len(cols), height), squeeze=False,
                             sharex=True)
    for i, rv in enumerate(rows):
        for j, cv in enumerate(cols):
            ax = axes[i][j]
            ns = []
            m = metric(cv) if callable(metric) else metric
            for est in sorted(estimators, key=order_key):
                xs, ys, es, n = [], [], [], []
                for sig in SIGMAS_DEG:
                    vals = list(ds.values(m, est, **_sigma_conds(sig), **row_conds(rv), **col_conds(cv),
                                          **WHITE_COMPASS).values())
                    s = stat(vals)
                    if s.n:
                        xs.append(sig)
                        ys.append(s.mean if reduce == "mean" else s.std)
                        es.append(s.std if reduce == "mean" else 0.0)
                        n.append(s.n)
                if not xs:
                    continue
                ns += n
                if reduce == "mean":
                    ax.errorbar(xs, ys, yerr=es, capsize=3, ms=4, lw=1.2, **_style(est))
                else:
                    ax.plot(xs, ys, ms=4, lw=1.2, **_style(est))
            if logy:
                ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            ax.set_title(f"{col_titles(cv)}, {row_titles(rv)} ({_runs_label(ns)})", fontsize=9)
            if i == len(rows) - 1:
                ax.set_xlabel(r"$\sigma_G = \sigma_\theta$ (deg)")
            if j == 0:
                ax.set_ylabel(ylabel)
    handles, labels = axes[0][0].get_legend_handles_labels()
    for ax in axes.flat:
        h, lab = ax.get_legend_handles_labels()
        if len(h) > len(handles):
            handles, labels = h, lab
    if labels:
        fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.28 / height),
                   ncol=min(len(labels), 8), fontsize=8, frameon=False)
    else:
        fig.text(0.5, 0.5, "no data yet", ha="center", va="center", fontsize=14, color="0.5")
    fig.suptitle(title, y=1 - 0.05 / height, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / height))
    return fig


def fig3_rmse_over_time(curves: dict, estimators=None):
    """Position RMSE over time: ``curves[scenario][estimator] = (dt_s, {seed: errors})``.

    RMSE_k = sqrt(mean over runs of |p_hat_k - p_k|^2) (paper fig. 3; v = 2 m/s,
    sigma_v 0.2 m/s, sigma_G = sigma_theta = 2 deg).
    """
    scen = [s for s in ("closed_loop", "open_loop") if s in curves]
    fig, axes = plt.subplots(1, max(len(scen), 1), figsize=(6.5 * max(len(scen), 1), 3.8), squeeze=False)
    for ax, s in zip(axes[0], scen):
        ns = []
        for est in sorted(curves[s], key=order_key):
            if estimators and est not in estimators:
                continue
            dt, per_seed = curves[s][est]
            if not per_seed:
                continue
            n = min(len(v) for v in per_seed.values())
            E = np.stack([v[:n] for v in per_seed.values()])
            rmse = np.sqrt(np.nanmean(E ** 2, axis=0))
            ns.append(E.shape[0])
            st = _style(est)
            st.pop("marker")
            ax.plot(np.arange(n) * dt, rmse, lw=1.1, **st)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position RMSE (m)")
        ax.set_title(f"{PATH_TITLES.get(s, s)} ({_runs_label(ns)})", fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(r"Fig. 3: robot position RMSE over time, $v$ = 2 m/s, $\sigma_v$ = 0.2 m/s, "
                 r"$\sigma_G = \sigma_\theta$ = 2 deg", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def fig45_rmse_vs_noise(ds, scenario: str, estimators, figno: int):
    """Figs. 4 (closed loop) / 5 (open loop): robot and landmark RMSE against sigma_G = sigma_theta,
    a row per speed (sigma_v 0.1 m/s); error bars +- 1 std over the runs."""
    metric = {"robot": "rmse_position_m", "landmarks": "rmse_landmarks_m"}
    return _grid_vs_sigma(
        ds, estimators, SPEEDS_MPS, ("robot", "landmarks"), lambda v: dict(speed_mps=v, sigma_v_mps=0.1),
        lambda c: dict(scenario=scenario), lambda c: metric[c], "mean", "time-averaged RMSE (m)",
        f"Fig. {figno}: RMSE of a) robot position and b) landmark positions, {PATH_TITLES[scenario]}, "
        r"$\sigma_v$ = 0.1 m/s (error bars: $\pm$1 std over runs)",
        lambda c: f"{c} RMSE", lambda v: f"v = {v:g} m/s")


def fig6_rmse_spread(ds, estimators):
    """Fig. 6: standard deviation over the runs of the robot RMSE, a column per path, a row per speed."""
    return _grid_vs_sigma(
        ds, estimators, SPEEDS_MPS, ("closed_loop", "open_loop"), lambda v: dict(speed_mps=v, sigma_v_mps=0.1),
        lambda s: dict(scenario=s), "rmse_position_m", "std", r"$\sigma_{RMSE}$ (m)",
        r"Fig. 6: $\sigma_{RMSE}$ of the robot position over the runs, $\sigma_v$ = 0.1 m/s",
        lambda s: s.replace("_", " "), lambda v: f"v = {v:g} m/s")


def fig7_speed_noise(ds, estimators):
    """Fig. 7: robot RMSE (error bars +- 1 std = sigma_RMSE) at v = 2 m/s, a row per sigma_v."""
    return _grid_vs_sigma(
        ds, estimators, SIGMA_V_MPS, ("closed_loop", "open_loop"), lambda sv: dict(speed_mps=2.0, sigma_v_mps=sv),
        lambda s: dict(scenario=s), "rmse_position_m", "mean", "robot RMSE (m)",
        r"Fig. 7: robot RMSE at v = 2 m/s for $\sigma_v$ = 0.1-0.4 m/s (error bars: $\pm$1 std = "
        r"$\sigma_{RMSE}$)", lambda s: s.replace("_", " "), lambda sv: rf"$\sigma_v$ = {sv:g} m/s")


def fig_compass_bias(ds, estimators):
    """Beyond the paper: robot RMSE against a constant compass bias and a hard-iron offset
    (v = 2 m/s, Table 1 noise; the filters assume white compass noise)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), squeeze=False)
    base = dict(speed_mps=2.0, sigma_v_mps=0.1, sigma_theta_deg=1.0, sigma_G_deg=1.0)
    for ax, s in zip(axes[0], ("closed_loop", "open_loop")):
        ns = []
        for est in sorted(estimators, key=order_key):
            xs, ys, es = [], [], []
            for b in COMPASS_BIAS_DEG:
                st = stat(ds.values("rmse_position_m", est, scenario=s, compass_bias_deg=b, hard_iron_x=0.0,
                                    hard_iron_y=0.0, **base).values())
                if st.n:
                    xs.append(b)
                    ys.append(st.mean)
                    es.append(st.std)
                    ns.append(st.n)
            for k, h in enumerate(HARD_IRON):
                st = stat(ds.values("rmse_position_m", est, scenario=s, compass_bias_deg=0.0, hard_iron_x=h[0],
                                    hard_iron_y=h[1], **base).values())
                if st.n:
                    xs.append(6.5 + k)
                    ys.append(st.mean)
                    es.append(st.std)
                    ns.append(st.n)
            if xs:
                ax.errorbar(xs, ys, yerr=es, capsize=3, ms=4, lw=0, elinewidth=1, **_style(est))
                nb = sum(1 for x in xs if x <= 5)
                ax.plot(xs[:nb], ys[:nb], color=COLORS.get(est, "k"), lw=1)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xticks(list(COMPASS_BIAS_DEG) + [6.5 + k for k in range(len(HARD_IRON))])
        ax.set_xticklabels([f"{b:g}" for b in COMPASS_BIAS_DEG] + [f"HI {h[0]:g}" for h in HARD_IRON])
        ax.set_xlabel("constant compass bias (deg) | hard-iron offset (fraction of the field)")
        ax.set_ylabel("robot RMSE (m)")
        ax.set_title(f"{PATH_TITLES[s]} ({_runs_label(ns)})", fontsize=9)
    if axes[0][0].get_legend_handles_labels()[1]:
        axes[0][0].legend(fontsize=7, ncol=2)
    fig.suptitle(r"Compass bias and hard iron (v = 2 m/s, $\sigma_G = \sigma_\theta$ = 1 deg; error bars "
                 r"$\pm$1 std)", fontsize=10)
    fig.tight_layout()
    return fig


def fig_nav(ds, estimators):
    """Beyond the paper: closed-loop navigation on the estimate (the waypoint follower acts on
    each estimator's pose): success rate and mean true cross-track error against
    sigma_G = sigma_theta, a column per speed."""
    fig, axes = plt.subplots(2, len(NAV_SPEEDS_MPS), figsize=(4.6 * len(NAV_SPEEDS_MPS), 6.4), squeeze=False,
                             sharex=True)
    for j, v in enumerate(NAV_SPEEDS_MPS):
        ns = []
        for est in sorted(estimators, key=order_key):
            xs, sr, ct, ce = [], [], [], []
            for sig in NAV_SIGMAS_DEG:
                cond = dict(log_source="nav", speed_mps=v, **_sigma_conds(sig))
                succ = list(ds.values("success", est, **cond).values())
                if not succ:
                    continue
                cts = stat(ds.values("cross_track_m", est, **cond).values())
                xs.append(sig)
                sr.append(100 * float(np.mean(succ)))
                ct.append(cts.mean)
                ce.append(cts.std)
                ns.append(len(succ))
            if xs:
                axes[0][j].plot(xs, sr, ms=4, lw=1.2, **_style(est))
                axes[1][j].errorbar(xs, ct, yerr=ce, capsize=3, ms=4, lw=1.2, **_style(est))
        axes[0][j].set_title(f"v = {v:g} m/s ({_runs_label(ns)})", fontsize=9)
        axes[0][j].set_ylim(-5, 105)
        axes[1][j].set_yscale("log")
        axes[1][j].set_xlabel(r"$\sigma_G = \sigma_\theta$ (deg)")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("success rate (%)")
    axes[1][0].set_ylabel("mean |cross-track error| (m)")
    if axes[0][0].get_legend_handles_labels()[1]:
        axes[0][0].legend(fontsize=7, ncol=2)
    fig.suptitle("Navigation on the estimate (CarSlamNav, waypoint follower; error bars +-1 std)", fontsize=10)
    fig.tight_layout()
    return fig


def fig3_curves(store, ds, estimators=None) -> dict:
    """The fig. 3 curves from the store: {scenario: {estimator: (dt_s, {seed: errors})}}."""
    out = {}
    cells = {(r["scenario"], r["config_hash"]) for r in ds.select(speed_mps=2.0, sigma_v_mps=0.2,
                                                                 sigma_theta_deg=2.0, sigma_G_deg=2.0,
                                                                 compass_bias_deg=0.0, hard_iron_x=0.0)}
    for scenario, h in cells:
        dt = store.curve_dt(h)
        if dt is None:
            continue
        cur = store.curves(h)
        out[scenario] = {e: (dt, v) for e, v in cur.items() if not estimators or e in estimators}
    return out


def figures_for_preset(preset: str, store, estimators=None, ds=None):
    """[(name, Figure)] of a preset from the store (the sweep CLI saves them).

    The figures are the paper's: only rows of its perception mode (oracle landmarks with ids, no
    clutter, no miss; :meth:`experiments.analysis.dataset.Dataset.in_mode`) are plotted, from
    ``ds`` (default: the store's rows), so rows of other modes in the same database never enter."""
    if ds is None:
        ds = store if isinstance(store, Dataset) else load(store.path)
    ds = ds.in_mode(PAPER_MODE)
    est = estimators or ds.estimators()
    out = []
    if preset in ("fig3", "all"):
        curves = fig3_curves(store, ds, est)
        if curves:
            out.append(("fig3_rmse_over_time", fig3_rmse_over_time(curves, est)))
    if preset in ("fig4", "all"):
        out.append(("fig4_closed_loop_rmse", fig45_rmse_vs_noise(ds, "closed_loop", est, 4)))
    if preset in ("fig5", "all"):
        out.append(("fig5_open_loop_rmse", fig45_rmse_vs_noise(ds, "open_loop", est, 5)))
    if preset in ("fig6", "all"):
        out.append(("fig6_rmse_spread", fig6_rmse_spread(ds, est)))
    if preset in ("fig7", "all"):
        out.append(("fig7_speed_noise", fig7_speed_noise(ds, est)))
    if preset in ("compass-bias", "all"):
        out.append(("compass_bias", fig_compass_bias(ds, est)))
    if preset in ("nav", "all") and any(r["log_source"] == "nav" for r in ds.rows):
        out.append(("nav_closed_loop", fig_nav(ds, est)))
    return out


def close(fig) -> None:
    plt.close(fig)


__all__ = ["fig3_rmse_over_time", "fig45_rmse_vs_noise", "fig6_rmse_spread", "fig7_speed_noise",
           "fig_compass_bias", "fig_nav", "figures_for_preset", "math"]
