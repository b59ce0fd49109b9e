"""Shared fixtures."""
import os

import pytest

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


#: Test modules that are end-to-end as a whole (each test a CLI run in a subprocess, a notebook
#: executed or the docs built): marked ``slow``, so that ``pytest -m "not slow"`` is a quick loop.
SLOW_MODULES = {"test_cli.py", "test_notebooks.py", "test_docs.py", "test_model_cli.py"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
