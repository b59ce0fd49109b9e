"""The exam report: one Markdown file with LaTeX and PNG figures answering every sub-question.

Each derivation module contributes a section through its ``report(result, fig_dir)`` function
(see ``docs/PROTOCOL.md``); this module only assembles them.
"""
from __future__ import annotations

import importlib
import json
from pathlib import Path

from .io import prepare_out_dir, to_jsonable

TITLES = {
    "1": "Problem 1 — Ship path-following control system",
    "2": "Problem 2 — UAV altitude control system",
    "3": "Problem 3 — Estimation and navigation",
    "4": "Problem 4 — Concept checks",
}


def write_report(out_dir, results, force=False):
    """Write ``report.md``, ``figures/*.png`` and ``solution.json`` into ``out_dir``.

    ``results`` maps a problem number ("1".."4") to the dict its ``solve`` returned. Refuses a
    non-empty folder unless ``force``. Returns the path of ``report.md``.
    """
    import matplotlib

    matplotlib.use("Agg")
    out = prepare_out_dir(out_dir, force=force)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    parts = ["# gnc_sym — the exam solved from the models", "",
             "Every number below is computed by gnc_sym from the models (CasADi expressions "
             "written once); where the printed solution differs from the exact result both are "
             "shown with the ERRATA item that explains the difference.", ""]
    parts.append("Contents: " + ", ".join(f"[{TITLES[n]}](#problem-{n})" for n in results))
    parts.append("")
    merged = {}
    for n, res in results.items():
        mod = importlib.import_module(f"gnc_sym.derivations.problem{n}")
        parts += [f'<a id="problem-{n}"></a>', "", f"## {TITLES[n]}", "",
                  mod.report(res, figs), ""]
        merged.update(res)
    path = out / "report.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    (out / "solution.json").write_text(json.dumps(to_jsonable(merged), indent=1), encoding="utf-8")
    return Path(path)
