"""``lmkf-gym bench {sim,filters,env,victoria-park,perception,smoother-victoria-park,all} [--json]``: the benchmarks (not timed tests).

Each benchmark lives in ``experiments/bench/<name>.py`` with ``add_arguments(parser)`` and
``main(args)``; it is imported only when its parser is built or it runs. ``all`` runs every
available benchmark of :data:`BENCHMARKS` in turn (with ``--json``: one JSON line each, prefixed
by nothing, in the order sim, filters, env, victoria-park, perception, then a ``bench_all`` line)
and ends with its total time against :data:`BUDGET_S` (10 minutes on a free 2-core machine). The
opt-in ones (:data:`OPT_IN`: the iSAM2 smoother's whole Victoria Park run, minutes on its own)
run only when named. A module ``a_b`` is the subcommand ``a-b``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import json
import time
from pathlib import Path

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
    p.add_argument("--json", action="store_true", help="one JSON line per benchmark")
    p.set_defaults(func=_run_all)


def _run_all(args) -> int:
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
