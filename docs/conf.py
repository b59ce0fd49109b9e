"""Sphinx configuration of the gnc_sym site (``make -C docs html``; see docs/index.md, "Why Sphinx").

Everything the site needs comes from PyPI (the ``docs`` extra) and from the checkout itself:
- the API reference is generated at build time by ``_ext/gnc_apidoc.py`` from the installed
  packages ``gnc_sym``, ``gnc_sym.models`` and ``gnc_sym.derivations`` (every module found there,
  so modules added later appear without an edit here), rendered by autodoc + numpydoc;
- the CLI reference by ``_ext/gnc_cli.py`` from :func:`gnc_sym.cli.build_parser` (so the
  subcommands plugged in through ``derivations/cli_*.py`` appear too);
- the notebooks (``notebooks/`` through the ``docs/notebooks`` link) are executed by myst-nb during
  the build (an error in a cell fails the build) through its execution cache: a notebook runs again
  only when its code cells or the installed package's sources change (see ``_cache_by_sources``);
- math is typeset by MathJax 3 shipped inside the PyPI package ``sphinx-mathjax-offline`` and
  copied into ``_static/mathjax``: no page loads anything from the network.
"""
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
# The notebook kernels inherit this process's environment. With MPLBACKEND=Agg (as a headless
# shell or CI sets it) a kernel draws into no output at all and every figure is lost from the
# site; without it ipykernel selects its inline backend, so each figure is a PNG output of its cell.
# (This process itself plots nothing; headless, matplotlib falls back to Agg by itself.)
os.environ.pop("MPLBACKEND", None)

import gnc_sym  # noqa: E402  (the installed package: `pip install ".[docs]"`)

project = "gnc_sym"
author = "the gnc_sym authors"
copyright = "2026, the gnc_sym authors"
release = version = gnc_sym.__version__

extensions = [
    "myst_nb",                    # Markdown pages (MyST) and executed notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",                   # the docstrings are numpydoc
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",     # MathJax 3.2.2 from PyPI, served from _static/mathjax
    "gnc_apidoc",                 # docs/_ext: API pages for every module
    "gnc_cli",                    # docs/_ext: the CLI reference from the argparse parser
    "gnc_notes",                  # docs/_ext: a page listing every page no toctree lists
    "gnc_docstrings",             # docs/_ext: |x|, equation blocks, references -> valid reST
    "gnc_numpydoc_template",      # docs/_ext: numpydoc's template compiled once (after numpydoc)
]

source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb", ".rst": "restructuredtext"}
root_doc = "index"
# notebooks/exercises/ are otter-grader sources: their solutions and hidden tests are the
# teacher's (docs/teaching.md says how to make the student notebooks), never published on the site
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "README.md",
                    "notebooks/exercises"]
templates_path = []
highlight_language = "none"              # docstring `::` blocks are equations, not Python

# ---- MyST / myst-nb
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# "cache": jupyter-cache stores each executed notebook keyed by its code cells; a rebuild with no
# change executes nothing. GNC_SYM_DOCS_EXECUTE=force runs them all again, "off" none.
nb_execution_mode = os.environ.get("GNC_SYM_DOCS_EXECUTE", "cache")
nb_execution_timeout = 600
nb_execution_raise_on_error = True        # a failing cell fails the build
nb_execution_in_temp = True               # files a notebook writes go to a temporary folder
nb_merge_streams = True
nb_render_markdown_format = "myst"      # Markdown outputs (display(Markdown(...))) with $math$

# ---- autodoc / numpydoc
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"                # numpydoc's Parameters sections carry the types
autosummary_generate = False              # gnc_apidoc writes the pages itself
numpydoc_show_class_members = False       # members are documented by autodoc, not as tables
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# The docstrings are written for readers of the source first (Unicode equations, ``::`` blocks):
# docutils' strictness about a few of their layouts is a style matter, not a broken page.
suppress_warnings = ["myst.header"]

# ---- HTML
html_theme = "pydata_sphinx_theme"
html_title = f"gnc_sym {release}"
html_static_path = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_last_updated_fmt = None



# ---- the execution cache, keyed by the package's sources too
def _sources_digest():
    """SHA-256 (16 hex digits) of every file of the installed gnc_sym packages (code, templates).

    jupyter-cache keys a notebook by its code cells only; a notebook whose cells did not change
    but whose library did must run again, or the site shows outputs of old code.
    """
    import hashlib

    import gnc_sym.derivations
    import gnc_sym.models

    h = hashlib.sha256()
    for pkg in (gnc_sym, gnc_sym.models, gnc_sym.derivations):
        for folder in map(Path, pkg.__path__):
            for f in sorted(folder.rglob("*")):
                if f.is_file() and "__pycache__" not in f.parts and f.suffix not in {".pyc", ".so"}:
                    h.update(str(f.relative_to(folder)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def _cache_by_sources(app):
    """Put myst-nb's cache in ``<build>/.jupyter_cache/<sources digest>`` (beside the output
    folder, so ``_build/`` for ``make html`` and the test's temporary folder for the test), and
    remove the caches of other sources."""
    import shutil

    cfg = app.env.mystnb_config
    if os.environ.get("GNC_SYM_DOCS_CACHE"):             # a cache folder chosen by the caller
        root = Path(os.environ["GNC_SYM_DOCS_CACHE"])
    else:
        root = Path(app.outdir).parent / ".jupyter_cache"
    digest = _sources_digest()
    for old in root.glob("*"):
        if old.is_dir() and old.name != digest:
            shutil.rmtree(old, ignore_errors=True)
    app.env.mystnb_config = cfg.copy(execution_cache_path=str(root / digest))


def setup(app):
    # after myst-nb's own builder-inited handler (priority 500), which sets the default path
    app.connect("builder-inited", _cache_by_sources, priority=900)
