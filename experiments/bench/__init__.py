"""``lmkf-gym bench {sim,filters,env,victoria-park,perception,all} [--json]``: the benchmarks (not timed tests).

Each benchmark lives in ``experiments/bench/<name>.py`` with ``add_arguments(parser)`` and
``main(args)``; it is imported only when its parser is built or it runs. ``all`` runs every
available benchmark in turn (with ``--json``: one JSON line each, prefixed by nothing, in the
order sim, filters, env, victoria-park, perception). A module ``a_b`` is the subcommand ``a-b``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
from pathlib import Path

BENCHMARKS = ("sim", "filters", "env", "victoria_park", "perception")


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
        if name in BENCHMARKS and name not in self.loaded:
            self.loaded.add(name)
            mod = _module(name)
            sub = self._name_parser_map[values[0]]
            if hasattr(mod, "add_arguments"):
                mod.add_arguments(sub)
            sub.set_defaults(func=mod.main)
        super().__call__(parser, namespace, values, option_string)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: sim, filters, env, victoria-park, perception, all",
                                   description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", action=_LoadOnUse)
    sub.required = True
    sub.loaded = set()
    for name in BENCHMARKS:
        doc = _summary(name)
        if doc is not None:
            sub.add_parser(name.replace("_", "-"), help=doc, description=doc)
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
