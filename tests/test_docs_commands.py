"""Every ``lmkf-gym`` command the docs show is one the parser accepts, so a renamed flag or
command fails here; and every class they name under agents, envs, lmkf, models or experiments
exists (``agents.PPOPolicy``, ``experiments.navigation.video.TimeLapseVideo``).

A command in a fenced block of README.md or docs/**/*.md (or in the Makefile) is either
concrete (``lmkf-gym compare --runs 10 --speed 3``: parsed whole, values included, by the real
parser) or a synopsis (``[--speed V]``, ``A|B``, placeholders in capitals: its sub-command and
every flag must exist, exactly as written). Parsing runs nothing.
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import re
import shlex

import pytest

from lmkf_gym.experiments.cli import build_parser

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
_COMMAND = re.compile(r"(?:^|[\s/])(?:lmkf-gym|-m lmkf_gym\.experiments\.cli)\s+(.*)")
_SYNOPSIS = re.compile(r"[\[\]|]|\.\.|(?<![\w/.-])[A-Z][A-Z_]*(?![\w/.-])")


def _blocks(path: pathlib.Path):
    text = path.read_text(encoding="utf-8")
    if path.suffix != ".md":
        return [text]
    return re.findall(r"^```[^\n]*\n(.*?)^```", text, re.S | re.M)


def doc_commands():
    """(where, command text) of every lmkf-gym command line in the docs and the Makefile."""
    found = []
    for path in [*DOCS, ROOT / "Makefile"]:
        for block in _blocks(path):
            lines = re.sub(r"\\\n\s*", " ", block).split("\n")
            i = 0
            while i < len(lines):
                m = _COMMAND.search(lines[i])
                i += 1
                if not m or m.group(1).split()[0].endswith(":"):   # output ("lmkf-gym demo: ..."), not a command
                    continue
                text = m.group(1)
                while i < len(lines) and re.match(r"\s{4,}[\[-]", lines[i]) and not _COMMAND.search(lines[i]):
                    text += " " + lines[i].strip()   # a synopsis continued on indented lines
                    i += 1
                text = re.split(r"\s+#\s|\s+>\s", text)[0].strip()
                found.append((f"{path.relative_to(ROOT)}: lmkf-gym {text}", text))
    return found


COMMANDS = doc_commands()


def _subparsers(parser):
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


@pytest.fixture(scope="module")
def parser():
    top = build_parser()
    todo = [top]
    while todo:   # a flag as the docs write it, not a prefix argparse would accept
        p = todo.pop()
        p.allow_abbrev = False
        sub = _subparsers(p)
        todo += list(sub.choices.values()) if sub is not None else []
    return top


def _command_parser(parser, words):
    """The sub-parser that ``words`` (the leading non-flag words) name, and the words left."""
    while words:
        sub = _subparsers(parser)
        if sub is None or words[0] not in sub.choices:
            break
        name = words.pop(0)
        if hasattr(sub, "loaded"):   # bench: a benchmark's arguments are added when it is chosen
            sub(parser, argparse.Namespace(), [name])
        parser = sub.choices[name]
    return parser


def test_the_docs_show_the_commands():
    assert len(COMMANDS) >= 40
    assert {text.split()[0] for _, text in COMMANDS} >= {"demo", "compare", "sweep", "results", "train",
                                                        "evaluate", "victoria-park", "bench", "imitate"}


@pytest.mark.parametrize("where, text", COMMANDS, ids=[w for w, _ in COMMANDS])
def test_a_documented_command_parses(where, text, parser):
    if _SYNOPSIS.search(text):
        tokens = text.replace("[", " ").replace("]", " ").split()
        words = [t for t in tokens[:3] if not t.startswith("-")]
        top = words[0].split("|")[0]
        sub = _subparsers(parser)
        assert top in sub.choices, f"{where}: no command {top!r}"
        p = _command_parser(parser, [top] + words[1:])
        options = {o for a in p._actions for o in a.option_strings}
        flags = {t for t in tokens if re.fullmatch(r"--[a-z][a-z0-9-]*", t)}
        assert flags <= options, f"{where}: unknown {sorted(flags - options)}"
    else:
        try:
            parser.parse_args(shlex.split(text))
        except SystemExit as exc:
            pytest.fail(f"{where}: the parser refuses it (exit {exc.code})")


_NAME = re.compile(r"(?<![\w./])(agents|envs|lmkf|models|experiments)((?:\.[a-z_]\w*)*)\.([A-Z]\w*)")


def test_every_documented_class_name_exists():
    missing = []
    for path in DOCS:
        for m in _NAME.finditer(path.read_text(encoding="utf-8")):
            pkg, middle, name = m.groups()
            module = importlib.import_module(f"lmkf_gym.{pkg}{middle}")
            if not hasattr(module, name):
                missing.append(f"{path.relative_to(ROOT)}: {m.group(0)}")
    assert not missing
