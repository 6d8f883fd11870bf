"""``lmkf-gym bench {sim,filters,env,victoria-park,perception,all} [--json]``: the benchmarks (not timed tests).

Each benchmark lives in ``experiments/bench/<name>.py`` with ``add_arguments(parser)`` and
``main(args)``; it is imported only when its parser is built or it runs. ``all`` runs every
available benchmark in turn (with ``--json``: one JSON line each, prefixed by nothing, in the
order sim, filters, env, victoria-park, perception). A module ``a_b`` is the subcommand ``a-b``.
"""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = ("sim", "filters", "env", "victoria_park", "perception")


def _module(name):
    try:
        return importlib.import_module(f"lmkf_gym.experiments.bench.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"lmkf_gym.experiments.bench.{name}":
            return None
        raise


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: sim, filters, env, victoria-park, perception, all",
                                   description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    sub.required = True
    for name in BENCHMARKS:
        mod = _module(name)
        if mod is None:
            continue
        doc = (mod.__doc__ or name).strip().splitlines()[0]
        p = sub.add_parser(name.replace("_", "-"), help=doc, description=doc)
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p)
        p.set_defaults(func=lambda args, _m=mod: _m.main(args))
    p = sub.add_parser("all", help="run every benchmark in turn")
    p.add_argument("--json", action="store_true", help="one JSON line per benchmark")
    p.set_defaults(func=_run_all)


def _run_all(args) -> int:
    status = 0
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
        status |= int(mod.main(sub_args) or 0)
    return status
