"""Every notebook in notebooks/ runs top to bottom (stored without outputs, executed here).

Each notebook is executed once in the suite: the docs build (``site_build`` in tests/conftest.py,
myst-nb, an error in any cell fails it) runs them all, and the test of a notebook reads the copy
that build executed. When the build cannot run (no Sphinx or myst-nb) or failed, a notebook's test
executes the notebook itself with nbclient, so a failing notebook is still named by its own test.
(The build's kernels draw with ipykernel's inline backend, so figures are outputs too; the
fallback runs them headless on Agg, as this test always did.)
"""
import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_stored_without_outputs(path):
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs", []) == [], f"{path.name} has stored outputs"
            assert cell.get("execution_count") is None


@pytest.fixture(scope="module")
def executed_by_docs(request):
    """The folder of the notebooks as the docs build executed them, or None when there is no
    build to read (Sphinx or myst-nb missing: ``site_build`` skips) or the build failed."""
    try:
        build = request.getfixturevalue("site_build")
    except pytest.skip.Exception:
        return None
    return build.executed if build.ok else None


def _execute(path, folder):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(folder)}})
    client.execute()
    return nb


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch, executed_by_docs):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    if executed_by_docs is not None:
        nb = nbformat.read(executed_by_docs / path.name, as_version=4)
        # the executed copy is this notebook: the same code cells, in the same order
        src = nbformat.read(path, as_version=4)
        assert [c.source for c in nb.cells if c.cell_type == "code"] == \
            [c.source for c in src.cells if c.cell_type == "code"]
    else:
        nb = _execute(path, tmp_path)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, f"{path.name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    n_code = sum(1 for c in nb.cells if c.cell_type == "code")
    assert n_code and all(c.get("execution_count") for c in nb.cells if c.cell_type == "code"
                          and c.source.strip()), f"{path.name}: not every code cell ran"
    n_out = sum(len(c.get("outputs", [])) for c in nb.cells if c.cell_type == "code")
    assert n_out > 0, "the notebook printed or plotted nothing"
