"""gnc_sym.progress: when a bar is drawn, where, and what it shows (cheap, in-process).

The bars are drawn on a fake terminal: a text buffer whose ``isatty`` is true (tqdm's
``disable=None`` rule) and, for the width, a pseudo-terminal's size. The expected lines are
tqdm's documented format (``desc:  33%|###3      | 1/3 [..., postfix]``), written out here.
"""
import fcntl
import importlib.util
import io
import os
import re
import struct
import sys
import termios

import pytest

from gnc_sym import progress


class Terminal(io.StringIO):
    """A stderr that says it is a terminal; ``fd`` (a pty) answers the window-size query."""

    def __init__(self, fd=None):
        super().__init__()
        self.fd = fd

    def isatty(self):
        return True

    def fileno(self):
        if self.fd is None:
            raise io.UnsupportedOperation("fileno")
        return self.fd


@pytest.fixture
def term(monkeypatch):
    """Bars allowed, drawn at once on a fake terminal; the module's state restored after."""
    monkeypatch.setattr(progress, "_QUIET", False)
    monkeypatch.setattr(progress, "_STREAM", None)
    monkeypatch.delenv("GNC_SYM_QUIET", raising=False)
    monkeypatch.setenv("GNC_SYM_PROGRESS_DELAY", "0")
    t = Terminal()
    progress.set_stream(t)
    return t


def counters(text):
    """The 'done/total' counters of every drawn line, in order."""
    return re.findall(r"\| (\d+/\d+) \[", text)


def test_a_fresh_import_is_not_quiet_and_waits_two_seconds(monkeypatch):
    monkeypatch.delenv("GNC_SYM_QUIET", raising=False)
    spec = importlib.util.spec_from_file_location("progress_fresh", progress.__file__)
    fresh = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fresh)
    assert fresh.is_quiet() is False
    assert fresh.DELAY_S == 2.0          # the documented delay: runs under ~2 s print nothing


def test_set_quiet_defaults_to_quiet_and_can_be_undone(monkeypatch):
    monkeypatch.setattr(progress, "_QUIET", False)
    monkeypatch.delenv("GNC_SYM_QUIET", raising=False)
    progress.set_quiet()
    assert progress.is_quiet() is True
    progress.set_quiet(False)
    assert progress.is_quiet() is False


@pytest.mark.parametrize("value,quiet", [("", False), ("0", False), ("false", False),
                                         (" No ", False), ("1", True), ("yes", True)])
def test_quiet_environment_variable(value, quiet, monkeypatch):
    monkeypatch.setattr(progress, "_QUIET", False)
    monkeypatch.setenv("GNC_SYM_QUIET", value)
    assert progress.is_quiet() is quiet


def test_the_no_bar_counts_like_tqdm():
    b = progress._NoBar()
    assert b.n == 0
    b.update()
    assert b.n == 1
    b.update(3)
    assert b.n == 4
    b.set_postfix_str("x")
    b.set_description_str("y")
    b.close()


def test_steps_draws_each_item_as_it_is_worked_on(term):
    seen = []
    for item in progress.steps(["a", "b", "c"], desc="solve", unit="problem"):
        seen.append(item)
    assert seen == ["a", "b", "c"]
    text = term.getvalue()
    lines = [s for s in text.split("\r") if s.strip()]
    assert lines[0].startswith("solve:   0%|")
    # the postfix names the item being worked on; the count is of the items finished
    assert counters(text) == ["0/3", "0/3", "1/3", "2/3"]
    assert [re.search(r"problem/s(?:, (\w))?\]", s).group(1) for s in lines] == \
        [None, "a", "b", "c"]
    assert text.endswith("\r") and text.rstrip("\r").endswith(" ")   # the line is cleared at the end


def test_a_bar_is_drawn_on_the_stream_set_and_cleared_after(term):
    with progress.bar(total=4, desc="mc", unit="run") as b:
        b.update(2)
        b.refresh()
    text = term.getvalue()
    assert "mc:  50%|" in text and "2/4 [" in text and "run/s" in text
    last = text.rstrip("\r").rsplit("\r", 1)[-1]
    assert last.strip() == ""            # leave=False: no finished bar left in the log


def test_no_bar_when_disabled_quiet_or_not_a_terminal(term, monkeypatch, capsys):
    with progress.bar(total=3, desc="off", enabled=False) as b:
        b.update(1)
    assert isinstance(b, progress._NoBar) and b.n == 1
    with progress.bar(total=3, desc="on", enabled=True) as b:
        b.update(1)
    assert not isinstance(b, progress._NoBar)
    assert "off" not in term.getvalue() and "on:" in term.getvalue()
    progress.set_quiet(True)
    with progress.bar(total=3, desc="quiet") as b:
        assert isinstance(b, progress._NoBar)
    progress.set_quiet(False)
    plain = io.StringIO()                # not a terminal: nothing drawn
    progress.set_stream(plain)
    with progress.bar(total=3, desc="pipe") as b:
        b.update(3)
    assert plain.getvalue() == ""


def test_without_a_stream_the_bar_goes_to_stderr(term, monkeypatch):
    progress.set_stream(None)
    err = Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    with progress.bar(total=2, desc="default") as b:
        b.update(1)
    assert "default:   0%|" in err.getvalue() and term.getvalue() == ""


def test_delay_from_the_environment_and_a_bad_value_falls_back(term, monkeypatch):
    monkeypatch.setenv("GNC_SYM_PROGRESS_DELAY", "3600")
    with progress.bar(total=2, desc="slow") as b:
        b.update(1)
        b.update(1)
    assert term.getvalue() == ""          # an hour's delay: nothing yet
    monkeypatch.setenv("GNC_SYM_PROGRESS_DELAY", "soon")
    with progress.bar(total=2, desc="bad") as b:
        assert b.delay == 2.0             # not a number: the documented 2 s
    assert term.getvalue() == ""


def test_without_tqdm_the_bar_is_a_no_op(term, monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)    # import tqdm raises ImportError
    with progress.bar(total=3, desc="none") as b:
        b.update(2)
    assert isinstance(b, progress._NoBar) and b.n == 2 and term.getvalue() == ""


def test_the_bar_follows_the_terminal_width(term):
    master, slave = os.openpty()
    try:
        def size(cols):
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, cols, 0, 0))

        size(60)
        t = Terminal(slave)
        progress.set_stream(t)
        with progress.bar(total=10, desc="w") as b:
            b.refresh()
            size(100)                     # the terminal is resized during the run
            b.update(5)
            b.refresh()
        lines = [s for s in t.getvalue().split("\r") if "|" in s]
        # tqdm fills the width less one column
        assert len(lines[0]) == 59 and len(lines[-1]) == 99
    finally:
        os.close(master)
        os.close(slave)
