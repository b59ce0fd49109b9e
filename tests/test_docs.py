"""The documentation: errata references resolve, docstring examples run, the site builds with
warnings as errors, and three of its pages render offline in headless Chromium.

The site build executes every notebook (myst-nb); it is skipped when Sphinx is not installed
(``pip install ".[docs]"`` or ``".[test]"`` brings it) and the browser check when no Chromium is.
"""
from __future__ import annotations

import doctest
import functools
import http.server
import importlib
import inspect
import json
import os
import pkgutil
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SOURCES = ["gnc_sym", "models", "derivations", "notebooks"]

# "ERRATA 7", "ERRATA 7-10", "ERRATA 12–14", "ERRATA 23 and 24", "ERRATA items 18-22"
_CITE = re.compile(r"ERRATA(?:\s+items?)?\s+(\d+)(?:\s*(?:-|–|—|and|to)\s*(\d+))?")
_ENTRY = re.compile(r"^### ERRATA (\d+) ", re.M)
_TEST_NAME = re.compile(r"`tests/(test_\w+\.py)::(test_\w+)`")


_CITE_LIST = re.compile(r"[\"']errata[\"']\s*:\s*\[([\d,\s]*)\]")   # results: "errata": [19, 20]


def cited_errata(text):
    """The ERRATA numbers a text cites, ranges expanded (``12-14`` -> 12, 13, 14), and the
    numbers of the ``"errata": [...]`` lists that results carry."""
    out = {int(n) for lst in _CITE_LIST.findall(text) for n in re.findall(r"\d+", lst)}
    for a, b in _CITE.findall(text):
        lo, hi = int(a), int(b) if b else int(a)
        assert lo <= hi, f"backwards range ERRATA {a}-{b}"
        out.update(range(lo, hi + 1))
    return out


def _source_files():
    for folder in SOURCES:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix in {".py", ".ipynb", ".md"} and "__pycache__" not in path.parts:
                yield path


def test_cited_errata_parser():
    text = "x (ERRATA 7) y ERRATA 12-14, ERRATA 4–5; ERRATA 23 and 24, ERRATA items 18-22"
    assert cited_errata(text) == {7, 12, 13, 14, 4, 5, 23, 24, 18, 19, 20, 21, 22}
    assert cited_errata("the ERRATA item that explains") == set()
    assert cited_errata('res = {"errata": [19, 20]}') == {19, 20}


def test_every_errata_reference_resolves():
    errata = (DOCS / "errata.md").read_text(encoding="utf-8")
    entries = [int(n) for n in _ENTRY.findall(errata)]
    assert entries == list(range(1, len(entries) + 1)), "entries numbered 1, 2, ... in order"
    for n in entries:   # each entry has its anchor and says the four things
        assert f"(errata-{n})=" in errata, n
    blocks = re.split(r"^### ERRATA \d+ ", errata, flags=re.M)[1:]
    for n, block in zip(entries, blocks):
        for part in ("**Printed:**", "**Right:**", "**Why:**", "**Shown by:**"):
            assert part in block, f"ERRATA {n} lacks {part}"
    unresolved = {}
    n_cites = 0
    for path in _source_files():
        cited = cited_errata(path.read_text(encoding="utf-8"))
        n_cites += len(cited)
        missing = cited - set(entries)
        if missing:
            unresolved[str(path.relative_to(ROOT))] = sorted(missing)
    assert n_cites > 20, "the scan found the citations"
    assert not unresolved, f"ERRATA cited without an entry in docs/errata.md: {unresolved}"


def test_tests_named_in_errata_exist():
    errata = (DOCS / "errata.md").read_text(encoding="utf-8")
    named = _TEST_NAME.findall(errata)
    assert len(named) >= 24
    for file, name in named:
        src = (ROOT / "tests" / file).read_text(encoding="utf-8")
        assert re.search(rf"^def {name}\(", src, re.M), f"tests/{file}::{name} does not exist"


def test_errata_7_heading_loop_has_unit_dc_gain():
    """ERRATA 7 by hand: T ψ'' + ψ' = K (K_p (ψ_d − ψ) − K_d ψ') gives K K_p/T over the monic
    polynomial, so the DC gain is 1; the printed numerator K K_p would give T."""
    import sympy as sp

    from gnc_sym.derivations import problem1 as p1

    s, T, K, Kp, Kd = sp.symbols("s T K Kp Kd")
    hand = (K * Kp / T) / (s**2 + (1 + K * Kd) / T * s + K * Kp / T)
    printed = (K * Kp) / (s**2 + (1 + K * Kd) / T * s + K * Kp / T)
    H = p1.pd_design(22.0, 0.1, 1.0, 0.3)["transfer"]
    H = H.subs({v: sp.Symbol(v.name) for v in H.free_symbols})   # drop the assumptions
    assert sp.simplify(H - hand) == 0
    assert sp.simplify(H.subs(s, 0)) == 1
    assert sp.simplify(printed.subs(s, 0)) == T


def test_notes_cited_by_the_code_are_in_the_repository():
    """``docs/...`` paths, ``DESIGN.md`` and ``reference/<x>.md`` cited in the code exist here."""
    missing = []
    for path in _source_files():
        text = path.read_text(encoding="utf-8")
        for rel in re.findall(r"\bdocs/([\w./-]+\.md)", text):
            if not (DOCS / rel).exists():
                missing.append((path.name, "docs/" + rel))
        for name in re.findall(r"\breference/([\w-]+\.md)", text):
            if not (DOCS / "reference" / name).exists():
                missing.append((path.name, "reference/" + name))
        if re.search(r"\bDESIGN\.md\b", text) and not (DOCS / "DESIGN.md").exists():
            missing.append((path.name, "DESIGN.md"))
    assert not missing, missing


def test_report_points_to_the_errata(tmp_path, monkeypatch):
    from gnc_sym import report
    from gnc_sym.io import Result

    monkeypatch.setattr(report, "_sections", lambda results, figs: {n: "text" for n in results})
    md = report.write_report(tmp_path / "rep", {"1": Result()}).read_text(encoding="utf-8")
    assert "docs/errata.md" in md and (DOCS / "errata.md").exists()


def test_every_public_function_class_and_method_has_a_docstring():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import gnc_apidoc   # needs Sphinx only to build, not to list the modules
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    undocumented = []
    for package, _ in gnc_apidoc.PACKAGES:
        for modname in gnc_apidoc.modules_of(package):
            mod = importlib.import_module(modname)
            assert (mod.__doc__ or "").strip(), f"module {modname} has no docstring"
            for name in gnc_apidoc.public_names(modname):
                obj = getattr(mod, name, None)
                if not (inspect.isroutine(obj) or inspect.isclass(obj)):
                    continue
                if not inspect.getdoc(obj):
                    undocumented.append(f"{modname}.{name}")
                if inspect.isclass(obj):
                    for k, v in vars(obj).items():
                        if not k.startswith("_") and inspect.isfunction(v) and not inspect.getdoc(v):
                            undocumented.append(f"{modname}.{name}.{k}")
    assert not undocumented, undocumented


# ------------------------------------------------------------------- the site's own extensions
@pytest.fixture(scope="module")
def ext():
    """The local Sphinx extensions of docs/_ext, importable without Sphinx running."""
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        pytest.importorskip("sphinx")
        import gnc_docstrings
        import gnc_notes
        yield {"docstrings": gnc_docstrings, "notes": gnc_notes}
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def test_tidy_docstring_layouts(ext):
    tidy = ext["docstrings"].tidy_docstring
    lines = ["Bound: |y_e| < U.", "", "| a line block", "", "::", "", "    |x| in a literal block",
             "", ">>> abs(-1)  # |x|", "1"]
    tidy(lines)
    assert lines[0] == "Bound: \\|y_e\\| < U."            # absolute value: not a substitution
    role = ["Drag :math:`X_{u|u|} u|u|` at |u| > 0."]
    tidy(role)
    assert role == ["Drag :math:`X_{u|u|} u|u|` at \\|u\\| > 0."]   # TeX's | left alone
    assert lines[2] == "| a line block"                      # line block untouched
    assert "    |x| in a literal block" in lines and ">>> abs(-1)  # |x|" in lines
    # "text:" + an equation block -> "text::" (shown verbatim)
    lines = ["The model:", "", "    x' = a x", "           + b u"]
    tidy(lines)
    assert lines[0] == "The model::" and lines[2:] == ["    x' = a x", "           + b u"]
    # an equation paragraph laid out over several indents -> a literal block
    lines = ["Summary.", "", "s = a", "      / b", "C = d"]
    tidy(lines)
    assert lines[2:4] == ["::", ""] and lines[4:] == ["    s = a", "          / b", "    C = d"]
    # numpydoc entries ("name : type" + deeper description) are left alone
    lines = ["Parameters", "----------", "x : float", "    The value.", "y : int", "    Other."]
    before = list(lines)
    tidy(lines)
    assert lines == before
    # references: one paragraph per entry, hanging indents undone
    lines = ["References", "----------", "[A1] First, Book,", "     2001.", "[B2] Second."]
    tidy(lines)
    assert lines[2:] == ["", "[A1] First, Book,", "2001.", "", "[B2] Second."]


def test_doc_paths_in_docstrings_become_links(ext):
    link = ext["docstrings"].link_doc_refs
    assert link("see ``docs/reference/aerosonde.md``:") == \
        "see :doc:`docs/reference/aerosonde.md </reference/aerosonde>`:"
    assert link("(docs/estimation.md says)") == "(:doc:`docs/estimation.md </estimation>` says)"
    assert link("the ``report.md`` and docs/nothing.md") == "the ``report.md`` and docs/nothing.md"


def test_pages_outside_every_toctree_are_collected(ext, tmp_path):
    (tmp_path / "guide").mkdir()
    (tmp_path / "index.md").write_text("# x\n\n```{toctree}\nguide/index\nlisted <listed>\n```\n")
    (tmp_path / "guide" / "index.md").write_text("# g\n\n```{toctree}\n:glob:\n*\n```\n")
    (tmp_path / "guide" / "a.md").write_text("# a\n")
    (tmp_path / "listed.rst").write_text("L\n=\n\n.. toctree::\n   :maxdepth: 1\n\n   sub/b\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.md").write_text("# b\n")
    (tmp_path / "fmu.md").write_text("# fmu\n")
    (tmp_path / "testing.md").write_text("# testing\n")
    assert ext["notes"].unlisted(tmp_path) == ["fmu", "testing"]


# ----------------------------------------------------------------------------------- doctests
def _all_modules():
    names = []
    for package in ("gnc_sym", "gnc_sym.models", "gnc_sym.derivations"):
        pkg = importlib.import_module(package)
        # the subpackages (gnc_sym.models, gnc_sym.derivations inside an installed gnc_sym) are
        # the groups of the index, not pages of their own
        names += sorted(f"{package}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)
                        if not m.ispkg)
    return names


MODULES = _all_modules()
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


class NumericChecker(doctest.OutputChecker):
    """Doctest output check that accepts floats equal to 1e-9 relative (the text around them exact).

    The last printed digit of a float computed by generated C or the CasADi VM may differ from the
    docstring's; the example is about the value, not the rounding.
    """

    def check_output(self, want, got, optionflags):
        if super().check_output(want, got, optionflags):
            return True
        if _NUMBER.sub("#", " ".join(want.split())) != _NUMBER.sub("#", " ".join(got.split())):
            return False
        w, g = _NUMBER.findall(want), _NUMBER.findall(got)
        return len(w) == len(g) and all(
            abs(float(a) - float(b)) <= 1e-9 * max(abs(float(a)), abs(float(b)), 1e-300)
            for a, b in zip(w, g))


def test_numeric_checker():
    c, flags = NumericChecker(), doctest.NORMALIZE_WHITESPACE
    assert c.check_output("0.00045454545454545455\n", "0.00045454545454545465\n", flags)
    assert c.check_output("array([1.0, 2.5])\n", "array([1.0000000000001, 2.5])\n", flags)
    assert not c.check_output("0.00045\n", "0.00046\n", flags)
    assert not c.check_output("x = 1.0\n", "y = 1.0\n", flags)


@pytest.mark.parametrize("modname", MODULES)
def test_docstring_examples_run(modname, monkeypatch, tmp_path):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)          # an example that writes a file writes it here
    mod = importlib.import_module(modname)
    tests = doctest.DocTestFinder().find(mod)
    runner = doctest.DocTestRunner(NumericChecker(),
                                    optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t, out=lambda s: None)
    res = runner.summarize(verbose=False)
    if res.failed:
        # run again with the report on stdout, so pytest shows which example failed and how
        report = []
        runner = doctest.DocTestRunner(NumericChecker(),
                                    optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
        for t in doctest.DocTestFinder().find(mod):   # fresh globals: run() clears them
            runner.run(t, out=report.append)
        pytest.fail(f"{res.failed} of {res.attempted} examples of {modname} failed:\n"
                    + "".join(report))


def test_there_are_docstring_examples():
    n = 0
    for modname in MODULES:
        n += sum(len(t.examples) for t in doctest.DocTestFinder().find(importlib.import_module(modname)))
    assert n >= 20


# ------------------------------------------------------------------------------ the user guide
#: the guide's topics (issue 19): each page has a worked example that runs and typeset equations
GUIDE = ["models", "linearisation", "design", "estimation", "simulation", "codegen", "montecarlo",
         "teaching"]


@pytest.mark.parametrize("page", GUIDE)
def test_guide_page_has_a_worked_example_that_runs(page, monkeypatch, tmp_path):
    """The ``>>>`` examples of docs/guide/<page>.md run (doctest, outputs compared to 1e-9), and
    the page writes its equations as math (a displayed ``$$`` block)."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)
    path = DOCS / "guide" / f"{page}.md"
    text = path.read_text(encoding="utf-8")
    assert len(text.split()) >= 300, f"{page}: a stub"
    assert re.search(r"^\$\$$", text, re.M), f"{page}: no displayed equation"
    assert "```python" not in text, f"{page}: code that nothing runs (write it as >>> examples)"
    test = doctest.DocTestParser().get_doctest(text, {}, f"guide/{page}", str(path), 0)
    assert len(test.examples) >= 3, f"{page}: no worked example"
    runner = doctest.DocTestRunner(NumericChecker(),
                                    optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report = []
    runner.run(test, out=report.append)
    assert not runner.failures, "".join(report)


def test_guide_lists_every_topic_page():
    index = (DOCS / "guide" / "index.md").read_text(encoding="utf-8")
    for page in GUIDE:
        assert re.search(rf"^{page}$", index, re.M), page


# ------------------------------------------------------------------------------ the site build
@pytest.fixture(scope="module")
def site(site_build):
    """The site, built once per session (tests/conftest.py: ``site_build``) with -W --keep-going
    into a temporary folder: no warning, no error."""
    assert site_build.returncode == 0 and not site_build.warnings, site_build.stderr[-6000:]
    return site_build.html


def test_site_builds_without_warnings(site):
    assert (site / "index.html").exists()
    for page in ("getting-started", "errata", "cli", "api/index", "notebooks"):
        assert (site / f"{page}.html").exists(), page


def test_api_has_a_page_for_every_module_and_every_public_name(site):
    for modname in MODULES:
        page = site / "api" / f"{modname}.html"
        assert page.exists(), modname
        html = page.read_text(encoding="utf-8")
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            assert f'id="{modname}.{name}"' in html, f"{modname}.{name} is not documented"


def test_cli_reference_lists_every_subcommand(site):
    from gnc_sym.cli import build_parser

    html = (site / "cli.html").read_text(encoding="utf-8")
    parser = build_parser()
    subs = next(a for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict))
    assert len(subs.choices) >= 4
    for name, sub in subs.choices.items():
        assert f"gnc-sym {name}" in html, name
        for action in sub._actions:
            for opt in action.option_strings:
                assert opt in html, (name, opt)


def test_every_notebook_is_rendered_with_its_outputs(site):
    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))
    assert notebooks
    for nb in notebooks:
        html = (site / "notebooks" / f"{nb.stem}.html").read_text(encoding="utf-8")
        assert "cell_output" in html, f"{nb.name} rendered without outputs"
    # the notebooks that plot have their figures in the page and the files beside it
    figs = 0
    for nb in notebooks:
        html = (site / "notebooks" / f"{nb.stem}.html").read_text(encoding="utf-8")
        for src in re.findall(r'<img[^>]+src="([^"]+)"', html):
            if src.startswith("data:"):
                figs += 1
                continue
            assert (site / "notebooks" / src).resolve().exists(), (nb.name, src)
            figs += 1
    assert figs >= 3


_PLOTS = re.compile(r"^(?:\w+(?:\s*,\s*\w+)*\s*=\s*)?plt\.(?:figure|subplots|plot|hist|semilogx|"
                    r"semilogy|loglog|scatter|step|imshow)\(", re.M)


def test_every_figure_of_every_notebook_is_on_its_page(site):
    """Each image output of each executed notebook is an <img> of its page, and every cell that
    draws at its top level (``plt.subplots(...)``, ``plt.plot(...)``, ...) has one: with the
    kernels on a non-interactive backend (MPLBACKEND=Agg inherited from the build) those cells
    have no output at all, and the site would show none of the figures."""
    executed = site.parent / "jupyter_execute" / "notebooks"
    total, missing = 0, []
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads((executed / nb.name).read_text(encoding="utf-8"))["cells"]
        n_img = 0
        for i, cell in enumerate(c for c in cells if c["cell_type"] == "code"):
            imgs = sum(1 for o in cell.get("outputs", []) if any(k.startswith("image/")
                                                                 for k in o.get("data", {})))
            if _PLOTS.search("".join(cell["source"])) and not imgs:
                missing.append(f"{nb.name}, code cell {i + 1}")
            n_img += imgs
        html = (site / "notebooks" / f"{nb.stem}.html").read_text(encoding="utf-8")
        shown = [s for s in re.findall(r'<img[^>]+src="([^"]+)"', html)
                 if s.startswith(("data:image", "../_images/"))]
        assert len(shown) == n_img, f"{nb.name}: {n_img} figures, {len(shown)} on its page"
        for src in shown:
            assert src.startswith("data:") or (site / "notebooks" / src).resolve().exists(), src
        total += n_img
    assert not missing, f"cells that plot but have no figure: {missing}"
    assert total >= 10     # 00, 01 x4, 02 x2, 03 x2, 04 x2, 06, 07 at the time of writing


_TEX = re.compile(r"\\(?:frac|dot|ddot|hat|tilde|sqrt|partial|alpha|beta|gamma|delta|epsilon|zeta|"
                  r"theta|lambda|mu|nu|xi|pi|rho|sigma|tau|phi|chi|psi|omega|Gamma|Delta|Theta|"
                  r"Phi|Psi|Omega|mathbf|mathrm|operatorname|begin|end|left|right|quad|qquad|"
                  r"cdot|times|top|int|sum|le|ge|leq|geq|approx|infty|to)(?![A-Za-z])"
                  r"|\\\(|\\\[|\$\$|[A-Za-z0-9)\]}]\^\{|[A-Za-z0-9]_\{")
# an equation laid out in a verbatim block: an assignment with a power, a subscript, a root, a
# transpose or a dotted (derivative) letter, as the docstrings used to write them
_PSEUDO = re.compile(r"=.*(?:\^|_\{|\bsqrt\(|\batan2?\(|[\u0307\u0302]|\bdet\b|\bsin\b|\bcos\b|"
                     r"[²³⁻¹]|\bexp\(|\be\^)|\w'\s*=")


def _page_text(html):
    """The text a reader sees: scripts, styles, verbatim/code and typeset math removed."""
    html = re.sub(r"<(script|style)[\s\S]*?</\1>", " ", html)
    html = re.sub(r'<(span|div) class="(?:[^"]* )?math(?: [^"]*)?">[\s\S]*?</\1>', " ", html)
    html = re.sub(r"<(pre|code)[^>]*>[\s\S]*?</\1>", " ", html)
    return re.sub(r"<[^>]+>", " ", html)


def _site_pages(site):
    return [p for p in sorted(site.rglob("*.html"))
            if not {"_static", "_sources", "_modules"} & set(p.relative_to(site).parts)
            and p.name not in {"genindex.html", "search.html", "py-modindex.html"}]


def test_no_raw_tex_and_no_pseudo_tex_code_blocks(site):
    """No page shows TeX source as text, no API page writes an equation as a verbatim block (they
    are ``:math:`` / ``.. math::``), and the pages with equations have typeset math."""
    import html as htmllib

    raw, blocks = {}, {}
    for page in _site_pages(site):
        name = str(page.relative_to(site))
        html = page.read_text(encoding="utf-8")
        left = _TEX.findall(_page_text(html))
        if left:
            raw[name] = left[:5]
        if name.startswith("api/"):
            for pre in re.findall(r'<div class="highlight-(?:none|default|text) notranslate">'
                                  r'<div class="highlight"><pre>([\s\S]*?)</pre>', html):
                text = htmllib.unescape(re.sub(r"<[^>]+>", "", pre))
                if text.lstrip().startswith(">>>"):
                    continue                       # a doctest
                if _PSEUDO.search(text) or _TEX.search(text):
                    blocks.setdefault(name, []).append(text.strip().splitlines()[0][:70])
            for code in re.findall(r"<code[^>]*>([\s\S]*?)</code>", html):
                text = htmllib.unescape(re.sub(r"<[^>]+>", "", code))
                if _TEX.search(text):
                    blocks.setdefault(name, []).append(text[:70])
            for code in re.findall(r"<code[^>]*>([\s\S]*?)</code>", html):   # a page by its path
                text = htmllib.unescape(re.sub(r"<[^>]+>", "", code)).strip()
                m = re.fullmatch(r"(?:docs/|shared/)?([\w/-]+)\.md", text)
                if m and (DOCS / f"{m.group(1)}.md").exists() and "<a " not in code:
                    blocks.setdefault(name, []).append(f"{text} (not a link)")
    assert not raw, f"raw TeX shown as text: {raw}"
    assert not blocks, f"equations in code blocks (write :math: / .. math::): {blocks}"
    # math is typeset: MathJax spans on the pages whose sources write math
    n_math = {}
    for page in _site_pages(site):
        n_math[str(page.relative_to(site))] = page.read_text(encoding="utf-8").count('class="math')
    for must in ("errata.html", "api/gnc_sym.models.uav.html", "api/gnc_sym.models.mariner.html",
                 "api/gnc_sym.trim.html", "api/gnc_sym.estimation.html", "guide/estimation.html"):
        assert n_math.get(must, 0) >= 2, (must, n_math.get(must))
    assert sum(1 for n in n_math.values() if n) >= 30, "pages with typeset math"


def test_pseudo_tex_detector():
    assert _PSEUDO.search("V_a = sqrt(u^2 + v^2 + w^2)")
    assert _PSEUDO.search("u̇ = X' (U²/L) / m11") and _PSEUDO.search("X' = Xu u + Xuu u²")
    assert not _PSEUDO.search("typedef struct { double N; } x_in;")
    assert _TEX.search(r"\\frac{a}{b}") and _TEX.search("e^{Ah}") and _TEX.search("C_{Ddelta}")
    assert not _TEX.search("cache_dir() / f\"{name}_{digest}.so\"") and not _TEX.search("a_b")


def test_site_loads_nothing_from_the_network(site):
    mathjax = site / "_static" / "mathjax" / "tex-chtml.js"
    assert mathjax.exists() and mathjax.stat().st_size > 100_000
    pattern = re.compile(r'<(?:script|link|img|iframe)[^>]+(?:src|href)="((?:https?:)?//[^"]+)"')
    remote = {}
    for page in site.rglob("*.html"):
        hits = pattern.findall(page.read_text(encoding="utf-8"))
        if hits:
            remote[str(page.relative_to(site))] = hits
    assert not remote, remote
    index = (site / "index.html").read_text(encoding="utf-8")
    assert "_static/mathjax/tex-chtml.js" in index


# -------------------------------------------------------------------------- the browser check
def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class _Handler(http.server.SimpleHTTPRequestHandler):
    log = None

    def log_message(self, fmt, *args):   # record, don't print
        pass

    def send_response(self, code, message=None):
        self.log.append((self.path, code))
        super().send_response(code, message)


@pytest.fixture(scope="module")
def served(site):
    """The built site served on 127.0.0.1 (a free port); yields (base_url, request_log)."""
    log = []
    handler = functools.partial(type("H", (_Handler,), {"log": log}), directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", log
    finally:
        server.shutdown()
        server.server_close()


def _dump_dom(browser, url, profile):
    # Everything but the local server is cut off: no host resolves except 127.0.0.1, and
    # Chromium's own background traffic (updates, metrics, sync) is switched off.
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--no-first-run", "--no-default-browser-check", "--disable-extensions",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-default-apps", "--disable-domain-reliability", "--metrics-recording-only",
           "--disable-client-side-phishing-detection", "--disable-features=Translate,MediaRouter",
           "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
           f"--user-data-dir={profile}", "--virtual-time-budget=15000", "--dump-dom", url]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.skipif(_chromium() is None, reason="no Chromium installed")
def test_pages_render_in_headless_chromium(served, site, tmp_path):
    base, log = served
    browser = _chromium()
    # an API page with docstring math (e.g. rk4_step's), and a notebook page with math and figures
    api_page = next(f"api/{p.name}" for p in sorted((site / "api").glob("gnc_sym.*.html"))
                    if 'class="math' in p.read_text(encoding="utf-8"))
    nb_page = next(f"notebooks/{p.name}" for p in sorted((site / "notebooks").glob("*.html"))
                   if "<img" in (t := p.read_text(encoding="utf-8")) and 'class="math' in t)
    doms, fetched = {}, {}
    # and the pages a student reads for the equations: the errata, a model's API page, the guide
    pages = ("index.html", api_page, nb_page, "errata.html", "api/gnc_sym.models.uav.html",
             "guide/estimation.html")
    for i, page in enumerate(pages):
        log.clear()
        # a fresh profile per page: nothing comes from Chromium's cache, every resource is asked for
        doms[page] = _dump_dom(browser, f"{base}/{page}", tmp_path / f"profile{i}")
        # (the browser asks for /favicon.ico by itself; no page links one)
        failed = [(p, c) for p, c in log if c >= 400 and p != "/favicon.ico"]
        assert not failed, f"{page}: missing resources {failed}"
        requested = {p.split("?")[0] for p, _ in log}
        fetched[page] = {p.split("?")[0] for p, c in log if c == 200}
        assert f"/{page}" in requested
        assert any(p.endswith(".css") for p in requested), f"{page}: no style sheet loaded"
        assert "/_static/mathjax/tex-chtml.js" in requested, f"{page} did not load MathJax"
        # MathJax typeset the math: CHTML elements present, its fonts loaded, no raw TeX left
        assert "<mjx-container" in doms[page], f"{page}: math not typeset"
        assert any(p.endswith(".woff") for p in requested), f"{page}: MathJax fonts not loaded"
        text = re.sub(r"<(script|pre|code|style)[\s\S]*?</\1>", "", doms[page])
        text = re.sub(r"<[^>]+>", " ", text)
        left = re.findall(r"\\\(|\\\[|\\(?:frac|left|right|dot|delta|psi|sqrt)\b", text)
        assert not left, f"{page}: TeX left untypeset: {left[:5]}"
        # every math element of the page is typeset, and none failed (MathJax marks a TeX error
        # with <mjx-merror>)
        static = (site / page).read_text(encoding="utf-8")
        n_math = len(re.findall(r'<(?:span|div) class="math[^"]*"', static))
        assert doms[page].count("<mjx-container") >= n_math, (page, n_math)
        assert "<mjx-merror" not in doms[page], f"{page}: MathJax could not typeset some TeX"
    # the API page shows the module's public functions; the notebook page its figures
    mod = api_page[len("api/"):-len(".html")]
    names = getattr(importlib.import_module(mod), "__all__", [])
    assert names and all(f'id="{mod}.{n}"' in doms[api_page] for n in names)
    imgs = [s for s in re.findall(r'<img[^>]+src="([^"]+)"', doms[nb_page])
            if not s.startswith("data:")]
    assert imgs, "the notebook page has no figure"
    for src in imgs:
        assert any(p.endswith("/" + src.split("/")[-1]) for p in fetched[nb_page]), src
