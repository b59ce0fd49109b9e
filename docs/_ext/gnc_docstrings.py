"""Sphinx extension: docstrings written for the source reader, made valid reST for the page.

The docstrings of gnc_sym are numpydoc, read first in the source: absolute values ``|x|``,
equation blocks laid out by hand, references with hanging indents. :func:`tidy_docstring` turns
those layouts into valid reST (so the build has no warnings) without editing the modules; it runs
on every docstring autodoc and autosummary read, before numpydoc (priority 400 < its 500).
"""
from __future__ import annotations

import re
from pathlib import Path

_LIST_ITEM = re.compile(r"^\s*([-*+•]|\d+[.)]|\(\w\)|\[\w+\])\s")
_SECTION_RULE = re.compile(r"^\s*-{3,}\s*$")
_ENTRY_SECTIONS = {"Parameters", "Other Parameters", "Returns", "Yields", "Receives", "Raises",
                   "Warns", "Attributes", "Methods", "See Also"}


def _indent(line):
    return len(line) - len(line.lstrip())


def _literal_ranges(lines):
    """Indices of the lines inside ``::`` literal blocks and ``>>>`` doctest blocks."""
    inside, base, lit = set(), None, False
    for i, line in enumerate(lines):
        s = line.strip()
        if lit:
            if s and _indent(line) <= base:
                lit = False
            else:
                inside.add(i)
                continue
        if s.startswith(">>>") or (s.startswith("...") and i - 1 in inside):
            inside.add(i)
            continue
        if s.endswith("::"):
            lit, base = True, _indent(line)
    return inside


_DOCS = Path(__file__).resolve().parents[1]
# a note of the site cited by its path: ``docs/estimation.md``, docs/PROTOCOL.md, ``DESIGN.md``,
# ``shared/reference/mariner.md`` (the path in the checkout that the reader of the source follows)
_DOC_REF = re.compile(r"``((?:docs/|shared/)?([\w/-]+)\.md)``|(?<![\w/`<:])(docs/([\w/-]+)\.md)\b")


def link_doc_refs(line):
    """``docs/x.md`` (in double backticks or bare) -> a link to the page x, when the site has it."""
    def repl(m):
        shown, name = (m.group(1), m.group(2)) if m.group(1) else (m.group(3), m.group(4))
        if not (_DOCS / f"{name}.md").exists():
            return m.group(0)
        return f":doc:`{shown} </{name}>`"
    return _DOC_REF.sub(repl, line)


def tidy_docstring(lines):
    """Return ``lines`` with the source-reader layouts turned into valid reST (in place).

    - an absolute value ``|x|`` is not a substitution: ``|`` is escaped outside literal and
      doctest blocks (a line that starts with ``| `` is a line block and is left alone);
    - a paragraph ending in ``:`` followed by an indented block that is not a list (an equation
      block, e.g. ``C_L = ...``) becomes ``::``, so the block is shown verbatim as written;
    - a ``References`` section lists one reference per paragraph (hanging indents undone);
    - a page of the site cited by its path (``docs/estimation.md``) becomes a link to it.
    """
    lit = _literal_ranges(lines)
    out = []
    for i, line in enumerate(lines):
        if i not in lit and not re.match(r"\s*\|(\s|$)", line):   # "| text" is a line block
            # (not inside a :math:`...` role, where | is TeX's and \| would be a double bar)
            line = "".join(part if part.startswith(":math:`") else re.sub(r"(?<!\\)\|", r"\\|", part)
                           for part in re.split(r"(:math:`[^`]*`)", line))
        if i not in lit:
            line = link_doc_refs(line)
        out.append(line)
    # "text:" + blank + deeper block (not a list, not a directive) -> "text::"
    for i in range(len(out) - 2):
        a, b = out[i], out[i + 1]
        if not (a.rstrip().endswith(":") and not a.rstrip().endswith("::") and not b.strip()):
            continue
        j = i + 2
        while j < len(out) and not out[j].strip():
            j += 1
        if j >= len(out) or i in lit:
            continue
        c = out[j]
        if _indent(c) > _indent(a) and not _LIST_ITEM.match(c) and not c.lstrip().startswith(".. ") \
                and not a.lstrip().startswith(".. ") and not a.lstrip().startswith(":"):
            out[i] = a.rstrip() + ":"
    # any other block quote (a block deeper than the paragraph before it) that is not a list, a
    # directive or a field: an equation block laid out by hand -> shown verbatim
    lit = _literal_ranges(out)
    fixed, prev = [], None                     # prev: the last non-blank line seen
    for i, line in enumerate(out):
        s = line.strip()
        if s and i not in lit and prev is not None and i > 0 and not out[i - 1].strip() \
                and _indent(line) > _indent(prev) and not prev.rstrip().endswith("::") \
                and not prev.lstrip().startswith(".. ") \
                and not _LIST_ITEM.match(line) and not s.startswith((".. ", ":", ">>>")):
            fixed += [" " * _indent(prev) + "::", ""]
        fixed.append(line)
        if s:
            prev = line
    out = fixed
    # a paragraph laid out over several indents that is neither a list nor a well-formed
    # definition list (every term line followed by its deeper definition), outside the numpydoc
    # sections whose entries are "name : type" + description: an equation block -> verbatim
    lit = _literal_ranges(out)
    fixed, i, section = [], 0, ""
    while i < len(out):
        if i + 1 < len(out) and out[i].strip() and _SECTION_RULE.match(out[i + 1]):
            section = out[i].strip()
        j = i
        while j < len(out) and out[j].strip() and j not in lit:
            j += 1
        para = out[i:j]
        if len(para) >= 2 and section not in _ENTRY_SECTIONS and not _LIST_ITEM.match(para[0]) \
                and not para[0].lstrip().startswith((".. ", ":", ">>>")) \
                and not _SECTION_RULE.match(para[1]) and (i == 0 or not out[i - 1].strip()):
            b = _indent(para[0])
            ind = [_indent(x) for x in para]
            if any(n > b for n in ind) and not all(
                    ind[k + 1] > b for k in range(len(para)) if ind[k] == b and k + 1 < len(para)) \
                    or (ind[-1] == b and any(n > b for n in ind)):
                fixed += [" " * b + "::", ""] + ["    " + x for x in para]
                i = j
                continue
        if j == i:
            fixed.append(out[i])
            i += 1
        else:
            fixed += para
            i = j
    out = fixed
    # References: one paragraph per "[key] ..." entry, continuation lines joined
    res, in_refs, base, hang = [], False, 0, 0
    for k, line in enumerate(out):
        s = line.strip()
        if k + 1 < len(out) and _SECTION_RULE.match(out[k + 1]) and s:
            in_refs, base = (s == "References"), _indent(line)
        elif in_refs and s and not _SECTION_RULE.match(line):
            if _indent(line) < base:
                in_refs = False
            elif _LIST_ITEM.match(line) and not s.startswith("["):
                hang = 2                          # "- entry": continuation under the text
                line = " " * base + s
            elif s.startswith("[") or s.startswith(".. ["):
                if res and res[-1].strip():
                    res.append("")
                hang = 0
                line = " " * base + s
            else:
                line = " " * (base + hang) + s
        res.append(line)
    lines[:] = res


def _process_docstring(app, what, name, obj, options, lines):
    tidy_docstring(lines)


def setup(app):
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
