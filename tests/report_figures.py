"""A check shared by the problems' tests: every report figure says what it shows.

:func:`check_report_figures` runs a report module's ``report(result, fig_dir)`` with its
``savefig_atomic`` recorded, then checks the matplotlib Figure objects it saved and the Markdown:

- alt text: each figure is referenced as ``![alt](figures/<file>)`` with an alt text of at least
  six words, different from every other figure's;
- legends: every line, band (``fill_between``, ``axvspan``), marker set, patch and histogram of
  every axes has a label that a legend of the figure shows; an axes holding one data artist only
  may instead be named by its y label. Diagrams (blocks and arrows labelled by their own text)
  are exempt from the legend rule, not from the alt text.
"""
from __future__ import annotations

import re

import pytest

_ALT = re.compile(r"!\[([^\]]*)\]\(figures/([^)\s]+)\)")


def unexplained_artists(fig):
    """``[(axes index, artist, label)]`` of the data artists no legend of ``fig`` explains."""
    legends = [ax.get_legend() for ax in fig.axes] + list(fig.legends)
    shown = {t.get_text() for lg in legends if lg is not None for t in lg.get_texts()}
    out = []
    for i, ax in enumerate(fig.axes):
        if getattr(ax, "_colorbar", None) is not None:      # a colorbar has its own label
            continue
        in_container = {id(a) for c in ax.containers for a in c}
        artists = [ln for ln in ax.lines if len(ln.get_xdata())]
        artists += list(ax.collections)
        artists += [p for p in ax.patches if id(p) not in in_container]
        artists += list(ax.containers)
        if len(artists) == 1 and ax.get_ylabel():
            continue
        for a in artists:
            label = a.get_label()
            if any(a is c for c in ax.containers) and label.startswith("_") and len(a):
                label = a[0].get_label()          # hist(label=...) labels the first bar
            if not label or label.startswith("_") or label not in shown:
                out.append((i, type(a).__name__, label))
    return out


def run_report(module, result, fig_dir, monkeypatch):
    """Run ``module.report(result, fig_dir)`` with its ``savefig_atomic`` recorded: returns
    ``(markdown, [(Figure, file name), ...])``. A problem's tests run it once (a module fixture)
    and check the same report several ways."""
    saved = []
    original = module.savefig_atomic

    def record(fig, path, *args, **kwargs):
        saved.append((fig, str(path).replace("\\", "/").rsplit("/", 1)[-1]))
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(module, "savefig_atomic", record)
    md = module.report(result, fig_dir)
    assert saved, f"{module.__name__}.report saved no figure"
    return md, saved


def report_once(module, result, folder, refuse=(), message="report() ran it again"):
    """:func:`run_report` for a module fixture (its own MonkeyPatch, undone after), with each
    ``(owner, name)`` of ``refuse`` replaced by a function that fails with ``message``: the
    report must draw from the Result's data, not compute again. Returns (markdown, saved)."""
    def refused(*_a, **_k):
        raise AssertionError(message)

    mp = pytest.MonkeyPatch()
    try:
        for owner, name in refuse:
            mp.setattr(owner, name, refused)
        return run_report(module, result, folder, mp)
    finally:
        mp.undo()


def check_report_figures(module, result, fig_dir, monkeypatch, diagrams=(), ran=None):
    """Run ``module.report(result, fig_dir)`` (or take ``ran``, :func:`run_report`'s answer);
    assert the rules above for every figure saved."""
    md, saved = ran if ran is not None else run_report(module, result, fig_dir, monkeypatch)
    alts = dict((name, alt) for alt, name in _ALT.findall(md))
    for fig, name in saved:
        alt = alts.get(name)
        assert alt is not None, f"{name} is not in the report"
        assert len(alt.split()) >= 6, f"{name}: alt text {alt!r} does not say what it shows"
        if name not in diagrams:
            bad = unexplained_artists(fig)
            assert not bad, f"{name}: artists without a legend entry {bad}"
    texts = [a for a in alts.values()]
    assert len(set(texts)) == len(texts), f"figures share an alt text: {texts}"
    return md, saved
