"""The ``lmkf-gym`` command line: one subcommand per command module of the sub-packages.

Each command module defines ``add_parser(subparsers)`` (which registers its parser and sets
``func``) and is listed in :data:`SUBCOMMANDS`. Errors in arguments are argparse errors
(exit status 2, no traceback); a ``ValueError`` raised by the work is printed the same way, and
so is an ``OSError`` (a full disk: ``lmkf-gym CMD: error: PATH: No space left on device``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lmkf_gym.experiments.cli.parser import Parser

# the command modules, in the order of ``lmkf-gym --help``; each adds its own parser
SUBCOMMANDS = (
    "lmkf_gym.experiments.navigation.demo",
    "lmkf_gym.experiments.navigation.compare",
    "lmkf_gym.experiments.navigation.train",
    "lmkf_gym.experiments.navigation.evaluate",
    "lmkf_gym.experiments.navigation.select",
    "lmkf_gym.experiments.navigation.imitate",
    "lmkf_gym.experiments.navigation.convert",
    "lmkf_gym.experiments.navigation.study",
    "lmkf_gym.experiments.sweeps.command",
    "lmkf_gym.experiments.analysis.command",
    "lmkf_gym.experiments.realdata.command",
    "lmkf_gym.experiments.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="lmkf-gym", description="SLAM estimators driving a MuJoCo car: closed-loop navigation, "
                    "the paper's Monte-Carlo study, the Victoria Park data, navigation policies, benchmarks.",
                    epilog="'lmkf-gym COMMAND --help' lists a command's options and their defaults.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # not written yet
            raise
        if not hasattr(module, "add_parser"):
            continue
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog} {args.command}: error: {exc}\n")
    except OSError as exc:  # a full disk, or a place made unwritable after the arguments were checked
        where = f"{exc.filename}: " if exc.filename else ""
        parser.exit(2, f"{parser.prog} {args.command}: error: {where}{exc.strerror or exc}\n")
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
