"""Sweep results as a dataset: cells, per-seed values, statistics and paired ratios.

Statistics (all over the stored ``ok`` rows of one cell, one row per noise seed):

* mean and standard deviation over runs of the time-averaged position RMSE (the paper's
  figs. 4, 5: mean; fig. 6: standard deviation) and of the landmark RMSE;
* paired ratios: for estimators A and B on the same cell, R = mean(RMSE_B) / mean(RMSE_A) over
  the seeds both ran, with a 95 % percentile bootstrap interval that resamples *seeds* (pairs
  stay together; 2000 resamples, fixed generator seed, so the report is reproducible);
* mean NEES over runs with the two-sided 95 % chi-square band of the N-run average
  (:func:`lmkf.metrics.nees_bounds`, d = 2 for the (x, y) marginal).

A cell is (log source, path, speed, wheelbase, noise). When the database holds results of more
than one recording of a log (the simulator changed), only the recording with the most rows is
used (the others are counted and reported). The ``lmkf-gym results`` command is
:mod:`experiments.analysis.command`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.sweeps.store import StoreError, open_store
from lmkf.metrics import upgrade_keys
from lmkf.registry import ESTIMATORS, estimator_class

CELL_FIELDS = ("log_source", "scenario", "speed_mps", "wheelbase_m", "sigma_v_mps", "sigma_G_deg",
               "sigma_theta_deg", "sigma_r_m", "sigma_phi_deg", "compass_bias_deg", "hard_iron_x",
               "hard_iron_y", "p_miss", "clutter_per_epoch")
#: metrics of the row export: the stored columns under their row names, then the trajectory
#: errors named after their alignment (lmkf.metrics.trajectory_metrics) and the smoother's batch
EXPORT_METRICS = ("rmse_position_m", "max_position_error_m", "rmse_landmarks_m", "nees_mean", "ms_per_step",
                  "ate_none_m", "ate_se2_m", "rpe_10m_m", "rpe_10m_heading_rad", "rpe_frame_m",
                  "rpe_frame_heading_rad", "batch_rmse_position_m", "batch_rmse_landmarks_m")
EXPORT_FIELDS = ("scenario", "speed_mps", "sigma_v_mps", "sigma_G_deg", "sigma_theta_deg", "compass_bias_deg",
                 "hard_iron_x", "hard_iron_y", "estimator", "seed", "status", *EXPORT_METRICS, "runtime_s", "task_cpu_s",
                 "success", "cross_track_m", "time_to_goal_s", "log_source", "log_digest", "config_hash",
                 "estimator_version", "error")

#: order of the estimators in tables and figures: the registry's
ORDER = ESTIMATORS
#: their labels, from each estimator class's ``label``
LABELS = {name: estimator_class(name).label for name in ESTIMATORS}


def order_key(name: str):
    return (ORDER.index(name) if name in ORDER else len(ORDER), name)


# -- loading --------------------------------------------------------------------------------
@dataclass
class Dataset:
    rows: list  # ok and failed rows of the selected recordings
    dropped: int  # rows of other recordings of the same logs (not used)
    db: str = ""  # the database they came from

    def cell_key(self, r) -> tuple:
        return tuple(r[f] for f in CELL_FIELDS)

    def _index(self):
        idx = self.__dict__.get("_idx")
        if idx is None:
            idx = defaultdict(list)
            for r in self.rows:
                idx[(r["estimator"], r["scenario"], round(float(r["speed_mps"]), 6))].append(r)
            self.__dict__["_idx"] = idx
        return idx

    def select(self, status="ok", **conds) -> list:
        """Rows with ``status`` matching every condition; navigation rows (log_source 'nav') only
        when asked for with ``log_source='nav'`` (replay and nav cells share path and noise)."""
        out = []
        nav = conds.get("log_source") == "nav"
        rows = self.rows
        if "estimator" in conds and "scenario" in conds and "speed_mps" in conds:
            rows = self._index().get((conds["estimator"], conds["scenario"], round(float(conds["speed_mps"]), 6)), [])
        for r in rows:
            if status and r["status"] != status:
                continue
            if (r["log_source"] == "nav") != nav:
                continue
            if all(_match(r[k], v) for k, v in conds.items()):
                out.append(r)
        return out

    def values(self, metric, estimator, **conds) -> dict[int, float]:
        """{seed: metric} of one estimator on the cells matching ``conds`` (must be one cell)."""
        rows = self.select(estimator=estimator, **conds)
        cells = {self.cell_key(r) for r in rows}
        if len(cells) > 1:
            raise ValueError(f"conditions {conds} match {len(cells)} cells; add conditions")
        return {int(r["seed"]): r[metric] for r in rows if r.get(metric) is not None}

    def n_failed(self, estimator, **conds) -> int:
        return len(self.select(status="failed", estimator=estimator, **conds))

    def estimators(self) -> list[str]:
        return sorted({r["estimator"] for r in self.rows}, key=order_key)


def _match(value, want) -> bool:
    if isinstance(want, float) or isinstance(value, float):
        return value is not None and math.isclose(float(value), float(want), rel_tol=1e-9, abs_tol=1e-9)
    return value == want


def load(db) -> Dataset:
    """All rows of ``db`` joined with their configuration, one recording per log."""
    with open_store(db, readonly=True) as store:
        rows = store.rows()
    for i, r in enumerate(rows):  # metrics without a column of their own (nav outcomes, counters)
        for k, v in json.loads(r["metrics_json"]).items():
            r.setdefault(k, v)
        rows[i] = upgrade_keys(r)     # old databases: mae_position_m -> max_position_error_m
    counts: dict[tuple, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for r in rows:
        counts[(r["log_source"], r["scenario"], r["speed_mps"], r["wheelbase_m"])][r["log_digest"]] += 1
    chosen = {k: max(v.items(), key=lambda kv: kv[1])[0] for k, v in counts.items()}
    keep = [r for r in rows if chosen[(r["log_source"], r["scenario"], r["speed_mps"], r["wheelbase_m"])]
            == r["log_digest"]]
    return Dataset(keep, len(rows) - len(keep), str(db))


# -- statistics -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Stat:
    n: int
    mean: float
    std: float

    @property
    def ci95(self) -> float:
        """Half width of the normal 95 % interval of the mean."""
        return 1.96 * self.std / math.sqrt(self.n) if self.n > 1 else float("nan")


def stat(values) -> Stat:
    v = np.asarray(list(values), dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Stat(0, float("nan"), float("nan"))
    return Stat(int(v.size), float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan"))


@dataclass(frozen=True)
class Ratio:
    n: int
    ratio: float
    lo: float
    hi: float

    def fmt(self, digits=2) -> str:
        if self.n == 0 or not math.isfinite(self.ratio):
            return "n/a"
        return f"{self.ratio:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def paired_ratio(num: dict[int, float], den: dict[int, float], n_boot: int = 2000, seed: int = 12345) -> Ratio:
    """mean(num) / mean(den) over the seeds in both, with a paired bootstrap 95 % interval."""
    seeds = sorted(set(num) & set(den))
    a = np.array([num[s] for s in seeds], dtype=float)
    b = np.array([den[s] for s in seeds], dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    n = a.size
    if n == 0 or b.sum() <= 0:
        return Ratio(n, float("nan"), float("nan"), float("nan"))
    r = a.mean() / b.mean()
    if n < 2:
        return Ratio(n, float(r), float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    boots = a[idx].mean(axis=1) / b[idx].mean(axis=1)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return Ratio(n, float(r), float(lo), float(hi))


def nees_band(n_runs: int) -> tuple[float, float]:
    from lmkf.metrics import nees_bounds
    return nees_bounds(max(int(n_runs), 1), 2)


# -- export ---------------------------------------------------------------------------------
def export_rows(ds: Dataset, fmt: str) -> str:
    rows = sorted(ds.rows, key=lambda r: (r["scenario"], r["speed_mps"], r["sigma_v_mps"], r["sigma_theta_deg"],
                                          r["compass_bias_deg"], r["hard_iron_x"], order_key(r["estimator"]),
                                          r["seed"]))
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(EXPORT_FIELDS)
        for r in rows:
            w.writerow([_fmt_csv(r.get(f)) for f in EXPORT_FIELDS])
        return buf.getvalue()
    if fmt == "markdown":
        return markdown_summary(ds)
    raise ValueError(f"unknown format {fmt!r}; valid choices: csv, markdown")


def _fmt_csv(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else v


def markdown_summary(ds: Dataset) -> str:
    """One line per (cell, estimator): runs, failures, mean +- std of RMSE, landmark RMSE, NEES, ms."""
    groups: dict[tuple, list] = defaultdict(list)
    for r in ds.rows:
        groups[(ds.cell_key(r), r["estimator"])].append(r)
    lines = ["| path | v (m/s) | sigma_v (m/s) | sigma_G = sigma_theta (deg) | bias (deg) | hard iron | estimator "
             "| runs ok | failed | RMSE pos (m) mean +- std | RMSE landmarks (m) | mean NEES | ms/step |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (cell, est), rs in sorted(groups.items(), key=lambda kv: (kv[0][0][1:], order_key(kv[0][1]))):
        c = dict(zip(CELL_FIELDS, cell))
        ok = [r for r in rs if r["status"] == "ok"]
        p, lm, ne, ms = (stat(r[m] for r in ok) for m in ("rmse_position_m", "rmse_landmarks_m", "nees_mean",
                                                           "ms_per_step"))
        lines.append(f"| {c['scenario']} | {c['speed_mps']:g} | {c['sigma_v_mps']:g} | {c['sigma_theta_deg']:g} | "
                     f"{c['compass_bias_deg']:g} | {_hi(c)} | {est} | {len(ok)} | {len(rs) - len(ok)} | "
                     f"{p.mean:.3f} +- {p.std:.3f} | {lm.mean:.3f} +- {lm.std:.3f} | {ne.mean:.2f} | {ms.mean:.3f} |")
    return "\n".join(lines) + "\n"


def _hi(c) -> str:
    return "-" if c["hard_iron_x"] == 0 and c["hard_iron_y"] == 0 else f"({c['hard_iron_x']:g}, {c['hard_iron_y']:g})"
