"""Sphinx extension: one API page per module of gnc_sym, gnc_sym.models and gnc_sym.derivations.

At ``builder-inited`` (before Sphinx reads the sources) the modules are found with
:func:`pkgutil.iter_modules` on the installed packages' ``__path__`` (so a module that another
branch adds, e.g. ``gnc_sym/fmu.py`` or ``derivations/cli_nomoto.py``, gets its page without an
edit here) and ``api/<module>.rst`` is written for each: a summary table of the public names
(``__all__`` where the module has one, else every public name defined in it) and the
``automodule`` with its members, which numpydoc renders. ``api/`` is generated (git-ignored); a page
is rewritten only when its text changes, so incremental builds stay incremental.
"""
from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

PACKAGES = [
    ("gnc_sym", "The engine (vehicle-independent)"),
    ("gnc_sym.models", "Vehicles, sensors and navigation models"),
    ("gnc_sym.derivations", "The exam's problems, scenarios, C exports and CLI plug-ins"),
]


def modules_of(package):
    """Names of the modules directly in ``package`` (sorted; private ``_x`` modules skipped)."""
    pkg = importlib.import_module(package)
    return sorted(f"{package}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)
                  if not m.name.startswith("_") and not m.ispkg)


def public_names(modname):
    """The public names of a module: ``__all__`` if it has one, else the names defined in it."""
    mod = importlib.import_module(modname)
    if hasattr(mod, "__all__"):
        return list(mod.__all__)
    names = []
    for name, obj in vars(mod).items():
        if name.startswith("_"):
            continue
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and \
                getattr(obj, "__module__", None) == modname:
            names.append(name)
    return names


def _title(text, ch):
    return [text, ch * len(text), ""]


def module_page(modname):
    """reST of one module's page: its description, a summary table, then every public name."""
    mod = importlib.import_module(modname)
    lines = _title(f"``{modname}``", "=")
    lines += [f".. automodule:: {modname}", "   :no-members:", "", f".. currentmodule:: {modname}", ""]
    from sphinx.pycode import ModuleAnalyzer

    try:
        attr_docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
    except Exception:  # noqa: BLE001 - no source (a compiled module): no comments to read
        attr_docs = {}
    routines, others = [], []
    for n in public_names(modname):
        obj = getattr(mod, n, None)
        (routines if inspect.isclass(obj) or inspect.isroutine(obj) else others).append((n, obj))
    if routines:
        lines += [".. rubric:: Summary", "", ".. autosummary::", "   :nosignatures:", ""]
        lines += [f"   {n}" for n, _ in routines] + [""]
    for n, obj in routines + others:
        if inspect.isclass(obj):
            lines += [f".. autoclass:: {n}", "   :members:", "   :show-inheritance:", ""]
        elif inspect.isroutine(obj):
            lines += [f".. autofunction:: {n}", ""]
        elif ("", n) in attr_docs:   # data with a ``#:`` comment (its value can be long)
            lines += [f".. autodata:: {n}", "   :no-value:", ""]
        else:   # data without a comment: autodoc would show its type's docstring (dict's...)
            kind = type(obj).__name__
            lines += [f".. py:data:: {n}", f"   :type: {kind}", "",
                      "   Public data of the module (see the module's description above).", ""]
    return "\n".join(lines)


def index_page(groups):
    lines = _title("API reference", "=")
    lines += ["Generated from the numpydoc docstrings of every module; each page opens with the",
              "module's own description (equations, units, sources), then its public names.", ""]
    for (package, blurb), mods in groups:
        lines += _title(f"``{package}`` — {blurb}", "-")
        lines += [".. toctree::", "   :maxdepth: 1", ""]
        lines += [f"   {m}" for m in mods]
        lines += [""]
    return "\n".join(lines)


def _write(path: Path, text: str):
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def generate(app):
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    groups, wanted = [], {"index.rst"}
    for package, blurb in PACKAGES:
        mods = modules_of(package)
        groups.append(((package, blurb), mods))
        for m in mods:
            _write(out / f"{m}.rst", module_page(m))
            wanted.add(f"{m}.rst")
    _write(out / "index.rst", index_page(groups))
    for stale in out.glob("*.rst"):
        if stale.name not in wanted:      # a module that was removed or renamed
            stale.unlink()


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
