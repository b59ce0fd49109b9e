"""Sphinx configuration of the gnc_sym site (``make -C docs html``; see docs/index.md, "Why Sphinx").

Everything the site needs comes from PyPI (the ``docs`` extra) and from the checkout itself:
- the API reference is generated at build time by ``_ext/gnc_apidoc.py`` from the installed
  packages ``gnc_sym``, ``gnc_sym.models`` and ``gnc_sym.derivations`` (every module found there,
  so modules added later appear without an edit here), rendered by autodoc + numpydoc;
- the CLI reference by ``_ext/gnc_cli.py`` from :func:`gnc_sym.cli.build_parser` (so the
  subcommands plugged in through ``derivations/cli_*.py`` appear too);
- the notebooks (``notebooks/`` through the ``docs/notebooks`` link) are executed by myst-nb during
  the build; an error in a cell fails the build;
- math is typeset by MathJax 3 shipped inside the PyPI package ``sphinx-mathjax-offline`` and
  copied into ``_static/mathjax``: no page loads anything from the network.
"""
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")   # notebook kernels inherit it: figures without a display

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
]

source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "README.md"]
templates_path = []
highlight_language = "none"              # docstring `::` blocks are equations, not Python

# ---- MyST / myst-nb
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = os.environ.get("GNC_SYM_DOCS_EXECUTE", "force")   # every notebook, every build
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

