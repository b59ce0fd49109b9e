# Build the site: pip install ".[docs]" (from the top of the checkout), then  make -C docs html
# Warnings are errors (-W), and every warning is listed before failing (--keep-going).
SPHINXOPTS    ?= -W --keep-going -E -q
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
