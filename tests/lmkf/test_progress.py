"""Progress bars on a terminal vs a log file (lmkf.progress)."""

import io

from lmkf_gym.lmkf.progress import progress_bar


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_file_gets_one_plain_line_per_update():
    out = io.StringIO()
    for _ in progress_bar(range(5), file=out, desc="replay", mininterval=0, miniters=1):
        pass
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) >= 5 and lines[-1].startswith("replay: 100%") and "5/5" in lines[-1]


def test_a_log_file_is_written_at_most_every_interval_by_default():
    out = io.StringIO()
    for _ in progress_bar(range(10_000), file=out, desc="replay"):
        pass
    assert len(out.getvalue().splitlines()) <= 3   # start, (maybe one 10 s update), end


def test_a_terminal_gets_the_redrawn_bar():
    out = _Terminal()
    for _ in progress_bar(range(3), file=out, mininterval=0, miniters=1):
        pass
    assert "\r" in out.getvalue()


def test_disabled_writes_nothing():
    out = io.StringIO()
    for _ in progress_bar(range(3), file=out, disable=True):
        pass
    assert out.getvalue() == ""


def test_a_postfix_on_a_log_file_waits_for_the_next_line():
    out = io.StringIO()
    bar = progress_bar(range(3), file=out, desc="compare", mininterval=0, miniters=1)
    for i in bar:
        bar.set_postfix_str(f"run {i}")
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) <= 5 and "run 2" in lines[-1]   # start, three updates, close
