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


def progress_bar(iterable=None, *, file=None, disable: bool = False, **kwargs) -> tqdm:
    """``tqdm(iterable, **kwargs)`` on ``file`` (default stderr): a bar on a terminal, else a
    line per update every :data:`LOG_INTERVAL_S` s."""
    stream = sys.stderr if file is None else file
    if not disable and not (getattr(stream, "isatty", None) and stream.isatty()):
        stream = _Lines(stream)
        kwargs.pop("dynamic_ncols", None)
        if "TQDM_MININTERVAL" not in os.environ:
            kwargs.setdefault("mininterval", LOG_INTERVAL_S)
    return tqdm(iterable, file=stream, disable=disable, **kwargs)
