"""RESULTS.md: the paper's claims next to our measurements, from the sweep database.

Written by ``lmkf-gym results report``. Every table and figure is computed here from the stored
rows, with the run count of each cell; the one hand-written part is the summary spliced in
from ``docs/results/notes.md`` (marked as such in the report), which may quote only numbers
that a table of the report shows or that a recorded command reproduces. The claims and their
verdict rules are :mod:`experiments.analysis.claims`; the row export refuses to overwrite a
committed export with fewer runs (:func:`check_csv_overwrite`).
"""

from __future__ import annotations

import csv
import datetime as _dt
import glob
import gzip
import io
import json as _json
import math
import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from lmkf_gym.experiments.analysis import figures, notes_check
from lmkf_gym.experiments.analysis.claims import (FLAT, OPEN_LOOP_CLAIMS, OUR_LMKF, PAPER_BASELINES, PAPER_LMKF, PATHS,
                                                  closed_loop_claim, conditions, flat_claim, grid_cells, ratio_cells,
                                                  ratio_claim, runs_range, sigma_conditions, sigma_curves,
                                                  sigma_v_curves, speed_curves, spread_claim)
from lmkf_gym.experiments.analysis.dataset import (LABELS, PAPER_MODE, Dataset, base_source, export_rows,
                                                   markdown_summary, order_key, paired_ratio, perception_mode, stat,
                                                   stepwise_nees)
from lmkf_gym.experiments.sweeps.log_cache import LogKey, log_digest, newest_cached
from lmkf_gym.experiments.sweeps.presets import (COMPASS_BIAS_DEG, HARD_IRON, NAV_SIGMAS_DEG, NAV_SPEEDS_MPS, PRESETS,
                                                 SIGMAS_DEG, SIGMA_V_MPS, SMOOTHER_SIGMAS_DEG, SMOOTHER_SPEEDS_MPS,
                                                 SPEEDS_MPS, preset_cells)
from lmkf_gym.experiments.sweeps.store import open_store
from lmkf_gym.experiments.sweeps.tasks import Task, estimator_version, replay_task, with_perception_mode
from lmkf_gym.lmkf.log import SensorLog
from lmkf_gym.lmkf.noise import NoiseConfig

# -- report ---------------------------------------------------------------------------------
def _fmt(x, d=2):
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{d}f}"


def cell_table(ds, cells, estimators, metric="rmse_position_m", what="mean"):
    head = "| v (m/s) | sigma (deg) | " + " | ".join(LABELS.get(e, e) for e in estimators) + " | runs |"
    lines = [head, "|" + "---|" * (len(estimators) + 3)]
    for v, s, cond in cells:
        vals, ns = [], []
        for e in estimators:
            st = stat(ds.values(metric, e, **cond).values())
            ns.append(st.n)
            if not st.n:
                vals.append("-")
            elif what == "mean":
                vals.append(f"{st.mean:.3f} +- {st.std:.3f}" if st.n > 1 else f"{st.mean:.3f}")
            else:
                vals.append(f"{st.std:.3f}")
        if any(ns):
            lines.append(f"| {v:g} | {s:g} | " + " | ".join(vals) + f" | {runs_range(ns)} |")
    return "\n".join(lines)


def ratio_table(ds, cells, estimators, ref=None):
    ref = ref or PAPER_LMKF
    ests = [e for e in estimators if e != ref]
    head = "| v (m/s) | sigma (deg) | " + " | ".join(f"{LABELS.get(e, e)} / {LABELS[ref]}" for e in ests) + " | runs |"
    lines = [head, "|" + "---|" * (len(ests) + 3)]
    for v, s, cond in cells:
        cols, ns = [], []
        for e in ests:
            r = paired_ratio(ds.values("rmse_position_m", e, **cond), ds.values("rmse_position_m", ref, **cond))
            cols.append(r.fmt())
            ns.append(r.n)
        if any(ns):
            lines.append(f"| {v:g} | {s:g} | " + " | ".join(cols) + f" | {runs_range(ns)} |")
    return "\n".join(lines)


def timing_section(ds: Dataset, sweeps, logs_info) -> list[str]:
    out = []
    wall, cpu = defaultdict(list), defaultdict(list)
    for r in ds.select():
        if r["log_source"] == "nav":
            continue
        k = (r["scenario"], r["speed_mps"], r["estimator"])
        wall[k].append(r["runtime_s"])
        if r.get("task_cpu_s") is not None:
            cpu[k].append(r["task_cpu_s"])
    ests = sorted({k[2] for k in wall}, key=order_key)
    out.append("Mean time of one replay in the sweep's worker processes, wall / CPU seconds (CPU where "
               "measured; the wall time includes the contention of the shared 2-core machine):\n")
    out.append("| path | v (m/s) | steps | " + " | ".join(LABELS.get(e, e) for e in ests) + " |")
    out.append("|" + "---|" * (len(ests) + 3))
    steps = {(r["scenario"], r["speed_mps"]): r["n_steps"] for r in ds.rows}

    def cell(k):
        if k not in wall:
            return "-"
        c = f"{np.mean(cpu[k]):.2f}" if cpu.get(k) else "?"
        return f"{np.mean(wall[k]):.2f} / {c}"

    for scenario in PATHS:
        for v in SPEEDS_MPS:
            if not any((scenario, v, e) in wall for e in ests):
                continue
            cols = [cell((scenario, v, e)) for e in ests]
            out.append(f"| {scenario} | {v:g} | {steps.get((scenario, v), '?')} | " + " | ".join(cols) + " |")
    # fig4 budget: full grid = 5 sigmas x 50 runs x every estimator on the 3 closed-loop logs
    cost_cpu = cost_wall = 0.0
    missing = []
    for v in SPEEDS_MPS:
        for e in ests:
            k = ("closed_loop", v, e)
            if k in wall:
                cost_wall += 5 * 50 * float(np.mean(wall[k]))
                cost_cpu += 5 * 50 * float(np.mean(cpu[k] if cpu.get(k) else wall[k]))
            else:
                missing.append(f"{e}@{v:g}")
    phys = sum(s for (scen, _v), s in logs_info.items() if scen == "closed_loop")
    out.append("")
    out.append(f"**Full fig4 grid** (3 speeds x 5 noise levels x 50 runs x {len(ests)} estimators = "
               f"{3 * 5 * 50 * len(ests)} replays), extrapolated from these means: {cost_cpu / 3600:.2f} CPU-hours, "
               f"i.e. **about {cost_cpu / 2 / 60:.0f} min on 2 dedicated cores** (the issue's target: 60 min); "
               f"at the contended wall times measured here it is {cost_wall / 2 / 60:.0f} min"
               + (f" (estimators without closed-loop timings left out: {', '.join(missing)})" if missing else "")
               + f". Physics: the 3 closed-loop logs took {phys:.1f} s to record, once; the split is "
                 f"{phys / max(phys + cost_cpu, 1e-9) * 100:.2f} % physics and "
                 f"{cost_cpu / max(phys + cost_cpu, 1e-9) * 100:.2f} % filters.")
    if sweeps:
        out.append("")
        out.append("Sweep invocations recorded in the database:\n")
        out.append("| started (UTC) | preset | ran ok | failed | skipped | wall (min) | worker time (min) | interrupted |")
        out.append("|---|---|---|---|---|---|---|---|")
        for s in sweeps:
            t = _dt.datetime.fromtimestamp(s["started_at"], _dt.timezone.utc).strftime("%H:%M")
            out.append(f"| {t} | {s['preset']} | {s['n_ok']} | {s['n_failed']} | {s['n_skipped']} | "
                       f"{s['wall_s'] / 60:.1f} | {s['replay_s'] / 60:.1f} | {'yes' if s['interrupted'] else 'no'} |")
    return out


#: the columns of the row export that identify a run (the rest are its measurements)
RUN_KEY_FIELDS = ("scenario", "speed_mps", "sigma_v_mps", "sigma_G_deg", "sigma_theta_deg", "compass_bias_deg",
                  "hard_iron_x", "hard_iron_y", "estimator", "seed", "log_source", "log_digest", "config_hash")


class CsvOverwriteError(ValueError):
    """The row export exists and holds runs that the database being reported does not."""


def _read_csv_text(path) -> str:
    if str(path).endswith(".gz"):
        with gzip.open(path, "rt") as f:
            return f.read()
    return Path(path).read_text()


def _run_keys(text: str) -> set:
    reader = csv.DictReader(io.StringIO(text))
    fields = [f for f in RUN_KEY_FIELDS if f in (reader.fieldnames or ())]
    return {tuple(r[f] for f in fields) if fields else tuple(r.values()) for r in reader}


def check_csv_overwrite(csv_path, new_text: str, *, db, force=False) -> None:
    """Refuse to replace an existing row export by one that would lose runs.

    The committed study export (``docs/results/sweep_rows.csv.gz``) is rewritten freely from a
    database that holds every run it lists (the same study database, or a larger one); a report
    of a smaller or different database would silently drop committed data, so it raises
    :class:`CsvOverwriteError` unless ``force``. A file that cannot be read as a row export
    counts as foreign too.
    """
    path = Path(csv_path)
    if force or not path.exists():
        return
    try:
        old = _run_keys(_read_csv_text(path))
    except (OSError, UnicodeDecodeError, EOFError, ValueError) as exc:
        raise CsvOverwriteError(f"--csv {path} exists and is not a readable row export ({exc}); refusing to "
                                "overwrite it: give --csv PATH to write elsewhere, or --force") from None
    lost = old - _run_keys(new_text)
    if lost:
        raise CsvOverwriteError(f"--csv {path} holds {len(old)} runs, {len(lost)} of which are not in the rows "
                                f"this report of {db} uses: refusing to overwrite it (a smaller or other "
                                "database, or rows the report no longer uses, e.g. an older recording of "
                                "cells rerun since); give --csv PATH to write elsewhere, or --force to overwrite")


def write_report(ds: Dataset, *, db, out="RESULTS.md", figures_dir="docs/figures", csv_path=None,
                 store=None, extra_sections=(), notes=None, force=False):
    """Write ``out`` and its figures; with ``csv_path``, the row export and ``sweep_summary.md`` beside it.

    The paper's sections (set-up, claims, open questions, figs. 3-7, navigation, compass bias,
    smoother, compute budget) and the figures use only the rows of the paper's perception mode
    (:data:`~experiments.analysis.dataset.PAPER_MODE`: oracle landmarks with ids, no clutter, no
    miss), so rows of an overridden sweep (``sweep --landmarks lidar`` ...) in the same database
    change none of them; the status counts each preset's cells in their own modes (the
    ``perception`` preset's three), and the row export and summary list every mode.

    An existing ``csv_path`` holding runs that ``ds`` lacks is not overwritten unless ``force``
    (:func:`check_csv_overwrite`); that check runs before anything is written.
    """
    csv_text = None
    if csv_path:
        csv_text = export_rows(ds, "csv")
        check_csv_overwrite(csv_path, csv_text, db=db, force=force)
    paper = ds.in_mode(PAPER_MODE)
    figures_dir = Path(figures_dir)
    figures_dir.mkdir(parents=True, exist_ok=True)
    with open_store(db, readonly=True) as st:
        sweeps = st.sweeps()
        fig_list = figures.figures_for_preset("all", st, estimators=paper.estimators(), ds=paper)
    rel = lambda p: Path(p).resolve().relative_to(Path(out).resolve().parent).as_posix()  # noqa: E731
    fig_paths = {}
    for name, fig in fig_list:
        path = figures_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        figures.close(fig)
        fig_paths[name] = rel(path)
    summary_path = None
    if csv_path:
        Path(csv_path).parent.mkdir(parents=True, exist_ok=True)
        text = csv_text
        if str(csv_path).endswith(".gz"):
            with gzip.open(csv_path, "wt", compresslevel=9) as f:
                f.write(text)
        else:
            Path(csv_path).write_text(text)
        summary_path = Path(csv_path).parent / "sweep_summary.md"
        summary_path.write_text(markdown_summary(ds))
    logs_info = {}
    for r in paper.rows:
        logs_info[(r["scenario"], r["speed_mps"])] = 0.0
    logs_info.update(_log_record_seconds(paper))
    ests = paper.estimators()
    n_ok, n_failed = len(ds.select()), len(ds.select(status="failed"))
    nav = [r["status"] for r in ds.rows if base_source(r) == "nav"]   # episodes of every perception mode
    n_nav, n_nav_failed = nav.count("ok"), nav.count("failed")
    n_other = len(ds.rows) - len(paper.rows)
    L = []
    w = L.append
    w("# Results: the paper's simulation study (Section 3.1, figs. 3-7), reproduced\n")
    w(f"Generated by `lmkf-gym results report --db {db}` on "
      f"{_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} from {n_ok} finished replays and "
      f"{n_nav} navigation episodes ({n_failed + n_nav_failed} failed runs stored){'; ' + str(ds.dropped) + ' rows of older log recordings not used' if ds.dropped else ''}"
      f"{_other_modes_note(ds, n_other)}. "
      "Every table and figure below is computed from the stored rows by `experiments/analysis/report.py`; each "
      "table gives its run counts. The summary is the one hand-written part (spliced in from "
      f"`{notes}`); it quotes only numbers that a table below shows or that a recorded command prints."
      + (f" The rows used are exported in [`{csv_path}`]({rel(csv_path)}) (one line per run, gzipped CSV; "
         f"`lmkf-gym results export` writes it from the database) and [`{summary_path}`]({rel(summary_path)}) "
         "(per-cell summary)." if csv_path else "") + "\n")
    for section in extra_sections:
        w(section)
    notes_at = None
    if notes and Path(notes).exists():
        notes_at = len(L)
        w(Path(notes).read_text().rstrip() + "\n")
    L += other_results_section(Path(out).parent, exclude=(notes, csv_path, summary_path))
    L += status_section(ds, sweeps, db)
    L += setup_section(paper)
    L += claims_section(paper)
    L += open_questions_section(paper)
    L += figure_sections(paper, ests, fig_paths)
    if "isam2" in ests:
        w("## The smoothing reference (iSAM2)\n")
        w("Each filter against `isam2` on the same data (docs/evaluation.md): its causal estimate (what "
          "replay records) and the batch optimum of the whole run. Ratios are paired (same seeds).\n")
        L += smoother_section(paper)
    w("## Compute budget\n")
    L += timing_section(paper, sweeps, logs_info)
    w("")
    if notes_at is not None:   # the summary's numbers against the sections and pages it cites
        missing = notes_check.unsupported(L[notes_at], "\n".join(L[:notes_at] + L[notes_at + 1:]),
                                          roots=(Path(out).parent, "."))
        if missing:
            L.insert(notes_at + 1, notes_check.warning(missing))
            print(f"warning: {len(missing)} numbers of {notes} are not in the data they cite "
                  f"(listed under the summary of {out})", file=sys.stderr)
    Path(out).write_text("\n".join(L) + "\n")
    return out


def _other_modes_note(ds, n_other) -> str:
    """The header's clause on rows of other perception modes (empty when there are none)."""
    if not n_other:
        return ""
    others = [m for m in ds.modes() if m != PAPER_MODE]
    return (f"; {n_other} of the runs are in other perception modes ({', '.join(f'`{m}`' for m in others)}): "
            f"in the row export and the status, not in the paper's tables and figures, which use the paper's "
            f"mode `{PAPER_MODE}` only")


def other_results_section(root, exclude=()) -> list[str]:
    """Links to the other result pages in docs/results/ (policies, perception, model error, ...):
    kept in their own files so that regenerating RESULTS.md never overwrites them."""
    root = Path(root)
    skip = {Path(p).resolve() for p in exclude if p}
    pages = sorted(p for p in (root / "docs" / "results").glob("*.md") if p.resolve() not in skip)
    if not pages:
        return []
    L = ["## Other result pages (docs/results/)\n"]
    for p in pages:
        title = next((ln.lstrip("# ").strip() for ln in p.read_text().splitlines() if ln.startswith("#")), p.stem)
        L.append(f"- [{title}]({p.relative_to(root).as_posix()})")
    L.append("")
    return L


def _log_record_seconds(ds) -> dict:
    """Physics time of each log used, from the cached log files when present."""
    out = {}
    for path in glob.glob("out/study-logs/*.npz") + glob.glob("out/logs/*.npz"):
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = _json.loads(str(f["meta"]))
        except Exception:  # noqa: BLE001 - a missing or odd cache file only loses the timing
            continue
        key = (meta.get("scenario"), float(meta.get("speed", meta.get("log_key", [0, 0, 0])[2] or 0)))
        if "record_seconds" in meta:
            out.setdefault(key, float(meta["record_seconds"]))
    return out


VERDICT_MARK = {"confirmed": "**confirmed**", "partly": "**partly**", "not confirmed": "**not confirmed**",
                None: "not measured"}


def _claim_cells(ds, ref) -> list[tuple[str, str, str, str | None]]:
    """(claim, measured, runs per cell, verdict) of every claim, graded against ``ref``."""
    out = []
    for est, lo, hi in OPEN_LOOP_CLAIMS:
        claim = f"open loop: {LABELS[est]} RMSE is {lo}-{hi}x LMKF's (fig. 5)"
        c = ratio_claim(ds, "open_loop", est, lo, hi, ref=ref)
        if c is None:
            out.append((claim, "no data", "0", None))
            continue
        sp = ", ".join(f"{v:g} m/s: {m:.2f}" for v, m in c["per_speed"].items())
        out.append((claim, f"median {c['median']:.2f}x (range {c['min']:.2f}-{c['max']:.2f} over {c['n_cells']} "
                    f"cells; per speed {sp}); LMKF significantly better in {c['n_sig']}/{c['n_cells']}",
                    c["runs"], c["verdict"]))
    c = closed_loop_claim(ds, ref)
    out.append(("closed loop: the advantage is smaller than in open loop, LMKF still better (fig. 4)", c["text"],
                c["runs"], c["verdict"]))
    for label, curves_fn in (("nearly flat in speed v = 1-3 m/s (figs. 4, 5)", speed_curves),
                             ("nearly flat in compass noise sigma_theta = 1-5 deg (figs. 4, 5)", sigma_curves),
                             ("robust to speed noise sigma_v = 0.1-0.4 m/s (fig. 7)", sigma_v_curves)):
        curves = curves_fn("closed_loop") + curves_fn("open_loop")
        c = flat_claim(ds, curves, ref=ref)
        claim = f"LMKF {label}"
        if c is None:
            out.append((claim, "no data", "0", None))
            continue
        base = ", ".join(f"{LABELS[b]} {c['base_min'][b]:.2f}-{c['base_max'][b]:.2f}" for b in PAPER_BASELINES)
        out.append((claim, f"LMKF max/min {c['lmkf_min']:.2f}-{c['lmkf_max']:.2f} over {c['n_curves']} curves; "
                    f"baselines {base}; LMKF flattest in {c['frac_flatter'] * 100:.0f} % of the curves",
                    _runs_of(ds, curves, ref), c["verdict"]))
    sc = spread_claim(ds, ref=ref)
    claim = "LMKF has the lowest spread (std over runs) of the RMSE of the four methods (fig. 6)"
    out.append((claim, "no data", "0", None) if sc is None else
               (claim, f"lowest in {sc['wins']}/{sc['total']} cells", sc["runs"], sc["verdict"]))
    return out


def claims_section(ds) -> list[str]:
    L = ["## The paper's claims\n",
         f"Every claim is graded against **the paper's LMKF**, `{PAPER_LMKF}` ({LABELS[PAPER_LMKF]}): G ignored in "
         "the motion model and in its noise, as the paper ran it (Section 3: \"sigma_G affects only on the EKF "
         "and UnFS and sigma_theta affects on LMKF\"). The last two columns apply the same rule with **our LMKF "
         f"with G**, `{OUR_LMKF}`, as the reference: our improvement, not a verdict on the paper. "
         "Paired ratios are mean(RMSE of the baseline) / mean(RMSE of LMKF) over the seeds both ran in a cell, "
         "with a 95 % bootstrap interval over seeds. Verdict rules: see the top of `experiments/analysis/claims.py` "
         f"(ratio claims: median over cells inside the claimed range and LMKF better in every cell; "
         f"\"nearly flat\": largest/smallest mean RMSE along the curve <= {FLAT}, and flatter than the baselines).\n",
         f"| claim (paper) | measured, paper's LMKF (`{PAPER_LMKF}`) | runs per cell | verdict | "
         f"measured, our LMKF with G (`{OUR_LMKF}`) | verdict with G |", "|---|---|---|---|---|---|"]
    ours = {c[0]: c for c in _claim_cells(ds, OUR_LMKF)}
    for claim, text, runs, verdict in _claim_cells(ds, PAPER_LMKF):
        o = ours.get(claim, (claim, "no data", "0", None))
        L.append(f"| {claim} | {text} | {runs} | {VERDICT_MARK[verdict]} | {o[1]} | {VERDICT_MARK[o[3]]} |")
    L.append("")
    return L


def _runs_of(ds, curves, ref=PAPER_LMKF) -> str:
    ns = []
    for _, conds in curves:
        for c in conds:
            n = len(ds.values("rmse_position_m", ref, **c))
            if n:
                ns.append(n)
    return runs_range(ns)


def open_questions_section(ds) -> list[str]:
    L = ["## Three questions the paper leaves open\n"]
    cells = grid_cells("closed_loop") + grid_cells("open_loop")
    L.append("**1. Does LMKF's advantage survive against `ekf_compass`, the EKF that fuses the same compass?** "
             "Paired ratio EKF+compass / LMKF of the position RMSE (above 1: LMKF better).\n")
    for ref in (PAPER_LMKF, OUR_LMKF):
        L.append(f"- against {'the paper' if ref == PAPER_LMKF else 'our'} LMKF (`{ref}`): "
                 + _ratio_summary(ds, "ekf_compass", cells, ref) + "\n")
    L.append("**2. What does ignoring G cost?** Paired ratio of the paper's LMKF (`lmkf_nosteer`, G ignored) to "
             "our LMKF with G (`lmkf`):\n")
    L.append(_ratio_summary(ds, PAPER_LMKF, cells, OUR_LMKF, better="LMKF with G") + "\n")
    L += consistency_section(ds)
    return L


def consistency_section(ds) -> list[str]:
    """Question 3: the step-by-step NEES test of every estimator on the figs. 4 and 5 cells."""
    L = ["**3. Which filters are consistent?** The standard test (Bar-Shalom, Li and Kirubarajan 2001, "
         "sec. 5.4): at each step the average NEES of the (x, y) estimate over the N runs of a cell against the "
         "two-sided 95 % band chi2(2N)/N; the number is the **percentage of the steps inside the band** (about "
         "95 % for a consistent filter; steps above the band mean overconfidence). The time average of that "
         "N-run average is in brackets, for reading only: a time average has a far smaller spread than one step's "
         "average, so the band says almost nothing about it. N (runs with a stored per-step NEES) is given per "
         "estimator.\n"]
    ests = [e for e in ds.estimators()]
    for scenario in PATHS:
        table, ns = stepwise_nees_table(ds, scenario, ests)
        if table is None:
            continue
        L.append(f"{scenario}, % of steps inside the band (time-averaged NEES):\n")
        L.append(table + "\n")
    if len(L) == 1:
        L.append("No per-step NEES stored yet (the fig. 4 / fig. 5 sweeps store it).\n")
    return L


def stepwise_nees_table(ds, scenario, ests):
    cols = {}
    rows = []
    n_by_est = defaultdict(set)
    for v, s, cond in grid_cells(scenario):
        cells = []
        for e in ests:
            t = stepwise_nees(ds.nees_curves(e, **cond))
            if t is None:
                cells.append("-")
                continue
            n_by_est[e].add(t.n_runs)
            cols[e] = True
            cells.append(f"{100 * t.fraction_inside:.0f} % ({t.time_average:.2f})")
        rows.append((v, s, cells))
    used = [e for e in ests if cols.get(e)]
    if not used:
        return None, {}
    idx = [ests.index(e) for e in used]
    head = ("| v (m/s) | sigma (deg) | " + " | ".join(f"{LABELS.get(e, e)} (N={runs_range(sorted(n_by_est[e]))})"
                                                      for e in used) + " |")
    lines = [head, "|" + "---|" * (len(used) + 2)]
    for v, s, cells in rows:
        picked = [cells[i] for i in idx]
        if any(c != "-" for c in picked):
            lines.append(f"| {v:g} | {s:g} | " + " | ".join(picked) + " |")
    return "\n".join(lines), n_by_est


def _ratio_summary(ds, est, cells, ref=None, better="LMKF") -> str:
    ref = ref or PAPER_LMKF
    rs = ratio_cells(ds, est, cells, ref=ref)
    if not rs:
        return f"no data for {est} yet."
    n_better = sum(r.lo > 1 for _, r in rs)
    worse = sum(r.hi < 1 for _, r in rs)
    vals = [r.ratio for _, r in rs]
    by_path = []
    for scenario in PATHS:
        sub = ratio_cells(ds, est, grid_cells(scenario), ref=ref)
        if sub:
            by_path.append(f"{scenario}: median {np.median([r.ratio for _, r in sub]):.2f} "
                           f"(range {min(r.ratio for _, r in sub):.2f}-{max(r.ratio for _, r in sub):.2f})")
    return (f"over {len(rs)} cells (figs. 4 + 5 grids, {runs_range([r.n for _, r in rs])} paired runs each): "
            f"median {np.median(vals):.2f}, {'; '.join(by_path)}; {better} significantly better in {n_better}, "
            f"significantly worse in {worse}, not distinguishable in {len(rs) - n_better - worse} cells.")


def _smoother_cells(ds):
    """(path, v, sigma, conditions, isam2's causal position RMSE by seed) of every smoother
    preset cell that holds isam2 rows."""
    for scenario in PATHS:
        for v in SMOOTHER_SPEEDS_MPS:
            for sig in SMOOTHER_SIGMAS_DEG:
                cond = conditions(scenario=scenario, speed_mps=v, sigma_v_mps=0.1, **sigma_conditions(sig))
                ref = ds.values("rmse_position_m", "isam2", **cond)
                if ref:
                    yield scenario, v, sig, cond, ref


def smoother_section(ds) -> list[str]:
    """How far each filter is from the smoothing reference ``isam2`` (docs/evaluation.md), on
    every cell holding isam2 rows: the position RMSE (ATE `none`) and the paired ratios
    mean(filter) / mean(isam2 causal) and / mean(isam2 batch optimum), landmark RMSE and NEES."""
    L = []
    for scenario, v, s, cond, ref in _smoother_cells(ds):
        batch = ds.values("batch_rmse_position_m", "isam2", **cond)
        L.append(f"{scenario.replace('_', ' ')}, v = {v:g} m/s, sigma_G = sigma_theta = {s:g} deg "
                 f"({len(ref)} paired runs):\n")
        L.append("| estimator | RMSE m (ATE none) | / isam2 causal | / isam2 batch | ATE se2 m | "
                 "landmark RMSE m | NEES |")
        L.append("|---|---|---|---|---|---|---|")
        rows = [("isam2 batch optimum", batch, None)] + [
            (LABELS.get(e, e), ds.values("rmse_position_m", e, **cond), e) for e in ds.estimators()]
        for label, vals, e in rows:
            if not vals:
                continue
            r1, r2 = paired_ratio(vals, ref), paired_ratio(vals, batch) if batch else None
            cols = [f"{stat(vals.values()).mean:.3f}", f"{r1.ratio:.2f}",
                    f"{r2.ratio:.2f}" if r2 else "-"]
            for metric in ("ate_se2_m", "rmse_landmarks_m", "nees_mean"):
                key = {"ate_se2_m": "batch_ate_se2_m", "rmse_landmarks_m": "batch_rmse_landmarks_m"}.get(metric)
                src = ds.values(key, "isam2", **cond) if e is None and key else (
                    ds.values(metric, e, **cond) if e else {})
                cols.append(f"{stat(src.values()).mean:.3f}" if src else "-")
            L.append(f"| {label} | " + " | ".join(cols) + " |")
        L.append("")
    return L


SMOOTHER_SUMMARY_FILTERS = ("lmkf", "lmkf_corr", "ekf_compass", "ekf")


def smoother_summary(ds) -> list[str]:
    """The smoother study in one table (docs/evaluation.md, section 4): per cell with isam2 rows,
    isam2's causal position RMSE (ATE `none`), its batch optimum over it, each filter of
    :data:`SMOOTHER_SUMMARY_FILTERS` as the paired ratio mean(filter) / mean(isam2 causal) with
    its 95 % bootstrap interval, the NEES averaged over steps and runs (2 when consistent) and the
    landmark RMSE of LMKF and isam2's causal estimate."""
    filters = [e for e in SMOOTHER_SUMMARY_FILTERS if e in ds.estimators()]
    head = ["path", "v m/s", "sigma deg", "runs", "isam2 causal RMSE m", "batch / causal",
            *(f"{LABELS.get(e, e)} / isam2" for e in filters),
            "NEES LMKF / EKF+c / isam2", "landmark RMSE LMKF / isam2 m"]
    L = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def mean(vals):
        return f"{stat(vals.values()).mean:.3f}" if vals else "-"

    def nees(e, cond):
        vals = ds.values("nees_mean", e, **cond)
        return f"{stat(vals.values()).mean:.2f}" if vals else "-"

    for scenario, v, sig, cond, ref in _smoother_cells(ds):
        batch = paired_ratio(ds.values("batch_rmse_position_m", "isam2", **cond), ref)
        cols = [scenario.replace("_", " "), f"{v:g}", f"{sig:g}", str(len(ref)), mean(ref),
                f"{batch.ratio:.2f}"]
        for e in filters:
            r = paired_ratio(ds.values("rmse_position_m", e, **cond), ref)
            cols.append(f"{r.ratio:.2f} [{r.lo:.2f}, {r.hi:.2f}]")
        cols.append(" / ".join(nees(e, cond) for e in ("lmkf", "ekf_compass", "isam2")))
        cols.append(" / ".join(mean(ds.values("rmse_landmarks_m", e, **cond)) for e in ("lmkf", "isam2")))
        L.append("| " + " | ".join(cols) + " |")
    return L


def figure_sections(ds, ests, fig_paths) -> list[str]:
    L = []

    def img(name, caption):
        if name in fig_paths:
            L.append(f"![{caption}]({fig_paths[name]})\n")

    L.append("## Fig. 3: RMSE over time\n")
    img("fig3_rmse_over_time", "fig3")
    for figno, scenario in ((4, "closed_loop"), (5, "open_loop")):
        L.append(f"## Fig. {figno}: {scenario.replace('_', ' ')} path, RMSE against sigma_G = sigma_theta\n")
        img(f"fig{figno}_{scenario}_rmse", f"fig{figno}")
        L.append("Robot position RMSE (m), mean +- std over runs (the ATE with alignment `none`: the map "
                 "frame fixed by the known initial pose, the headline with a compass):\n")
        L.append(cell_table(ds, grid_cells(scenario), ests) + "\n")
        for metric, what in (("ate_se2_m", "ATE (m) after alignment `se2` (the best rigid fit of the "
                                           "whole track: what the map frame's error hides)"),
                             ("rpe_10m_m", "RPE (m) over 10 m of true path, no alignment needed")):
            t = cell_table(ds, grid_cells(scenario), ests, metric=metric)
            if t.count("\n") > 1:      # rows stored before these metrics existed have none
                L.append(f"{what}, mean +- std over runs:\n")
                L.append(t + "\n")
        L.append("Landmark RMSE (m), mean +- std over runs:\n")
        L.append(cell_table(ds, grid_cells(scenario), ests, metric="rmse_landmarks_m") + "\n")
        L.append(f"Paired ratios of the robot RMSE to the paper's LMKF (`{PAPER_LMKF}`), with 95 % bootstrap "
                 "intervals over seeds:\n")
        L.append(ratio_table(ds, grid_cells(scenario), ests) + "\n")
    L.append("## Fig. 6: spread of the RMSE over the runs\n")
    img("fig6_rmse_spread", "fig6")
    for scenario in PATHS:
        L.append(f"{scenario}, standard deviation over runs of the robot RMSE (m):\n")
        L.append(cell_table(ds, grid_cells(scenario), ests, what="std") + "\n")
    L.append("## Fig. 7: speed noise\n")
    img("fig7_speed_noise", "fig7")
    for scenario in PATHS:
        for sv in SIGMA_V_MPS:
            cells = [(2.0, s, conditions(scenario=scenario, speed_mps=2.0, sigma_v_mps=sv, **sigma_conditions(s))) for s in SIGMAS_DEG]
            t = cell_table(ds, cells, ests)
            if t.count("\n") > 1:
                L.append(f"{scenario}, sigma_v = {sv:g} m/s, robot RMSE (m):\n")
                L.append(t + "\n")
    nav = [r for r in ds.rows if r["log_source"] == "nav"]
    if nav:
        L += nav_section(ds, ests, nav)
        img("nav_closed_loop", "navigation")
    L.append("## Beyond the paper: compass bias and hard iron\n")
    img("compass_bias", "compass bias")
    for scenario in PATHS:
        cells = [(2.0, 1.0, conditions(scenario=scenario, speed_mps=2.0, sigma_v_mps=0.1, compass_bias_deg=b, **sigma_conditions(1.0)))
                 for b in COMPASS_BIAS_DEG]
        t = cell_table(ds, cells, ests)
        if t.count("\n") > 1:
            L.append(f"{scenario}, constant compass bias 0/1/2/5 deg (rows in that order), robot RMSE (m):\n")
            L.append(t + "\n")
        cells = [(2.0, 1.0, conditions(scenario=scenario, speed_mps=2.0, sigma_v_mps=0.1, hard_iron_x=h[0],
                                  hard_iron_y=h[1], **sigma_conditions(1.0))) for h in HARD_IRON]
        t = cell_table(ds, cells, ests)
        if t.count("\n") > 1:
            L.append(f"{scenario}, hard-iron offset {', '.join(str(h) for h in HARD_IRON)} (rows in that order), "
                     "robot RMSE (m):\n")
            L.append(t + "\n")
    return L


def _shown_path(path: str) -> str:
    """A file path as a reader of the report would type it: relative to the working directory
    when it lies below it, else as stored."""
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def nav_section(ds, ests, nav_rows, log_source="nav", heading="## Beyond the paper: navigation on the estimate "
                "(`nav`)") -> list[str]:
    """The nav table of the rows of ``log_source`` (the paper's mode: ``nav``; another perception
    mode: ``nav/lidar-unknown-ids`` and so on, as ``lmkf-gym results nav`` prints them)."""
    route = sorted({r.get("route_length_m") for r in nav_rows if r.get("route_length_m")})
    paths = sorted({r["scenario"] for r in nav_rows})
    where = ("the closed-loop route" if paths in ([], ["closed_loop"])
             else " and ".join(f"the route of `{Path(p).stem}`" + (f" (`{_shown_path(p)}`)" if p.endswith(".json") else "")
                               for p in paths))
    L = [heading + "\n",
         f"The waypoint follower acts on each estimator's pose in `LMKF/CarSlamNav-v0` on the first "
         f"{', '.join(f'{x:.0f}' for x in route)} m of {where}; success = goal reached without a "
         "collision; cross-track error measured in true coordinates. Cells: success % / mean |cross-track| (m) / "
         "mean time to goal (s).\n",
         "| v (m/s) | sigma (deg) | " + " | ".join(LABELS.get(e, e) for e in ests) + " | runs |",
         "|" + "---|" * (len(ests) + 3)]
    for v in NAV_SPEEDS_MPS:
        for sig in NAV_SIGMAS_DEG:
            cond = dict(log_source=log_source, speed_mps=v, **sigma_conditions(sig))
            cols, ns = [], []
            for e in ests:
                succ = list(ds.values("success", e, **cond).values())
                if not succ:
                    cols.append("-")
                    continue
                ns.append(len(succ))
                ct = stat(ds.values("cross_track_m", e, **cond).values())
                tg = stat(v_ for v_ in ds.values("time_to_goal_s", e, **cond).values() if v_ is not None)
                cols.append(f"{100 * np.mean(succ):.0f} / {ct.mean:.2f} / {_fmt(tg.mean, 0)}")
            if ns:
                L.append(f"| {v:g} | {sig:g} | " + " | ".join(cols) + f" | {runs_range(ns)} |")
    L.append("")
    return L


def setup_section(ds) -> list[str]:
    logs = {}
    for r in ds.rows:
        if r["log_source"] != "nav":
            logs[(r["log_source"], r["scenario"], r["speed_mps"])] = (r["log_digest"], r["n_steps"])
    L = ["## Set-up\n",
         "- Physics: one noise-free recording per path and speed (`experiments/logs.py`), replayed with the noise "
         "of each seed (`envs.sensor_noise.with_noise`), so run i gives every estimator the same noisy data (paired). "
         "Recordings used (source, path, speed: control steps, content digest): "
         + "; ".join(f"{src} {sc} {v:g} m/s: {n} steps, {d}" for (src, sc, v), (d, n) in sorted(logs.items()))
         + ".",
         "- Noise: the paper's Table 1 (sigma_r 0.1 m, sigma_phi 1 deg, 25 m range, 180 deg field of view, "
         "observation every 2 s, control at 10 Hz) with sigma_G = sigma_theta and sigma_v as on each figure's axes. "
         "Every filter assumes the true noise (`FilterConfig.matching`), knows the start pose and uses the "
         "simulator's landmark ids (known association). UnFS runs 5 particles, as in the paper, its own random draws seeded with the run's seed.",
         "- Estimators: " + ", ".join(f"`{e}` ({LABELS.get(e, e)})" for e in ds.estimators())
         + "; `lmkf_nosteer` is the paper's LMKF (its Section 3 setting: G ignored in the motion model and in its "
           "noise, `lmkf.lmkf_filter.LMKFNoSteer`), `lmkf` our LMKF with G (eq. 1's direction theta + G).",
         ]
    counts = defaultdict(lambda: defaultdict(int))
    for r in ds.rows:
        counts[r["estimator"]][r["estimator_version"]] += 1
    parts = []
    for e in sorted(counts, key=order_key):
        try:
            cur = estimator_version(e)
        except Exception:  # noqa: BLE001
            cur = None
        vs = counts[e]
        n_cur = vs.get(cur, 0)
        parts.append(f"{e}: {sum(vs.values())} rows, {n_cur} from the current code"
                     + (f", {sum(vs.values()) - n_cur} from {len(vs) - (1 if n_cur else 0)} earlier version(s)"
                        if sum(vs.values()) > n_cur else ""))
    L.append("- Estimator code: each row stores a hash of the estimator's source files when it ran. " + "; ".join(parts)
             + ". " + stale_check(ds))
    L.append("")
    return L


def stale_check(ds, per_estimator: int = 2) -> str:
    """Rerun a few rows of earlier estimator code with the current code and compare (a sentence)."""
    diffs, n = [], 0
    picked = defaultdict(int)
    for r in ds.select():
        e = r["estimator"]
        if r["log_source"] == "nav" or picked[e] >= per_estimator:
            continue
        try:
            if r["estimator_version"] == estimator_version(e):
                continue
        except Exception:  # noqa: BLE001
            continue
        path = None
        for d in ("out/study-logs", "out/logs", "docs/results/study_logs", "docs/results/logs"):
            p = newest_cached(LogKey(r["log_source"], r["scenario"], r["speed_mps"], r["wheelbase_m"]), d)
            if p is not None:
                lg = SensorLog.load(p)
                if log_digest(lg) == r["log_digest"]:
                    path = p
                    break
        if path is None:
            continue
        cfg = _json.loads(_config_json(ds, r))["noise"]
        noise = NoiseConfig(**{k: (tuple(v) if k == "hard_iron" else v) for k, v in cfg.items()})
        m = replay_task(lg, Task(r["config_hash"], noise, e, int(r["seed"])))["metrics"]
        diffs.append((max(abs(m["rmse_position_m"] - r["rmse_position_m"]), abs(m["nees_mean"] - r["nees_mean"])),
                      e))
        picked[e] += 1
        n += 1
    if not n:
        return "No row of earlier code needed a check." if not any(
            r for r in ds.rows) else "Rows of earlier code could not be re-checked (their logs are not cached)."
    return (f"Check of rows of earlier code: {n} of them rerun with the current code when this report was written "
            f"({per_estimator} per estimator) agree to {max(diffs)[0]:.1e} (largest difference of RMSE in m or mean "
            "NEES; per estimator: " + ", ".join(f"{e} {d:.1e}" for e, d in sorted(
                {e: max(x for x, ee in diffs if ee == e) for _, e in diffs}.items(), key=lambda kv: order_key(kv[0])))
            + "); "
            "`lmkf-gym sweep ... --rerun-stale` reruns them all.")


def _config_json(ds, r) -> str:
    with open_store(ds.db, readonly=True, check=False) as st:   # checked by load()
        (c,) = st.configs("config_hash=?", (r["config_hash"],))
    return c["config_json"]


def cell_conditions(cell) -> dict:
    """Conditions selecting the rows of a preset cell (:class:`experiments.sweeps.presets.Cell`),
    its perception mode included."""
    n = cell.noise
    mode = perception_mode(dict(landmarks=cell.landmarks, known_association=cell.known_association,
                                clutter_per_epoch=n.clutter_per_epoch, p_miss=n.p_miss))
    cond = dict(scenario=cell.scenario, speed_mps=cell.speed_mps, sigma_v_mps=n.sigma_v_mps,
                sigma_theta_deg=round(math.degrees(n.sigma_theta_rad), 9),
                sigma_G_deg=round(math.degrees(n.sigma_G_rad), 9),
                compass_bias_deg=round(math.degrees(n.compass_bias_rad), 9), hard_iron_x=n.hard_iron[0],
                hard_iron_y=n.hard_iron[1], perception_mode=mode)
    if cell.kind == "nav":   # nav, nav/lidar-unknown-ids, ...: as the sweep names it
        cond["log_source"] = with_perception_mode(dict(log_source="nav"), cell.landmarks,
                                                  cell.known_association)["log_source"]
    return cond


def status_section(ds, sweeps, db) -> list[str]:
    ests = ds.in_mode(PAPER_MODE).estimators() or ds.estimators()
    L = ["## Status: what finished\n",
         "Runs per cell (min-max over the cells of the preset and the estimators listed in the set-up); "
         "the target is 50 paired runs a cell.\n",
         "| preset | cells | runs per cell | complete |", "|---|---|---|---|"]
    for name in PRESETS:
        if name == "all":
            continue
        cells = preset_cells(name)
        ns = []
        for c in cells:
            cond = cell_conditions(c)
            for e in ests:
                ns.append(len(ds.select(estimator=e, **cond)))
        lo, hi = (min(ns), max(ns)) if ns else (0, 0)
        done = "yes" if lo >= 50 else "no (partial)" if hi else "not run"
        L.append(f"| {name} | {len(cells)} | {lo}-{hi} | {done} |")
    cmds = sorted({s["argv"] for s in sweeps if s["argv"]})
    L.append("")
    L.append("Commands that made these rows (as recorded in the database):\n")
    L.append("```")
    L += [f"lmkf-gym {c}" for c in cmds] or ["(none recorded)"]
    L.append("```")
    L.append("To complete or extend a preset, rerun its command with `--runs 50` (finished rows are skipped), "
             "then `lmkf-gym results report`. The physics logs live in `out/study-logs/` (not committed; "
             "`--pin-logs` reuses them): on a fresh checkout the logs are recorded again, and if the simulator "
             "changed since, their digests differ and the runs start afresh under new configuration hashes.\n")
    return L
