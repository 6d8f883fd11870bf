"""Progress bars that suit where they are written.

On a terminal, tqdm's bar, redrawn in place. Anywhere else (a log file, a pipe, CI) tqdm would
still redraw with carriage returns, so a log fills with thousands of updates on one "line":
there, :func:`progress_bar` writes one plain line per update, at most every
:data:`LOG_INTERVAL_S` seconds (``TQDM_MININTERVAL`` overrides it).
"""

from __future__ import annotations

import os
import sys

from tqdm import tqdm

#: seconds between two progress lines when the output is not a terminal
LOG_INTERVAL_S = 10.0


class _Lines:
    """A stream that turns tqdm's carriage-return redraws into one line per update."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        text = text.replace("\r", "").rstrip()
        if text:
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()


class _LogBar(tqdm):
    """On a log, a new postfix or description waits for the next update's line (on a terminal
    tqdm redraws at once; on a log that would write a second line per update)."""

    def set_postfix_str(self, s="", refresh=True):
        super().set_postfix_str(s, refresh=False)

    def set_postfix(self, ordered_dict=None, refresh=True, **kwargs):
        super().set_postfix(ordered_dict, refresh=False, **kwargs)

    def set_description(self, desc=None, refresh=True):
        super().set_description(desc, refresh=False)


def progress_bar(iterable=None, *, file=None, disable: bool = False, **kwargs) -> tqdm:
    """``tqdm(iterable, **kwargs)`` on ``file`` (default stderr): a bar on a terminal, else a
    line per update every :data:`LOG_INTERVAL_S` s."""
    stream = sys.stderr if file is None else file
    if disable or (getattr(stream, "isatty", None) and stream.isatty()):
        return tqdm(iterable, file=stream, disable=disable, **kwargs)
    kwargs.pop("dynamic_ncols", None)
    if "TQDM_MININTERVAL" not in os.environ:
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
    return _LogBar(iterable, file=_Lines(stream), **kwargs)
