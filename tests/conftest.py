"""Shared fixtures, and the layout of the suite for parallel runs (pytest-xdist).

The README's command runs the suite on two processes, ``pytest -n 2 --dist loadgroup
--no-loadscope-reorder``: each work unit (an ``xdist_group``) runs whole on one worker, and units
are handed out in collection order, which :func:`pytest_collection_modifyitems` sets (the longest
units first, so that none of them is left to run alone at the end). Without ``-n`` the same tests
run in one process, in the order of their files.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

# A shell starts a background job (`pytest ... &` without job control, nohup) with SIGINT ignored,
# and an ignored signal stays ignored across fork and exec: the CLI processes of the Ctrl-C tests
# would never see the SIGINT they are sent. Python's own handler, as a terminal's start gives it,
# is reset to the default at exec, so every child starts as it would from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The tests compute what they test: results of earlier runs (gnc_sym.resultcache) are neither
# read nor written unless a test turns the cache on for itself (tests/test_resultcache.py)
os.environ.setdefault("GNC_SYM_RESULT_CACHE", "off")


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    """A compiled-code cache folder private to this test session (cold at its start)."""
    return tmp_path_factory.mktemp("gnc_sym_cache")


@pytest.fixture
def private_cache(cache, monkeypatch):
    """Point gnc_sym's compiled-code cache at the session's private folder."""
    monkeypatch.setenv("GNC_SYM_CACHE", str(cache))
    return cache


@pytest.fixture
def result_cache_on(tmp_path, monkeypatch):
    """gnc_sym.resultcache on, in a fresh folder (returned), with fresh counters and no memo."""
    from gnc_sym import resultcache

    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", "on")
    resultcache.reset_stats()
    yield tmp_path / "cache"
    resultcache.reset_stats()


@pytest.fixture
def cli_here(tmp_path, monkeypatch, capsys):
    """``gnc-sym ARGS`` run by ``cli.main`` in this process, in ``tmp_path``: for refusals and
    small runs that are not about the process (a Python start-up and the imports saved per
    call). Tests about the process itself (the console script's exit status, a real scheduler,
    a progress bar on a terminal, Ctrl-C) still run ``gnc-sym`` in a process of its own.

    Returns an object with ``returncode``, ``stdout`` and ``stderr`` as ``subprocess.run``'s;
    ``env`` sets variables for the call. A warning a process would print (a second line on its
    stderr) fails the call here: warnings are recorded, and only the categories Python's default
    filters hide from a process's stderr are let through."""
    import types
    import warnings

    from gnc_sym import cli

    monkeypatch.chdir(tmp_path)

    def run(args, env=None):
        with monkeypatch.context() as mp, warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            for k, v in (env or {}).items():
                mp.setenv(k, v)
            try:
                rc = cli.main(list(args))
            except SystemExit as e:          # argparse refusals exit from inside parse_args
                rc = e.code
        cap = capsys.readouterr()
        # the categories Python's default filters hide from a process's stderr aside
        shown = [w for w in seen if not issubclass(w.category, (
            DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning))]
        assert not shown, [str(w.message) for w in shown]
        return types.SimpleNamespace(returncode=rc, stdout=cap.out, stderr=cap.err)
    return run


class SiteBuild:
    """The outcome of one build of the documentation site (see :func:`site_build`)."""

    def __init__(self, out: Path, proc: subprocess.CompletedProcess):
        self.html = out / "html"
        #: the notebooks as myst-nb executed them during the build (outputs included)
        self.executed = out / "jupyter_execute" / "notebooks"
        self.returncode = proc.returncode
        self.stderr = proc.stderr
        # Sphinx's own messages read "<where>: WARNING: ..." (a notebook kernel's log lines do not)
        self.warnings = [ln for ln in proc.stderr.splitlines()
                         if re.search(r": (WARNING|ERROR|CRITICAL|SEVERE):", ln)]

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and not self.warnings


@pytest.fixture(scope="session")
def site_build(tmp_path_factory):
    """Build the site once per session (fresh environment, -W --keep-going) into a temporary folder.

    The build executes every notebook of notebooks/ (myst-nb, an error in a cell fails it): the
    site tests of tests/test_docs.py read the pages, and tests/test_notebooks.py reads the executed
    notebooks, so each notebook runs once in the suite. Skipped when Sphinx or myst-nb is missing.
    """
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_nb")
    out = tmp_path_factory.mktemp("site")
    # MPLBACKEND=Agg as a headless CI has it: conf.py must keep it from the notebook kernels
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("GNC_SYM_DOCS_EXECUTE", None)        # myst-nb's "cache" mode, as in `make html`
    env.pop("GNC_SYM_DOCS_CACHE", None)          # its cache beside this build: empty, so every
                                                 # notebook executes here, never stale outputs
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going",
                           "-E", "-q", "-d", str(out / ".doctrees"), str(DOCS), str(out / "html")],
                          capture_output=True, text=True, env=env, timeout=1200,
                          # `python -m` puts the working folder first on sys.path: run outside the
                          # checkout, or its gnc_sym/ (without the mapped models/derivations)
                          # shadows the installed package
                          cwd=str(out))
    return SiteBuild(out, proc)


# ------------------------------------------------------------------ markers and the xdist layout
#: Test modules that are end-to-end as a whole (each test a CLI run in a subprocess, a notebook
#: executed or the docs built): marked ``slow``, so that ``pytest -m "not slow"`` is a quick loop.
SLOW_MODULES = {"test_cli.py", "test_notebooks.py", "test_docs.py", "test_model_cli.py"}

#: The work units that take longest, longest first (measured: docs/scaling.md, "The test suite").
#: Every other module follows in the order of its file. A unit is a whole module (its module and
#: session fixtures are built once), except "docs-site": every test that reads the one site build.
LONGEST_FIRST = ["docs-site", "test_sweep.py", "test_explain.py", "test_cli.py", "test_teaching.py",
                 "test_fmu.py", "test_exercises.py"]


def _group(item) -> str:
    # the fixture closure: the site's tests, and the notebooks' (executed_by_docs asks for
    # site_build at run time, so that a missing Sphinx falls back instead of skipping)
    if {"site_build", "executed_by_docs"} & set(item.fixturenames):
        return "docs-site"
    return item.path.name


def pytest_collection_modifyitems(config, items):
    keep = os.environ.get("GNC_SYM_MUT_TESTS")   # the mutation runs' fast mode (tests/mutation/covered.py)
    if keep:
        wanted = set(Path(keep).read_text().split("\n"))   # node ids, or a file for all its tests
        chosen = lambda it: it.nodeid in wanted or it.nodeid.split("::")[0] in wanted   # noqa: E731
        config.hook.pytest_deselected(items=[it for it in items if not chosen(it)])
        items[:] = [it for it in items if chosen(it)]
    for item in items:
        if item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    if os.environ.get("PYTEST_XDIST_WORKER"):   # the order the xdist scheduler hands units out
        rank = {g: i for i, g in enumerate(LONGEST_FIRST)}
        # a stable sort: within a unit, and among the units not listed, the files' order stays
        items.sort(key=lambda it: rank.get(_group(it), len(rank)))
