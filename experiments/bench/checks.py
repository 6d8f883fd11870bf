"""The benchmarks' targets as rows of one table: what is compared, the target, the measured value, pass.

Each benchmark module turns its own result (the dict it prints with ``--json``) into
:class:`Check` rows with a ``checks(result)`` function; ``lmkf-gym bench all --markdown``
(:func:`markdown_table`) prints the rows of every benchmark it ran as one markdown table,
headed by the machine it ran on. Nothing here knows a benchmark's keys.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import math
import os
import platform
from dataclasses import dataclass

#: the comparison of a target: measured OP target passes
_OPS = {">=": lambda m, t: m >= t, "<=": lambda m, t: m <= t}


@dataclass(frozen=True)
class Check:
    """One row: ``what`` is compared, ``measured`` against ``op target`` (None: reported only)."""

    benchmark: str
    what: str
    measured: float
    target: float | None = None
    op: str = ">="
    unit: str = ""
    digits: int = 2

    def __post_init__(self):
        if self.op not in _OPS:
            raise ValueError(f"Check.op must be one of {', '.join(_OPS)}, got {self.op!r}")

    @property
    def passed(self) -> bool | None:
        """True or False against the target; None without a target or without a finite measurement."""
        if self.target is None or not math.isfinite(self.measured):
            return None
        return bool(_OPS[self.op](self.measured, self.target))

    def _fmt(self, v: float) -> str:
        if not math.isfinite(v):
            return "-"
        text = f"{v:,.{self.digits}f}"
        return f"{text} {self.unit}".rstrip() if self.unit not in ("x", "%") else f"{text}{self.unit}"

    def row(self) -> str:
        target = "reported" if self.target is None else f"{self.op} {self._fmt(self.target)}"
        verdict = {True: "pass", False: "**fails**", None: "-"}[self.passed]
        return f"| `{self.benchmark}` | {self.what} | {target} | {self._fmt(self.measured)} | {verdict} |"


def machine_line() -> str:
    """When and where: UTC time, CPU count and load average, Python and MuJoCo versions."""
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"{now}; {os.cpu_count()} CPUs, load average {load} at the end; Python "
            f"{platform.python_version()}, MuJoCo {importlib.metadata.version('mujoco')}, {platform.machine()}")


def markdown_table(checks, *, missing=()) -> str:
    """The rows of ``checks`` as one markdown table, with the machine line above it; ``missing``:
    (benchmark, reason) of those that produced no result."""
    lines = [f"Measured {machine_line()}.", "",
             "| benchmark | what is compared | target | measured | |", "|---|---|---|---|---|"]
    lines += [c.row() for c in checks]
    lines += [f"| `{name}` | not run: {reason} | | | - |" for name, reason in missing]
    return "\n".join(lines)
