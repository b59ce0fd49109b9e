"""The exam report: one Markdown file with LaTeX and PNG figures answering every sub-question.

Each derivation module contributes a section through its ``report(result, fig_dir)`` function
(see ``docs/PROTOCOL.md``); this module only assembles them. The sections draw their figures from
``result.data`` (:class:`gnc_sym.io.Result`), so nothing is simulated twice; rendering the PNGs is
most of what is left, and the sections are rendered in two forked processes where the platform
forks (Linux) and there are two cores (``GNC_SYM_REPORT_JOBS=1`` forces one process).
"""
from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

from .io import prepare_out_dir, replace_tree, staging_dir, to_jsonable

def title(n):
    """Section title of problem ``n``: the derivation module's ``TITLE`` (the engine names no vehicle)."""
    mod = importlib.import_module(f"gnc_sym.derivations.problem{n}")
    return getattr(mod, "TITLE", None) or f"Problem {n}"

#: Where "ERRATA n" of the report is explained: the numbered entries of the repository's
#: ``docs/errata.md`` (the documentation site's "Errata" page).
ERRATA_NOTE = ("ERRATA n refers to entry n of the errata of the exam's printed solution: "
               "`docs/errata.md` in the gnc_sym source (the Errata page of its documentation "
               "site), which says for each what is printed, what is right, why, and the test "
               "that shows it.")

_JOBS = None   # (results, fig_dir) inherited by the forked workers of _sections


def presentation_module(n):
    """Where problem ``n``'s ``text`` and ``report`` live: ``gnc_sym.derivations.problem<n>_report``
    when the problem keeps its presentation apart from its derivation (docs/PROTOCOL.md), else
    the derivation module itself."""
    try:
        return importlib.import_module(f"gnc_sym.derivations.problem{n}_report")
    except ModuleNotFoundError as e:
        if e.name != f"gnc_sym.derivations.problem{n}_report":
            raise
        return importlib.import_module(f"gnc_sym.derivations.problem{n}")


def _section(n, results, figs):
    return presentation_module(n).report(results[n], figs)


def _section_job(n):
    """Worker: one section from the inherited _JOBS; (True, markdown) or (False, None)."""
    try:
        return True, _section(n, *_JOBS)
    except Exception:  # noqa: BLE001 - the parent renders it again and raises the real error
        return False, None


def _ignore_sigint():
    """Pool initializer: a Ctrl-C reaches the whole process group; the parent handles it (and
    ends the pool), so a worker neither dies with a traceback nor prints one. The worker is
    forked with SIGINT blocked (:func:`_sections`), so a Ctrl-C between its fork and this line
    stays pending and is then discarded by the ignore, instead of interrupting its start."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _workers(n_sections):
    env = os.environ.get("GNC_SYM_REPORT_JOBS")
    jobs = int(env) if env and env.strip().isdigit() else min(2, os.cpu_count() or 1)
    if not sys.platform.startswith("linux"):
        return 1   # fork is the only start method that inherits the results without pickling
    return max(1, min(jobs, n_sections))


def _sections(results, figs):
    """Markdown of every problem's section (figures written into ``figs``), in input order.

    With two workers the sections are rendered by a fork ``multiprocessing`` pool that inherits
    ``results`` (no pickling of the arrays); the heaviest sections go first. Only results that
    carry their ``data`` are rendered in workers (nothing is simulated there). A section that
    fails in a worker is rendered again here, so its error is raised in this process as usual.
    """
    global _JOBS
    names = list(results)
    workers = _workers(len(names))
    if any(not getattr(r, "data", None) for r in results.values()):
        # a section without its arrays simulates again, possibly with OpenMP, which a forked
        # child of a process that already ran OpenMP must not do (GNU libgomp): render here
        workers = 1
    if workers < 2:
        return {n: _section(n, results, figs) for n in names}
    import multiprocessing
    import signal
    import warnings

    import matplotlib.backends.backend_agg  # noqa: F401  (imported once, inherited by the workers)
    import matplotlib.figure  # noqa: F401

    order = sorted(names, key=lambda n: {"1": 0, "3": 1, "2": 2}.get(n, 3))
    sys.stdout.flush()
    sys.stderr.flush()   # a worker flushes its inherited copy of any buffered output on exit
    _JOBS = (results, figs)
    try:
        with warnings.catch_warnings():   # Python >= 3.12 warns of fork with threads (OpenMP's)
            warnings.simplefilter("ignore", DeprecationWarning)
            # forked with SIGINT blocked: the workers (and the pool's threads, which fork any
            # replacement worker) inherit the mask, and a Ctrl-C meanwhile waits for the parent
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                pool = multiprocessing.get_context("fork").Pool(workers, initializer=_ignore_sigint)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            with pool:
                done = dict(zip(order, pool.map(_section_job, order, chunksize=1)))
    finally:
        _JOBS = None
    return {n: done[n][1] if done[n][0] else _section(n, results, figs) for n in names}


def write_report(out_dir, results, force=False):
    """Write ``report.md``, ``figures/*.png`` and ``solution.json`` into ``out_dir``, all or nothing.

    ``results`` maps a problem number ("1".."4") to the dict its ``solve`` returned (a
    :class:`gnc_sym.io.Result`, whose ``data`` the figures are drawn from). Refuses a non-empty
    folder unless ``force`` (decided before anything is rendered). Everything is rendered into a
    hidden staging folder beside ``out_dir`` and then moved in (:func:`gnc_sym.io.replace_tree`),
    the manifest ``solution.json`` last: a folder without it is incomplete. Returns the path of
    ``report.md``.
    """
    import matplotlib

    matplotlib.use("Agg")
    out = prepare_out_dir(out_dir, force=force, create=False)
    with staging_dir(out) as stage:
        figs = stage / "figures"
        figs.mkdir()
        parts = ["# gnc_sym — the exam solved from the models", "",
                 "Every number below is computed by gnc_sym from the models (CasADi expressions "
                 "written once); where the printed solution differs from the exact result both "
                 "are shown with the ERRATA item that explains the difference.", "",
                 f"> {ERRATA_NOTE}", ""]
        parts.append("Contents: " + ", ".join(f"[{title(n)}](#problem-{n})" for n in results))
        parts.append("")
        sections = _sections(results, figs)
        merged = {}
        for n, res in results.items():
            parts += [f'<a id="problem-{n}"></a>', "", f"## {title(n)}", "", sections[n], ""]
            merged.update(res)
        (stage / "report.md").write_text("\n".join(parts), encoding="utf-8")
        (stage / "solution.json").write_text(
            json.dumps(to_jsonable(merged), indent=1, allow_nan=False), encoding="utf-8")
        if out.is_dir():   # an old manifest must not vouch for a half-replaced folder
            (out / "solution.json").unlink(missing_ok=True)
        replace_tree(stage, out, last=("solution.json",))
    return Path(out / "report.md")
