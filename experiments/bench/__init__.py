"""``lmkf-gym bench {sim,filters,env,victoria-park,perception,smoother-victoria-park,all} [--json]``: the benchmarks (not timed tests).

Each benchmark lives in ``experiments/bench/<name>.py`` with ``add_arguments(parser)`` and
``main(args)``; it is imported only when its parser is built or it runs. ``all`` runs every
available benchmark of :data:`BENCHMARKS` in turn (with ``--json``: one JSON line each, prefixed
by nothing, in the order sim, filters, env, victoria-park, perception, then a ``bench_all`` line)
and ends with its total time against :data:`BUDGET_S` (10 minutes on a free 2-core machine). The
opt-in ones (:data:`OPT_IN`: the iSAM2 smoother's whole Victoria Park run, minutes on its own)
run only when named. With ``--markdown`` instead, ``all`` runs each benchmark with ``--json`` in
a process of its own and prints one table of every benchmark's targets, measured values and
verdicts (each module's ``checks(result)``: :class:`experiments.bench.checks.Check` rows), the
total time against the budget last: the table of docs/benchmarks.md. A module ``a_b`` is the
subcommand ``a-b``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import json
import subprocess
import sys
import time
from pathlib import Path

from lmkf_gym.experiments.bench.checks import Check, markdown_table

BENCHMARKS = ("sim", "filters", "env", "victoria_park", "perception")
#: benchmarks run only when named, not by ``all``
OPT_IN = ("smoother_victoria_park",)
#: the total time ``bench all`` is meant to take (s)
BUDGET_S = 600.0


def _module(name):
    try:
        return importlib.import_module(f"lmkf_gym.experiments.bench.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"lmkf_gym.experiments.bench.{name}":
            return None
        raise


def _summary(name) -> str | None:
    """The first line of a benchmark module's docstring, read without importing the module
    (None if there is no such module)."""
    spec = importlib.util.find_spec(f"lmkf_gym.experiments.bench.{name}")
    if spec is None or spec.origin is None:
        return None
    doc = ast.get_docstring(ast.parse(Path(spec.origin).read_text(encoding="utf-8")))
    return (doc or name).strip().splitlines()[0]


class _LoadOnUse(argparse._SubParsersAction):
    """Benchmarks whose module is imported (and its arguments added) only when it is chosen:
    building the ``lmkf-gym`` parser (``--help``, any argument error) must not import MuJoCo,
    gtsam or scipy through a benchmark."""

    def __call__(self, parser, namespace, values, option_string=None):
        name = values[0].replace("-", "_")
        if name in BENCHMARKS + OPT_IN and name not in self.loaded:
            self.loaded.add(name)
            mod = _module(name)
            sub = self._name_parser_map[values[0]]
            if hasattr(mod, "add_arguments"):
                mod.add_arguments(sub)
            sub.set_defaults(func=mod.main)
        super().__call__(parser, namespace, values, option_string)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: sim, filters, env, victoria-park, perception, "
                                   "smoother-victoria-park, all", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", action=_LoadOnUse)
    sub.required = True
    sub.loaded = set()
    for name in BENCHMARKS + OPT_IN:
        doc = _summary(name)
        if doc is not None:
            sub.add_parser(name.replace("_", "-"), help=doc, description=doc)
    p = sub.add_parser("all", help=f"run every benchmark but the opt-in ones ({', '.join(OPT_IN)}) in turn, "
                                   f"timed against a budget of {BUDGET_S:.0f} s")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="one JSON line per benchmark")
    out.add_argument("--markdown", action="store_true",
                     help="one markdown table of every benchmark's targets (what docs/benchmarks.md shows)")
    p.set_defaults(func=_run_all)


def _run_all(args) -> int:
    if getattr(args, "markdown", False):
        return _run_all_markdown()
    status = 0
    seconds = {}
    for name in BENCHMARKS:
        mod = _module(name)
        if mod is None:
            continue
        p = argparse.ArgumentParser()
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p)
        sub_args = p.parse_args(["--json"] if args.json else [])
        if not args.json:
            print(f"== bench {name.replace('_', '-')}")
        t0 = time.perf_counter()
        status |= int(mod.main(sub_args) or 0)
        seconds[name] = round(time.perf_counter() - t0, 1)
    total = sum(seconds.values())
    summary = {"seconds": seconds, "total_s": round(total, 1), "budget_s": BUDGET_S, "budget_met": total <= BUDGET_S}
    if args.json:
        print(json.dumps({"bench_all": summary}))
    else:
        print(f"== bench all: {total:.0f} s in all ({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items())}); "
              f"budget {BUDGET_S:.0f} s {'met' if summary['budget_met'] else 'NOT met'}")
    return status


def _run_all_markdown() -> int:
    """Every benchmark with ``--json`` in a process of its own (its output, and that of any
    process it starts, read back into its ``checks``); one table, the total time against
    :data:`BUDGET_S` last. A benchmark that exits with an argument error (e.g. a missing data
    set) is listed as not run, with the error."""
    rows, missing, status, total = [], [], 0, 0.0
    for name in BENCHMARKS:
        mod = _module(name)
        if mod is None:
            continue
        label = name.replace("_", "-")
        print(f"bench {label} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "lmkf_gym.experiments.cli", "bench", label, "--json"],
                             capture_output=True, text=True)
        total += time.perf_counter() - t0
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
        if out.returncode != 0 or not lines or not hasattr(mod, "checks"):
            err = [ln for ln in out.stderr.splitlines() if ln.strip()]
            reason = err[-1].split("error: ", 1)[-1] if err and out.returncode else "no result with targets"
            missing.append((label, reason.split(". ")[0]))
            status |= out.returncode
            continue
        rows += mod.checks(json.loads(lines[-1]))
    rows.append(Check("all", "total time of the benchmarks above (wall)", total, BUDGET_S, op="<=", unit="s",
                      digits=0))
    print(markdown_table(rows, missing=missing))
    return status
