"""The ``lmkf-gym`` argument parser class: help without reStructuredText markup and with the
defaults shown; an argument error as one line and a hint instead of the usage block.

Every sub-command's parser is a :class:`Parser` (the dispatcher's sub-parsers inherit the class),
so the commands get this by calling ``subparsers.add_parser(...)`` as usual.
"""

from __future__ import annotations

import argparse
import re

# :role:`~a.b.c` -> c, :role:`text <target>` -> text, :role:`a.b` -> a.b, ``x`` -> x, `x` -> x,
# **x** -> x
_ROLE_TILDE = re.compile(r":[a-z]+:`~(?:[\w.]+\.)?([\w]+)`")
_ROLE_TITLED = re.compile(r":[a-z]+:`([^`<]+?)\s*<[^`>]+>`")
_ROLE = re.compile(r":[a-z]+:`([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")
_INTERPRETED = re.compile(r"`([^`]+)`")
_STRONG = re.compile(r"\*\*([^*]+)\*\*")


def plain(text: str) -> str:
    """``text`` without the reStructuredText markup the docstrings use (roles, literals, bold)."""
    for pattern in (_ROLE_TILDE, _ROLE_TITLED, _ROLE, _LITERAL, _INTERPRETED, _STRONG):
        text = pattern.sub(r"\1", text)
    return text


def _shows_default(action) -> bool:
    """Whether ``(default: X)`` tells the reader something: not for None, a flag's False/True,
    SUPPRESS, or a positional argument."""
    default = action.default
    return not (default is None or default is argparse.SUPPRESS or isinstance(default, bool)
                or not (action.option_strings or action.nargs in ("?", "*")))


class _Defaults:
    """Appends ``(default: X)`` to an option's help unless the help already says its default
    or the default says nothing (:func:`_shows_default`)."""

    def _get_help_string(self, action):
        help_text = plain(action.help or "").strip()
        if "default" in help_text or not _shows_default(action):
            return help_text
        default = action.default
        shown = ",".join(map(str, default)) if isinstance(default, (list, tuple)) else default
        return f"{help_text} (default: {shown})".lstrip()

    def _format_text(self, text):
        return super()._format_text(plain(text))


class HelpFormatter(_Defaults, argparse.HelpFormatter):
    """Wrapped descriptions, plain text, defaults shown."""


class RawDescriptionHelpFormatter(_Defaults, argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written (usage listings), plain text, defaults shown."""


class Parser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` with :class:`HelpFormatter` by default (argparse's raw
    description formatter is mapped to :class:`RawDescriptionHelpFormatter`) whose errors are
    one line, ``PROG: error: MESSAGE``, and a hint naming ``PROG --help``; exit status 2."""

    def __init__(self, *args, formatter_class=HelpFormatter, **kwargs):
        if formatter_class is argparse.RawDescriptionHelpFormatter:
            formatter_class = RawDescriptionHelpFormatter
        elif formatter_class is argparse.HelpFormatter:
            formatter_class = HelpFormatter
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def format_help(self):
        for action in self._actions:   # an option without help still shows its default
            if action.help is None and _shows_default(action):
                action.help = "(default: %(default)s)"
        return super().format_help()

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n(see '{self.prog} --help')\n")

