"""Progress bars on stderr for long runs (tqdm), hidden where nobody watches.

A bar appears only

- when stderr is a terminal (``tqdm(disable=None)``: logs, pipes and CI stay clean),
- when the run lasts longer than :data:`DELAY_S` (``tqdm(delay=...)``: short runs print nothing;
  ``GNC_SYM_PROGRESS_DELAY`` overrides it, e.g. 0 to see the bar at once),
- and when nobody asked for quiet (:func:`set_quiet`, the CLI's ``--quiet``, or the environment
  variable ``GNC_SYM_QUIET=1``).

Usage:

.. code-block:: python

    with progress.bar(total=n_runs, desc="montecarlo", unit="run") as bar:
        for chunk in chunks:
            ...
            bar.update(len(chunk))     # tqdm shows runs done of N, runs/s and the ETA

Without tqdm installed the bar is a no-op object with the same ``update``/``set_postfix_str``.
"""
from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["DELAY_S", "set_quiet", "set_stream", "is_quiet", "bar", "steps"]

#: Seconds a run must last before its bar is drawn (the brief: runs expected to last > ~2 s).
DELAY_S = 2.0

_QUIET = False
#: Where bars are drawn: ``None`` is ``sys.stderr``; the CLI sets the terminal's own stderr here,
#: since it holds back ``sys.stderr`` while a command runs (one-line refusals).
_STREAM = None


def set_stream(stream) -> None:
    """Draw bars on ``stream`` (a text file whose ``isatty`` decides whether they show)."""
    global _STREAM
    _STREAM = stream


def set_quiet(quiet: bool = True) -> None:
    """Hide (``True``) or allow (``False``) every progress bar of this process."""
    global _QUIET
    _QUIET = bool(quiet)


def is_quiet() -> bool:
    """Whether bars are hidden by :func:`set_quiet` or ``GNC_SYM_QUIET`` (not 0/empty)."""
    env = os.environ.get("GNC_SYM_QUIET", "").strip().lower()
    return _QUIET or env not in ("", "0", "false", "no")


class _NoBar:
    """Stand-in with tqdm's methods used here, when a bar is hidden or tqdm is missing."""

    n = 0

    def update(self, n=1):
        self.n += n

    def set_postfix_str(self, s="", refresh=True):
        pass

    def set_description_str(self, desc=None, refresh=True):
        pass

    def close(self):
        pass


def _is_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal: the test of ``tqdm(disable=None)`` (a stream without
    ``isatty``, or one that is closed, counts as not a terminal)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


@contextlib.contextmanager
def bar(total=None, desc="", unit="it", enabled=None):
    """A tqdm bar on stderr (runs done of ``total``, rate, ETA), shown after :data:`DELAY_S`.

    Parameters
    ----------
    total : int, optional
        Number of units (e.g. runs); ``None`` shows a counter and the elapsed time.
    desc : str
        Label in front of the bar.
    unit : str
        Name of one unit (``"run"``, ``"problem"``).
    enabled : bool, optional
        Force the bar off (``False``); ``None``/``True`` let the rules above decide (a bar never
        goes to a stderr that is not a terminal).

    Yields
    ------
    An object with ``update(n)``, ``set_postfix_str(s)`` and ``set_description_str(s)``.
    """
    stream = _STREAM or sys.stderr
    if enabled is False or is_quiet() or not _is_terminal(stream):
        # tqdm(disable=None) would hide this bar too: without importing tqdm (about 0.07 s of
        # CPU: importlib.metadata, email, logging, multiprocessing) at every CLI start
        yield _NoBar()
        return
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a core dependency
        yield _NoBar()
        return
    try:
        delay = float(os.environ.get("GNC_SYM_PROGRESS_DELAY", DELAY_S))
    except ValueError:
        delay = DELAY_S
    b = tqdm(total=total, desc=desc, unit=unit, file=stream, disable=None,
             delay=delay,
             leave=False, dynamic_ncols=True)
    try:
        yield b
    finally:
        b.close()


def steps(items, desc="", unit="it", enabled=None):
    """Iterate over ``items`` with a :func:`bar` advanced by one per item (labelled by item)."""
    items = list(items)
    with bar(total=len(items), desc=desc, unit=unit, enabled=enabled) as b:
        for item in items:
            b.set_postfix_str(str(item))
            yield item
            b.update(1)
