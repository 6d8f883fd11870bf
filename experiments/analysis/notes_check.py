"""The numbers of the hand-written summary, checked against the data it cites.

RESULTS.md's summary is written by hand (``docs/results/notes.md``) and may quote only numbers of
the data each paragraph (or bullet) cites: the report's sections it names in a marker
``<!-- data: claims; three questions -->`` (each name a part of a section heading, any case) and
the pages it links (a markdown link, or a backticked ``docs/....md`` path). :func:`unsupported`
lists every number of the notes that is in none of its paragraph's sources, so a summary that
outlives its data (e.g. a rebuild from 0 replays still saying "7.04x") is caught: the report
prints the list under the summary, and a test checks the committed notes against the committed
RESULTS.md. A paragraph with neither a marker nor a link is checked against the whole report.
Numbers printed by a one-off command and recorded nowhere are listed in a marker
``<!-- unchecked: 3.95 3.15 -->`` beside the command: :func:`unchecked` returns them.

What counts as a number: a numeral of the prose with a decimal point or two digits or more
(``7.04`` in "7.04x", ``95`` in "95 %", ``10,800``; single digits are the grid's parameters:
speeds, sigmas, counts); not inside inline code (commands, identifiers, arguments), a comment,
a date (YYYY-MM-DD) or a link target. A number with d decimals is supported when a source holds
a number that rounds to it at d decimals (|x - v| <= 10^-d / 2), so "2.2x" is supported by a
table's 2.23. This is a necessary condition, not a proof: a wrong number that happens to appear
in a cited section passes.
"""

from __future__ import annotations

import re
from pathlib import Path

_CODE = re.compile(r"`[^`]*`")
_LINK_TARGET = re.compile(r"\]\(([^)]*)\)")
_DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
_NUMBER = re.compile(r"(?<![\w.])\d+(?:,\d{3})*(?:\.\d+)?(?=x|[^\w.]|\.(?!\d)|$)")
_CITED = re.compile(r"`(docs/[^`\s]+\.md)`")
_MARK = re.compile(r"<!--\s*(data|unchecked)\b[^:]*:(.*?)-->", re.S)
_COMMENT = re.compile(r"<!--.*?-->", re.S)


def _paragraphs(text: str) -> list[str]:
    """Bullets and paragraphs: a new one at each line starting with '- ' or after a blank line."""
    out, cur = [], []
    for line in text.splitlines():
        if (line.startswith("- ") or not line.strip() or line.startswith("#")) and cur:
            out.append("\n".join(cur))
            cur = []
        if line.strip():
            cur.append(line)
    if cur:
        out.append("\n".join(cur))
    return out


def prose_numbers(text: str) -> list[str]:
    """The numerals of ``text``'s prose (see the module docstring), as written."""
    text = _LINK_TARGET.sub("]", _CODE.sub(" ", _COMMENT.sub(" ", text)))
    return [t for t in (m.group(0) for m in _NUMBER.finditer(_DATE.sub(" ", text))) if "." in t or len(t) > 1]


def _values(text: str) -> list[float]:
    return [float(m.group(0).replace(",", "")) for m in re.finditer(r"\d+(?:,\d{3})*(?:\.\d+)?", text)]


def _supported(token: str, values: list[float]) -> bool:
    v = float(token.replace(",", ""))
    d = len(token.split(".")[1]) if "." in token else 0
    tol = 0.5 * 10.0 ** -d + 1e-9
    return any(abs(x - v) <= tol for x in values)


def cited_pages(paragraph: str) -> list[str]:
    """The .md pages a paragraph cites: its markdown link targets and backticked docs/ paths."""
    targets = [t.split("#")[0] for t in _LINK_TARGET.findall(paragraph)]
    return [t for t in targets + _CITED.findall(paragraph) if t.endswith(".md")]


def _marks(paragraph: str, kind: str) -> list[str]:
    return [w.strip() for k, body in _MARK.findall(paragraph) if k == kind
            for w in re.split(r"[;\s]+" if kind == "unchecked" else r";", body) if w.strip()]


def sections(report: str) -> dict[str, str]:
    """The report's sections by heading (the text before the first heading under '')."""
    out, head, cur = {}, "", []
    for line in report.splitlines():
        if line.startswith("## "):
            out[head] = "\n".join(cur)
            head, cur = line[3:].strip(), []
        cur.append(line)
    out[head] = "\n".join(cur)
    return out


def unchecked(notes: str) -> list[str]:
    """The numbers the notes mark as printed by a command and recorded nowhere."""
    return [n for para in _paragraphs(notes) for n in _marks(para, "unchecked")]


def unsupported(notes: str, report: str, roots=(".",)) -> list[tuple[str, str]]:
    """(number, the start of its paragraph) for each number of ``notes`` found in none of its
    paragraph's sources (see the module docstring): the named sections of ``report`` (the
    generated part of RESULTS.md) and the pages it cites, looked up under each of ``roots`` (a
    page found under none supports nothing); a marker naming no section of ``report`` supports
    nothing either."""
    secs = sections(report)
    missing = []
    for para in _paragraphs(notes):
        names, pages = _marks(para, "data"), cited_pages(para)
        if names or pages:
            values = [v for name in names for head, text in secs.items() if name.lower() in head.lower()
                      for v in _values(text)]
        else:
            values = _values(report)
        for page in pages:
            for root in roots:
                p = Path(root) / page
                if p.is_file():
                    values += _values(p.read_text())
                    break
        skip = set(_marks(para, "unchecked"))
        head = " ".join(_COMMENT.sub(" ", para).split())[:60]
        missing += [(tok, head) for tok in prose_numbers(para) if tok not in skip and not _supported(tok, values)]
    return missing


def warning(missing: list[tuple[str, str]]) -> str:
    """The line the report writes under a summary with numbers not in its data."""
    shown = "; ".join(f"{n} ({head[:30]}...)" for n, head in missing[:40])
    more = f"; and {len(missing) - 40} more" if len(missing) > 40 else ""
    return (f"**Check of the summary: {len(missing)} of its numbers are in no table below and no page it "
            f"cites** (`experiments.analysis.notes_check`): {shown}{more}. Those sentences are not "
            "backed by this database.\n")
