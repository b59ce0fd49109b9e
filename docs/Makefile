# Build the site: pip install ".[docs]" (from the top of the checkout), then  make -C docs html
# Warnings are errors (-W), and every warning is listed before failing (--keep-going).
# Incremental: Sphinx re-reads only the pages (and docstrings' modules) that changed, and myst-nb
# takes unchanged notebooks from its cache in _build/.jupyter_cache (keyed by the notebook's code
# and the package's sources, see conf.py): a rebuild with no change executes nothing (~20 s).
# A page's warnings are reported when it is read: `make clean html` for a full check
# (tests/test_docs.py always builds afresh, with -E, into a new folder).
SPHINXOPTS    ?= -W --keep-going -q
SPHINXBUILD   ?= python3 -m sphinx
BUILDDIR      ?= _build

.PHONY: html clean help

html:
	$(SPHINXBUILD) -b html $(SPHINXOPTS) . "$(BUILDDIR)/html"

clean:
	rm -rf "$(BUILDDIR)" api

help:
	@echo "make html   build the site into $(BUILDDIR)/html (warnings are errors)"
	@echo "make clean  remove the build and the generated API pages"
