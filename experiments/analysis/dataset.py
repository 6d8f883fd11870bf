"""Sweep results as a dataset: cells, per-seed values, statistics and paired ratios.

Statistics (all over the stored ``ok`` rows of one cell, one row per noise seed):

* mean and standard deviation over runs of the time-averaged position RMSE (the paper's
  figs. 4, 5: mean; fig. 6: standard deviation) and of the landmark RMSE;
* paired ratios: for estimators A and B on the same cell, R = mean(RMSE_B) / mean(RMSE_A) over
  the seeds both ran, with a 95 % percentile bootstrap interval that resamples *seeds* (pairs
  stay together; 2000 resamples, fixed generator seed, so the report is reproducible);
* consistency, the standard test (Bar-Shalom, Li and Kirubarajan 2001, sec. 5.4): at each
  step k the average NEES over the N runs, eps_bar_k = (1/N) sum_i eps_i,k, against the
  two-sided 95 % band chi2(2N)/N (:func:`lmkf.metrics.nees_bounds`, d = 2 for the (x, y)
  marginal); the fraction of steps inside the band is the statistic (about 0.95 for a
  consistent filter), the time average of eps_bar_k is given beside it for reading only
  (:func:`stepwise_nees`; needs the per-step NEES the fig. 4 / fig. 5 cells store).

``lmkf-gym results import`` rebuilds a database from a committed row export (:func:`import_rows`).

A cell is (log source, path, speed, wheelbase, noise). When the database holds results of more
than one recording of a log (the simulator changed), only the recording with the most rows is
used (the others are counted and reported).

Every row has a perception mode (:func:`perception_mode`, the field ``perception_mode``): the
landmark source and association of its configuration, plus clutter and misses when nonzero,
e.g. ``oracle`` (the paper's: simulator ids, no clutter, no miss), ``oracle-unknown-ids``,
``lidar-unknown-ids``, ``oracle-unknown-ids+clutter=1+p_miss=0.1``. The paper's tables and
figures use :meth:`Dataset.in_mode` of :data:`PAPER_MODE` only; the exports list every mode. The ``lmkf-gym results`` command is
:mod:`experiments.analysis.command`.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import re
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.sweeps import log_cache as logs_mod
from lmkf_gym.experiments.sweeps.log_cache import scenario_shown
from lmkf_gym.experiments.sweeps.plan import sweep_cells
from lmkf_gym.experiments.sweeps.store import METRICS, StoreError, open_store
from lmkf_gym.experiments.sweeps.tasks import config_hash, config_record, with_perception_mode
from lmkf_gym.lmkf.metrics import nees_bounds, upgrade_keys
from lmkf_gym.lmkf.registry import ESTIMATORS, estimator_class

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
                 "success", "cross_track_m", "time_to_goal_s", "log_source", "perception_mode", "log_digest", "config_hash",
                 "estimator_version", "error")

#: order of the estimators in tables and figures: the registry's
ORDER = ESTIMATORS
#: their labels, from each estimator class's ``label``
LABELS = {name: estimator_class(name).label for name in ESTIMATORS}


def order_key(name: str):
    return (ORDER.index(name) if name in ORDER else len(ORDER), name)


# -- perception modes -----------------------------------------------------------------------
#: the paper's perception: the simulator's landmarks with their ids, no clutter, no miss
PAPER_MODE = "oracle"
_UNKNOWN_IDS = "-unknown-ids"


def perception_mode(row) -> str:
    """The perception mode of a configuration record (a mapping: a row of the ``configs`` table
    with its config_json, or a run row joined with its configuration).

    ``<landmarks>`` + ``-unknown-ids`` when the filters associate without ids, then
    ``+clutter=N`` and ``+p_miss=P`` when the noise has false detections or misses:
    ``oracle``, ``oracle-unknown-ids``, ``lidar-unknown-ids``, ``oracle+clutter=1+p_miss=0.1``.
    The landmark source and association are the configuration's ``landmarks`` and
    ``known_association`` (config_json, written by ``experiments.sweeps.tasks.with_perception_mode``);
    without them, the suffix of ``log_source`` (``mujoco/lidar-unknown-ids``: the same fields, as
    the sweep writes them), and none means the oracle with ids. Only a text ``landmarks`` is a
    landmark source (a run's metrics hold a ``landmarks`` count).
    """
    landmarks, known = row.get("landmarks"), row.get("known_association")
    if not isinstance(landmarks, str):
        landmarks = None
    if landmarks is None or known is None:
        _, _, suffix = str(row.get("log_source") or "").partition("/")
        unknown = suffix.endswith(_UNKNOWN_IDS)
        landmarks = landmarks or (suffix[:-len(_UNKNOWN_IDS)] if unknown else suffix) or "oracle"
        known = (not unknown) if known is None else known
    mode = str(landmarks) + ("" if bool(known) else _UNKNOWN_IDS)
    for field in ("clutter_per_epoch", "p_miss"):
        value = float(row.get(field) or 0.0)
        if value:
            mode += f"+{'clutter' if field == 'clutter_per_epoch' else field}={value:g}"
    return mode


def base_source(row) -> str:
    """The log source of a row without its perception suffix (``nav/lidar-unknown-ids`` -> ``nav``)."""
    return str(row["log_source"]).partition("/")[0]


# -- loading --------------------------------------------------------------------------------
@dataclass
class Dataset:
    rows: list  # ok and failed rows of the selected recordings
    dropped: int  # rows of other recordings of the same logs (not used)
    db: str = ""  # the database they came from

    def __post_init__(self):
        for r in self.rows:
            if "perception_mode" not in r:
                r["perception_mode"] = perception_mode(r)

    def modes(self) -> list[str]:
        """The perception modes of the rows, the paper's first."""
        return sorted({r["perception_mode"] for r in self.rows}, key=_mode_key)

    def in_mode(self, mode: str = PAPER_MODE) -> "Dataset":
        """The rows of one perception mode (default: the paper's), as a dataset of the same database."""
        return Dataset([r for r in self.rows if r["perception_mode"] == mode], self.dropped, self.db)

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
        """Rows with ``status`` matching every condition; navigation rows (log_source 'nav', or
        'nav/<mode>') only when asked for with ``log_source='nav'`` or ``'nav/<mode>'`` (replay and
        nav cells share path and noise). Conditions may name any row field, e.g. ``perception_mode``."""
        out = []
        nav = str(conds.get("log_source", "")).partition("/")[0] == "nav"
        rows = self.rows
        if "estimator" in conds and "scenario" in conds and "speed_mps" in conds:
            rows = self._index().get((conds["estimator"], conds["scenario"], round(float(conds["speed_mps"]), 6)), [])
        for r in rows:
            if status and r["status"] != status:
                continue
            if (base_source(r) == "nav") != nav:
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

    def nees_curves(self, estimator, **conds) -> dict[int, np.ndarray]:
        """{seed: per-step NEES} of one estimator on one cell (seeds of ``ok`` rows with a stored
        NEES curve; empty when the cell stores none)."""
        rows = self.select(estimator=estimator, **conds)
        hashes = {r["config_hash"] for r in rows}
        if len(hashes) > 1:
            raise ValueError(f"conditions {conds} match {len(hashes)} cells; add conditions")
        if not hashes or not self.db:
            return {}
        ok = {int(r["seed"]) for r in rows}
        with open_store(self.db, readonly=True) as st:
            curves = st.nees_curves(hashes.pop(), estimator)
        return {s: c for s, c in curves.items() if s in ok}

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
        # the mode of each configuration, from its record (columns and config_json; a row's metrics
        # have a "landmarks" of their own: the number of landmarks)
        modes = {c["config_hash"]: perception_mode({**c, **json.loads(c["config_json"])}) for c in store.configs()}
    for i, r in enumerate(rows):  # metrics without a column of their own (nav outcomes, counters)
        for k, v in json.loads(r["metrics_json"]).items():
            r.setdefault(k, v)
        r["perception_mode"] = modes[r["config_hash"]]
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


@dataclass(frozen=True)
class StepwiseNees:
    """The step-by-step NEES test of one cell and estimator (see the module docstring)."""

    n_runs: int
    n_steps: int  # steps tested (those where every run's NEES is defined)
    lower: float
    upper: float
    fraction_inside: float  # of the steps, eps_bar_k inside [lower, upper]
    time_average: float  # mean over the steps of eps_bar_k (for reading only)
    fraction_above: float  # of the steps, eps_bar_k above the band (overconfident)


def stepwise_nees(curves: dict[int, np.ndarray], dim: int = 2, confidence: float = 0.95) -> StepwiseNees | None:
    """Bar-Shalom's test on per-step NEES of N runs ({seed: (K,) array}, one length).

    A step where some run's NEES is NaN (undefined: a singular covariance with a zero error,
    as at the known start) is left out; an infinite NEES (singular covariance, non-zero error)
    is kept and lies above the band.
    """
    if not curves:
        return None
    lengths = {len(c) for c in curves.values()}
    if len(lengths) != 1:
        raise ValueError(f"NEES curves of one cell have different lengths {sorted(lengths)}")
    eps = np.vstack([np.asarray(c, dtype=float) for _, c in sorted(curves.items())])
    defined = ~np.isnan(eps).any(axis=0)
    avg = eps[:, defined].mean(axis=0)
    lo, hi = nees_bounds(eps.shape[0], dim, confidence)
    if avg.size == 0:
        return StepwiseNees(eps.shape[0], 0, lo, hi, float("nan"), float("nan"), float("nan"))
    finite = avg[np.isfinite(avg)]
    return StepwiseNees(int(eps.shape[0]), int(avg.size), lo, hi, float(np.mean((avg >= lo) & (avg <= hi))),
                        float(finite.mean()) if finite.size == avg.size else float("inf"),
                        float(np.mean(avg > hi)))


# -- export ---------------------------------------------------------------------------------
def export_rows(ds: Dataset, fmt: str) -> str:
    """The rows as CSV (one line per run, every perception mode, each with its ``perception_mode``)
    or the per-cell markdown summary (:func:`markdown_summary`)."""
    rows = sorted(ds.rows, key=lambda r: (r["scenario"], r["speed_mps"], r["sigma_v_mps"], r["sigma_theta_deg"],
                                          r["compass_bias_deg"], r["hard_iron_x"], _mode_key(r["perception_mode"]),
                                          order_key(r["estimator"]), r["seed"]))
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(EXPORT_FIELDS)
        for r in rows:
            w.writerow([_fmt_csv(scenario_shown(r["scenario"]) if f == "scenario" else r.get(f)) for f in EXPORT_FIELDS])
        return buf.getvalue()
    if fmt == "markdown":
        return markdown_summary(ds)
    raise ValueError(f"unknown format {fmt!r}; valid choices: csv, markdown")


def _fmt_csv(v):
    """A float as 6 significant digits when that reads back as the same float (parameters such as
    2 or 0.1), else in full (repr), so an imported export gives the report's numbers exactly."""
    if isinstance(v, float):
        short = f"{v:.6g}"
        return short if float(short) == v or v != v else repr(v)
    return "" if v is None else v


def _mode_key(mode: str):
    return (mode != PAPER_MODE, mode)


def markdown_summary(ds: Dataset) -> str:
    """One line per (cell, estimator): runs, failures, mean +- std of RMSE, landmark RMSE, NEES, ms.

    When the rows hold more than one perception mode a ``perception`` column gives each line's
    (:func:`perception_mode`); with one mode the table is as before the modes existed."""
    groups: dict[tuple, list] = defaultdict(list)
    for r in ds.rows:
        groups[(ds.cell_key(r), r["perception_mode"], r["estimator"])].append(r)
    mixed = len(ds.modes()) > 1
    lines = ["| path | v (m/s) | sigma_v (m/s) | sigma_G = sigma_theta (deg) | bias (deg) | hard iron | "
             + ("perception | " if mixed else "") + "estimator "
             "| runs ok | failed | RMSE pos (m) mean +- std | RMSE landmarks (m) | mean NEES | ms/step |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if mixed else "")]
    order = lambda kv: (kv[0][0][1:], _mode_key(kv[0][1]), order_key(kv[0][2]))  # noqa: E731
    for (cell, mode, est), rs in sorted(groups.items(), key=order):
        c = dict(zip(CELL_FIELDS, cell))
        ok = [r for r in rs if r["status"] == "ok"]
        p, lm, ne, ms = (stat(r[m] for r in ok) for m in ("rmse_position_m", "rmse_landmarks_m", "nees_mean",
                                                           "ms_per_step"))
        lines.append(f"| {scenario_shown(c['scenario'])} | {c['speed_mps']:g} | {c['sigma_v_mps']:g} | {c['sigma_theta_deg']:g} | "
                     f"{c['compass_bias_deg']:g} | {_hi(c)} | " + (f"{mode} | " if mixed else "")
                     + f"{est} | {len(ok)} | {len(rs) - len(ok)} | "
                     f"{p.mean:.3f} +- {p.std:.3f} | {lm.mean:.3f} +- {lm.std:.3f} | {ne.mean:.2f} | {ms.mean:.3f} |")
    return "\n".join(lines) + "\n"


def _hi(c) -> str:
    return "-" if c["hard_iron_x"] == 0 and c["hard_iron_y"] == 0 else f"({c['hard_iron_x']:g}, {c['hard_iron_y']:g})"


# -- import ---------------------------------------------------------------------------------
def import_rows(csv_path, db, log_dir="out/study-logs", *, presets=("all",), source="mujoco", perception=None,
                scenario=None) -> dict:
    """Rebuild a results database from a row export (:func:`export_rows`, CSV, gzipped or not).

    The configurations are those of the presets, on every physics log of ``log_dir``
    (:func:`experiments.sweeps.log_cache.cached_logs`; recorded if there is none, e.g. the committed
    ``docs/results/logs/`` holds the logs of every committed export); a row is imported when its configuration
    hash is one of them, so a row of another recording or noise model is never mixed in (it is
    counted). ``perception`` and ``scenario`` are the sweep's overrides
    (:func:`experiments.sweeps.plan.sweep_cells`): give those the sweep was run with (e.g. the
    ``perception`` preset as is, or ``nav`` with ``landmarks="lidar"`` on a scenario file) to
    rebuild its configurations. Metrics outside the export (counters, per-step curves) are not restored; rows
    keep their estimator code version, so a later ``sweep --rerun-stale`` reruns the changed
    ones. Returns counts {imported, already_present, unmatched, other_logs}; ``other_logs``
    counts, per (log source, path, speed, log digest), the unmatched rows of a path and speed the
    presets replay that were made on a physics log ``log_dir`` does not hold (recorded by other simulator code or another MuJoCo release:
    the same path then has another digest).
    """
    opener = gzip.open if str(csv_path).endswith(".gz") else open
    with opener(csv_path, "rt", newline="") as f:
        rows = list(csv.DictReader(f))
    missing = [c for c in ("config_hash", "estimator", "seed", "status", "log_digest") if rows and c not in rows[0]]
    if missing:
        raise ValueError(f"{csv_path} is not a row export of `lmkf-gym results export`: no column(s) {missing}")
    nav_digests = {r["log_digest"] for r in rows if base_source(r) == "nav"}
    configs = {}
    cells = [c for p in presets for c in sweep_cells(p, perception, scenario)]
    logs = {}
    for c in cells:
        key = logs_mod.LogKey("mujoco" if c.kind == "nav" else source, c.scenario, c.speed_mps, 1.0)
        mode = (c.landmarks, bool(c.known_association))   # as plan_sweep records the cell
        if c.kind == "nav":
            for d in nav_digests:
                m = re.match(r"nav([0-9.]+)m-", d)
                route = float(m.group(1)) if m else 0.0
                n_steps = int(round(route / c.speed_mps / c.noise.control_period_s))
                rec = with_perception_mode(dict(config_record(key, d, n_steps, c.noise), log_source="nav"), *mode)
                configs[config_hash(rec)] = (rec, route)
            continue
        if key not in logs:
            found = [logs_mod.load_cached(p) for p in logs_mod.cached_logs(key, log_dir)]
            logs[key] = [(logs_mod.log_digest(lg), lg.n_steps)
                         for lg in found or [logs_mod.get_log(key, log_dir)[1]]]
        for digest, n_steps in logs[key]:
            rec = with_perception_mode(config_record(key, digest, n_steps, c.noise), *mode)
            configs[config_hash(rec)] = (rec, None)
    counts = dict(imported=0, already_present=0, unmatched=0, other_logs={})
    known_digests = {rec["log_digest"] for rec, _ in configs.values()}
    used_paths = {(k.source, k.scenario, float(k.speed_mps)) for k in logs}   # the paths the presets replay
    out = []
    for r in rows:
        hit = configs.get(r["config_hash"])
        if hit is None:
            counts["unmatched"] += 1
            path = (base_source(r), logs_mod.scenario_id(r.get("scenario", "")), float(r.get("speed_mps") or 0))
            if path in used_paths and r["log_digest"] not in known_digests:  # a log that log_dir does not hold
                key = (r.get("log_source", ""), r.get("scenario", ""), r.get("speed_mps", ""), r["log_digest"])
                counts["other_logs"][key] = counts["other_logs"].get(key, 0) + 1
            continue
        metrics = {}
        for k in dict.fromkeys((*METRICS, *EXPORT_METRICS, "task_cpu_s", "success", "cross_track_m",
                                "time_to_goal_s")):
            v = r.get(k, "")
            if v not in ("", None):
                metrics[k] = float(v)
        if hit[1] is not None:
            metrics["route_length_m"] = hit[1]
        out.append(dict(config_hash=r["config_hash"], estimator=r["estimator"], seed=int(r["seed"]),
                        status=r["status"], error=r.get("error") or None, runtime_s=float(r["runtime_s"] or 0.0),
                        metrics=metrics, code_version="import", estimator_version=r["estimator_version"]))
    t0 = time.time()
    with open_store(db) as st:
        st.require_content("real")
        used = {r["config_hash"] for r in out}
        st.add_configs({h: rec for h, (rec, _) in configs.items() if h in used})
        n = st.add_rows(out)
        counts["imported"], counts["already_present"] = n, len(out) - n
        st.add_sweep(started_at=t0, finished_at=time.time(), preset="import",
                     argv=f"results import --csv {csv_path} --db {db} --log-dir {log_dir}", workers="-",
                     n_planned=len(rows), n_skipped=len(out) - n + counts["unmatched"], n_ok=n, n_failed=0,
                     interrupted=0, wall_s=time.time() - t0, replay_s=0.0, log_s=0.0, code_version="import")
    return counts
