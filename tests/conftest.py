"""Shared fixtures."""
import pytest


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    """A compiled-code cache folder private to this test session (cold at its start)."""
    return tmp_path_factory.mktemp("gnc_sym_cache")


@pytest.fixture
def private_cache(cache, monkeypatch):
    """Point gnc_sym's compiled-code cache at the session's private folder."""
    monkeypatch.setenv("GNC_SYM_CACHE", str(cache))
    return cache
