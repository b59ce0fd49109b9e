"""Sphinx extension: ``project-notes.rst``, the page that lists every page no toctree lists.

Other parts of the project add their notes to ``docs/`` (``docs/fmu.md``, ``docs/testing.md``, ...);
with warnings as errors a page that no toctree includes fails the build. At ``builder-inited`` this
extension reads the toctrees of every source page (MyST ```` ```{toctree} ```` blocks and reST
``.. toctree::`` blocks, globs included), and writes ``project-notes.rst`` (git-ignored) with the
design notes first and then, by title, every page that none of them lists. The root ``index`` lists
``project-notes``.
"""
from __future__ import annotations

import fnmatch
import posixpath
import re
from pathlib import Path

PAGE = "project-notes"
FIRST = ["DESIGN", "PROTOCOL", "reference/aerosonde", "reference/mariner"]
SKIP_DIRS = {"_build", "_ext", "_static", "_templates", "api", "jupyter_execute"}
SUFFIXES = (".md", ".rst", ".ipynb")

_MYST = re.compile(r"^(`{3,}|:{3,})\{toctree\}[^\n]*\n(.*?)^\1", re.M | re.S)
_RST = re.compile(r"^\.\. toctree::[^\n]*\n((?:[ \t]+[^\n]*\n|[ \t]*\n)*)", re.M)


def _docnames(src: Path):
    out = {}
    for p in sorted(src.rglob("*")):
        rel = p.relative_to(src)
        if p.suffix not in SUFFIXES or not p.is_file() or rel.parts[0] in SKIP_DIRS \
                or any(part.startswith(".") for part in rel.parts) or "_build" in rel.parts:
            continue
        out[rel.with_suffix("").as_posix()] = p
    return out


def _entries(text):
    """Toctree entries of a page's text (options and captions dropped, ``title <doc>`` -> doc)."""
    blocks = [m.group(2) for m in _MYST.finditer(text)] + [m.group(1) for m in _RST.finditer(text)]
    for block in blocks:
        for line in block.splitlines():
            s = line.strip()
            if not s or s.startswith(":"):
                continue
            m = re.search(r"<([^>]+)>$", s)
            yield (m.group(1) if m else s).strip()


def unlisted(src: Path):
    """Docnames of the pages that no toctree lists (the root ``index`` and this page excepted)."""
    docs = _docnames(src)
    listed = {"index", PAGE}
    for name, path in docs.items():
        base = posixpath.dirname(name)
        for entry in _entries(path.read_text(encoding="utf-8")):
            entry = entry.lstrip("/") if entry.startswith("/") else \
                posixpath.normpath(posixpath.join(base, entry))
            entry = re.sub(r"\.(md|rst|ipynb)$", "", entry)
            listed.update(d for d in docs if fnmatch.fnmatch(d, entry))
    return [d for d in docs if d not in listed and d not in FIRST]


def generate(app):
    src = Path(app.srcdir)
    extra = unlisted(src)
    lines = ["Project notes", "=============", "",
             "The project's design notes and the notes each of its parts keeps in ``docs/``: the",
             "contract other tools rely on, how derivations plug in, the data the models are checked",
             "against, and the pages the other parts add (collected here automatically).", "",
             ".. toctree::", "   :maxdepth: 1", ""]
    lines += [f"   /{d}" for d in FIRST if (src / f"{d}.md").exists()]
    lines += [f"   /{d}" for d in extra] + [""]
    text = "\n".join(lines)
    path = src / f"{PAGE}.rst"
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        tmp = path.with_suffix(".rst.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
