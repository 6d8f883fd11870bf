"""``lmkf-gym`` as a newcomer reads it: --help and argument errors without the heavy imports,
plain help text with the defaults, an argument error as one line and a hint."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from lmkf_gym.experiments.cli import build_parser, main

#: what building the parser must not import: it runs for --help and for every argument error
HEAVY = ("mujoco", "scipy", "matplotlib", "torch", "gtsam", "stable_baselines3", "dask", "gymnasium",
         "filterpy", "pandas")


@pytest.mark.parametrize("argv", [["--help"], ["compare", "--help"], ["sweep", "--runs", "0"],
                                  ["bench", "--help"], ["results", "export", "--format", "xls"]])
def test_help_and_argument_errors_import_no_heavy_package(argv):
    code = ("import sys\nfrom lmkf_gym.experiments.cli import main\n"
            f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.stderr.splitlines()[-1] == "", out.stderr


def _parsers(parser, prog="lmkf-gym"):
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{prog} {name}")


def test_every_help_text_is_plain_and_shows_defaults():
    parsers = dict(_parsers(build_parser()))
    assert len(parsers) > 20
    for prog, parser in parsers.items():
        text = parser.format_help()
        for markup in ("`", "**", ":mod:", ":func:", ":class:", ":data:", ":meth:"):
            assert markup not in text, (prog, markup)
    compare = parsers["lmkf-gym compare"].format_help()
    assert "(default: 5)" in compare and "(default: closed_loop)" in compare
    assert "(default: None)" not in compare and "(default: False)" not in compare
    evaluate = " ".join(parsers["lmkf-gym evaluate"].format_help().split())
    assert "--episodes EPISODES (default: 100)" in evaluate   # an option without help text


@pytest.mark.parametrize("argv, message", [
    (["compare", "--runs", "0"], "lmkf-gym compare: error: argument --runs: must be >= 1, got '0'"),
    (["compare", "--estimators", "lmkf,nope"],
     "lmkf-gym compare: error: argument --estimators: unknown estimator(s) 'nope'; valid choices: lmkf, "),
    (["nope"], "lmkf-gym: error: argument COMMAND: invalid choice: 'nope'"),
])
def test_an_argument_error_is_one_line_and_a_hint(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith(message)
    assert lines[1] == f"(see '{message.split(':')[0]} --help')"
