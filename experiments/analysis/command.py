"""``lmkf-gym results``: export the sweep results and write the report (RESULTS.md).

    lmkf-gym results export --db out/sweeps.db --format csv|markdown [--out FILE]
    lmkf-gym results report --db out/sweeps.db [--out RESULTS.md] [--figures docs/figures] [--csv F] [--force]
    lmkf-gym results nav    --db out/sweeps.db [--mode MODE]   (the nav table of every perception mode)
    lmkf-gym results smoother --db runs/smoother.db   (every filter against isam2, one table)
    lmkf-gym results check  --db out/sweeps.db [--salvage NEW.db]
    lmkf-gym results import --csv docs/results/sweep_rows.csv.gz --db out/sweeps.db
                           [--preset P] [--landmarks ...] [--scenario PATH]   (the sweep's options)
    lmkf-gym results model-error [--runs 20]   (the car against eq. (1); experiments.analysis.model_error_study)

Every action opens the database read-only (``check --salvage`` writes only NEW.db, ``import``
only the database it builds).

The statistics are those of :mod:`experiments.analysis.dataset`; the report is
:mod:`experiments.analysis.report`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lmkf_gym.experiments.analysis import model_error_study
from lmkf_gym.experiments.cli.args import (add_perception_arguments, output_dir, output_file, perception_options,
                                           scenario_arg)
from lmkf_gym.experiments.sweeps.presets import PRESETS
from lmkf_gym.experiments.sweeps.store import StoreError, check_store, open_store, salvage_store


def add_parser(sub) -> None:
    p = sub.add_parser("results", help="export sweep results and write RESULTS.md", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    rs = p.add_subparsers(dest="action", metavar="ACTION")
    rs.required = True
    e = rs.add_parser("export", help="rows as CSV or a markdown summary table")
    e.add_argument("--db", default="out/sweeps.db")
    e.add_argument("--format", choices=("csv", "markdown"), default="csv")
    e.add_argument("--out", type=output_file, default="-", help="output file (default: stdout)")
    e.set_defaults(func=_export)
    model_error_study.add_parser(rs)
    i = rs.add_parser("import", help="rebuild a database from a committed row export (CSV)")
    i.add_argument("--csv", default="docs/results/sweep_rows.csv.gz")
    i.add_argument("--db", default="out/sweeps.db")
    i.add_argument("--log-dir", default="docs/results/study_logs",
                   help="physics logs of the configurations: every log of a path in it is tried, a path with "
                        "none is recorded into it (default: the committed logs of the study of figs. 3-7)")
    i.add_argument("--preset", default="all",
                   help=f"the sweep's preset whose configurations the rows are matched to (default all: every "
                        f"stored-name preset but perception); one of {', '.join(PRESETS)}")
    add_perception_arguments(i, per_cell=True)   # the sweep's overrides, to rebuild its configurations
    i.add_argument("--scenario", type=scenario_arg, default=None,
                   help="the sweep's --scenario (a stored name or a scenario .json path)")
    i.set_defaults(func=_import)
    r = rs.add_parser("report", help="write RESULTS.md and its figures from the database")
    r.add_argument("--db", default="out/sweeps.db")
    r.add_argument("--out", type=output_file, default="RESULTS.md")
    r.add_argument("--figures", type=output_dir, default="docs/figures", help="directory of the PNG figures")
    r.add_argument("--csv", default="docs/results/sweep_rows.csv.gz",
                   help="CSV export of the rows used (gzipped if the name ends in .gz) and sweep_summary.md "
                        "beside it; an existing file listing runs that --db does not hold (e.g. the committed "
                        "study export, from a small private database) is not overwritten: the report stops "
                        "before writing anything unless --force")
    r.add_argument("--force", action="store_true",
                   help="overwrite --csv even if it lists runs that --db does not hold")
    r.add_argument("--notes", default="docs/results/notes.md",
                   help="hand-written summary included after the header, if the file exists")
    r.set_defaults(func=_report)
    n = rs.add_parser("nav", help="the nav table (success / cross-track / time to goal) of every perception mode")
    n.add_argument("--db", default="out/sweeps.db")
    n.add_argument("--mode", default=None,
                   help="one perception mode (oracle, lidar-unknown-ids, ...; default: every mode with nav rows)")
    n.set_defaults(func=_nav)
    sm = rs.add_parser("smoother", help="the smoother study in one table: each filter against isam2 "
                                         "(docs/evaluation.md, section 4)")
    sm.add_argument("--db", default="out/sweeps.db")
    sm.set_defaults(func=_smoother)
    c = rs.add_parser("check", help="check a database's integrity and list what is readable")
    c.add_argument("--db", default="out/sweeps.db")
    c.add_argument("--salvage", default=None, metavar="NEW.db",
                   help="copy every readable row into this new database")
    c.set_defaults(func=_check)


# This module builds the `results` parser, which `lmkf-gym --help` and every argument error
# build too: the dataset (scipy, the estimator registry) is imported by the actions that use it.

def _open(db, *, real: bool = False):
    """The rows of ``db``; ``real``: refuse a database of the test suite's synthetic rows (their
    metrics are invented), for the commands whose output presents results (report, export)."""
    from lmkf_gym.experiments.analysis.dataset import load  # deferred: parser module (see above)
    if not Path(db).exists():
        raise ValueError(f"results database {db} does not exist (run lmkf-gym sweep first)")
    try:
        if real:
            with open_store(db, readonly=True) as st:
                if st.content() == "synthetic":
                    raise ValueError(f"results database {db} holds the test suite's synthetic rows (invented "
                                     "metrics, not results): no report or export is written from it")
        return load(db)
    except StoreError as exc:
        raise ValueError(str(exc)) from None


def _smoother(args) -> int:
    # deferred: loads matplotlib, scipy, kept out of the command's parser
    from lmkf_gym.experiments.analysis import report
    ds = _open(args.db)
    if "isam2" not in ds.estimators():
        raise ValueError(f"results database {args.db} holds no isam2 rows (run lmkf-gym sweep --preset smoother "
                         f"--estimators isam2,lmkf,lmkf_corr,ekf_compass,ekf)")
    sys.stdout.write("\n".join(report.smoother_summary(ds)) + "\n")
    return 0


def _nav(args) -> int:
    """RESULTS.md's nav table for each perception mode of the database's nav episodes (the report
    itself shows only the paper's mode; e.g. ``sweep --preset nav --landmarks lidar``)."""
    # deferred: loads matplotlib, scipy, kept out of the command's parser
    from lmkf_gym.experiments.analysis import report
    from lmkf_gym.experiments.analysis.dataset import Dataset, base_source, order_key  # deferred: parser module
    ds = _open(args.db)
    nav = [r for r in ds.rows if base_source(r) == "nav"]
    modes = Dataset(nav, 0, ds.db).modes()   # the paper's first
    if not modes:
        raise ValueError(f"results database {args.db} holds no nav episodes (run lmkf-gym sweep --preset nav)")
    if args.mode is not None:
        if args.mode not in modes:
            raise ValueError(f"--mode must be one of the modes of {args.db}'s nav episodes: {', '.join(modes)}; "
                             f"got {args.mode!r}")
        modes = [args.mode]
    for mode in modes:
        rows = [r for r in nav if r["perception_mode"] == mode]
        sources = sorted({r["log_source"] for r in rows})
        ests = sorted({r["estimator"] for r in rows}, key=order_key)
        paths = sorted({r["scenario"] for r in rows}, key=lambda p: (p.endswith(".json"), p))  # stored routes first
        for src in sources:
            for path in paths:  # one table a route: a table pools no two routes
                sel = [r for r in rows if r["log_source"] == src and r["scenario"] == path]
                if not sel:
                    continue
                on = "" if len(paths) == 1 else f", {Path(path).stem}"
                sys.stdout.write("\n".join(report.nav_section(
                    Dataset(sel, 0, ds.db), ests, sel, log_source=src,
                    heading=f"## Navigation on the estimate, perception mode `{mode}`{on} ({len(sel)} episodes)"))
                    + "\n")
    return 0


def _export(args) -> int:
    from lmkf_gym.experiments.analysis.dataset import export_rows  # deferred: parser module
    text = export_rows(_open(args.db, real=True), args.format)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    return 0


def _import(args) -> int:
    # deferred: loads scipy, kept out of the command's parser
    from lmkf_gym.experiments.analysis.dataset import import_rows
    if not Path(args.csv).exists():
        raise ValueError(f"row export {args.csv} does not exist")
    if args.preset not in PRESETS:
        raise ValueError(f"unknown preset {args.preset!r}; valid choices: {', '.join(PRESETS)}")
    try:
        counts = import_rows(args.csv, args.db, args.log_dir, presets=(args.preset,),
                             perception=perception_options(args), scenario=args.scenario)
    except StoreError as exc:
        raise ValueError(str(exc)) from None
    print(f"{args.db}: {counts['imported']} rows imported, {counts['already_present']} already present, "
          f"{counts['unmatched']} of other configurations left out")
    if counts["other_logs"]:
        n = sum(counts["other_logs"].values())
        print(f"  {n} of them were made on physics logs that {args.log_dir} does not hold (another simulator "
              f"code or MuJoCo release records another log; put the study's own logs in --log-dir to import them):")
        for (src, scenario, speed, digest), k in sorted(counts["other_logs"].items()):
            print(f"    {k:>6} rows  {src} {scenario} v={speed} m/s, log digest {digest}")
    return 0


def _report(args) -> int:
    # deferred: loads matplotlib, scipy, kept out of the command's parser
    from lmkf_gym.experiments.analysis import report
    ds = _open(args.db, real=True)
    report.write_report(ds, db=args.db, out=args.out, figures_dir=args.figures, csv_path=args.csv, notes=args.notes,
                        force=args.force)
    print(f"wrote {args.out}, figures in {args.figures}, rows in {args.csv}")
    return 0



def _check(args) -> int:
    """Print the integrity check and the readable rows; exit status 1 if the file is damaged."""
    try:
        rep = check_store(args.db)
    except StoreError as exc:
        raise ValueError(str(exc)) from None
    problems = rep["problems"]
    print(f"{args.db}: " + ("PRAGMA quick_check ok" if not problems else
                            f"DAMAGED, PRAGMA quick_check reports {len(problems)} problem(s):"))
    for p in problems:
        print(f"  {p}")
    for table, (n, bad) in rep["tables"].items():
        lost = f", {len(bad)} unreadable (rowids {_ranges(bad)})" if bad else ""
        print(f"  {table}: {n} readable row(s){lost}")
    for (est, status), n in sorted(rep["runs"].items()):
        print(f"    runs {est} {status}: {n}")
    n_bad = 0
    for table, c in rep["checksums"].items():
        n_bad += len(c["bad"])
        line = f"  {table} checksums: {c['verified']} verified"
        if c["unverified"]:
            line += f", {c['unverified']} unverified (written before row checksums)"
        if c["bad"]:
            line += f", {len(c['bad'])} FAIL (changed after they were written)"
        print(line)
        for key in c["bad"][:20]:
            print(f"    checksum fails: {table} {key}")
        if len(c["bad"]) > 20:
            print(f"    ... and {len(c['bad']) - 20} more")
    if n_bad and not problems:
        print(f"{args.db}: DAMAGED, {n_bad} row(s) fail their checksum; --salvage NEW.db copies the rest")
    if args.salvage:
        try:
            copied = salvage_store(args.db, args.salvage)
        except StoreError as exc:
            raise ValueError(str(exc)) from None
        print(f"salvaged into {args.salvage}: " + ", ".join(f"{t} {n}" for t, n in copied.items())
              + "; rerun the sweep with --db " + args.salvage + " to redo the lost rows")
    return 1 if problems or n_bad else 0


def _ranges(ids) -> str:
    out, start, prev = [], None, None
    for i in ids:
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            out.append(f"{start}-{prev}" if prev != start else str(start))
            start = prev = i
    if start is not None:
        out.append(f"{start}-{prev}" if prev != start else str(start))
    return ", ".join(out[:10]) + (" ..." if len(out) > 10 else "")
