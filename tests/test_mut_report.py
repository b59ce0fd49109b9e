"""gnc_sym.report: the report's files on disk, rendered from stand-in problem modules (cheap).

The stand-ins are modules put in ``sys.modules`` as ``gnc_sym.derivations.problem9N`` with a
``TITLE`` (or none), ``report(result, fig_dir)`` and ``text(result)``; each section appends
"<problem> <pid>" to a log, so the tests see which process rendered it and how often. The
expected report text and JSON are written out by hand here.
"""
import json
import os
import sys
import types

import pytest

from gnc_sym import report
from gnc_sym.errors import GncError
from gnc_sym.io import Result

PREFIX = "gnc_sym.derivations.problem"


def _render(n, result, figs):
    with open(result.data["log"], "a") as fh:
        fh.write(f"{n} {os.getpid()}\n")
    (figs / f"p{n}.png").write_bytes(b"png" + n.encode())
    return result.data.get("md", f"Section {n} text.")


@pytest.fixture
def problems(monkeypatch):
    """Install stand-in problems 91 (titled), 92 (untitled), 93 and 94 (titled)."""
    for n, title in (("91", "Ninety-one: a ship"), ("92", None), ("93", "Ninety-three"),
                     ("94", "Ninety-four")):
        mod = types.ModuleType(PREFIX + n)
        if title:
            mod.TITLE = title
        mod.report = lambda result, figs, n=n: _render(n, result, figs)
        mod.text = lambda result, n=n: f"text {n}"
        monkeypatch.setitem(sys.modules, PREFIX + n, mod)
    return sys.modules


def results(tmp_path, names=("91", "92"), md=None):
    md = md or {}
    log = tmp_path / "render.log"
    return {n: Result({f"{n}a": float(n) + 0.5}, data={"log": str(log),
                                                        **({"md": md[n]} if n in md else {})})
            for n in names}


def log(tmp_path):
    path = tmp_path / "render.log"
    return [tuple(line.split()) for line in path.read_text().splitlines()] if path.exists() else []


def test_title_from_the_module_or_problem_n(problems):
    assert report.title("91") == "Ninety-one: a ship"
    assert report.title("92") == "Problem 92"


def test_presentation_module_falls_back_only_when_the_report_module_is_missing(problems,
                                                                             monkeypatch):
    assert report.presentation_module("91") is problems[PREFIX + "91"]
    own = types.ModuleType(PREFIX + "93_report")
    monkeypatch.setitem(sys.modules, PREFIX + "93_report", own)
    assert report.presentation_module("93") is own
    real = report.importlib.import_module

    for missing in ("aaa_dependency", "zzz_dependency"):   # names sorting before and after
        def fake(name, package=None, missing=missing):
            if name == PREFIX + "94_report":   # the report module exists but lacks a dependency
                raise ModuleNotFoundError(f"No module named '{missing}'", name=missing)
            return real(name, package)

        monkeypatch.setattr(report.importlib, "import_module", fake)
        with pytest.raises(ModuleNotFoundError) as e:
            report.presentation_module("94")
        assert e.value.name == missing


@pytest.mark.parametrize("env,cpus,platform,n,want", [
    (None, 8, "linux", 4, 2), (None, 1, "linux", 4, 1), (None, None, "linux", 4, 1),
    (None, 8, "linux", 1, 1), ("3", 1, "linux", 4, 3), ("3", 8, "linux", 2, 2),
    ("0", 8, "linux", 4, 1), ("two", 8, "linux", 4, 2), (" 1 ", 8, "linux", 4, 1),
    (None, 8, "darwin", 4, 1), ("2", 8, "win32", 4, 1)])
def test_workers(env, cpus, platform, n, want, monkeypatch):
    if env is None:
        monkeypatch.delenv("GNC_SYM_REPORT_JOBS", raising=False)
    else:
        monkeypatch.setenv("GNC_SYM_REPORT_JOBS", env)
    monkeypatch.setattr(report.os, "cpu_count", lambda: cpus)
    monkeypatch.setattr(report.sys, "platform", platform)
    assert report._workers(n) == want


EXPECTED_MD = """# gnc_sym — the exam solved from the models

Every number below is computed by gnc_sym from the models (CasADi expressions written once); \
where the printed solution differs from the exact result both are shown with the ERRATA item \
that explains the difference.

> ERRATA n refers to entry n of the errata of the exam's printed solution: `docs/errata.md` in \
the gnc_sym source (the Errata page of its documentation site), which says for each what is \
printed, what is right, why, and the test that shows it.

Contents: [Ninety-one: a ship](#problem-91), [Problem 92](#problem-92)

<a id="problem-91"></a>

## Ninety-one: a ship

Section 91 text.

<a id="problem-92"></a>

## Problem 92

Section 92 text.
"""


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_report_files_and_each_section_rendered_once(jobs, problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", jobs)
    out = tmp_path / "rep"
    path = report.write_report(out, results(tmp_path))
    assert path == out / "report.md"
    assert path.read_text(encoding="utf-8") == EXPECTED_MD
    # the manifest: every answer, merged, indented by one space
    assert (out / "solution.json").read_text() == '{\n "91a": 91.5,\n "92a": 92.5\n}'
    assert sorted(p.name for p in out.iterdir()) == ["figures", "report.md", "solution.json"]
    assert (out / "figures" / "p92.png").read_bytes() == b"png92"
    rendered = log(tmp_path)
    assert sorted(n for n, _ in rendered) == ["91", "92"]           # once each
    pids = {pid for _, pid in rendered}
    if jobs == "1":
        assert pids == {str(os.getpid())}
    else:                                                            # in the forked workers only
        assert str(os.getpid()) not in pids
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".rep")]   # no staging left


def test_sections_without_data_are_rendered_in_this_process(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    res = results(tmp_path)
    res["93"] = Result({"93a": 1.0})          # no data: may simulate again, so no fork
    problems[PREFIX + "93"].report = lambda result, figs: _render(
        "93", Result(data={"log": str(tmp_path / "render.log")}), figs)
    sections = report._sections(res, tmp_path)
    assert sections == {"91": "Section 91 text.", "92": "Section 92 text.",
                        "93": "Section 93 text."}
    assert {pid for _, pid in log(tmp_path)} == {str(os.getpid())}


def test_an_empty_section_from_a_worker_is_kept_not_rendered_again(problems, tmp_path,
                                                                   monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    sections = report._sections(results(tmp_path, md={"91": ""}), tmp_path)
    assert sections == {"91": "", "92": "Section 92 text."}
    assert sorted(n for n, _ in log(tmp_path)) == ["91", "92"]


def test_a_section_failing_in_a_worker_is_rendered_again_here(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    parent = os.getpid()

    def fragile(result, figs):
        if os.getpid() != parent:
            raise RuntimeError("needs the parent's state")
        return _render("92", result, figs)

    problems[PREFIX + "92"].report = fragile
    sections = report._sections(results(tmp_path), tmp_path)
    assert sections == {"91": "Section 91 text.", "92": "Section 92 text."}
    assert ("92", str(parent)) in log(tmp_path)


def test_heaviest_sections_are_handed_out_first(problems, tmp_path, monkeypatch):
    """Problems 1, 3, 2 first (in that order), then the others in input order."""
    import multiprocessing

    seen = []

    class Pool:
        def __init__(self, n, initializer=None):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def map(self, fn, items, chunksize=None):
            seen.append(list(items))
            return [(True, n) for n in items]

    monkeypatch.setattr(multiprocessing, "get_context", lambda kind: types.SimpleNamespace(Pool=Pool))
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    res = {n: Result(data={"x": 1}) for n in ("4", "2", "3", "1", "5")}
    assert report._sections(res, tmp_path) == {n: n for n in res}
    assert seen == [["1", "3", "2", "4", "5"]]


def test_refuses_a_non_empty_folder_unless_forced(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "1")
    out = tmp_path / "rep"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    with pytest.raises(GncError, match="not empty"):
        report.write_report(out, results(tmp_path))
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"] and not log(tmp_path)
    report.write_report(out, results(tmp_path), force=True)   # no old manifest to remove
    assert (out / "mine.txt").read_text() == "keep me"
    assert json.loads((out / "solution.json").read_text()) == {"91a": 91.5, "92a": 92.5}


def test_a_failing_section_leaves_no_folder(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "1")

    def broken(result, figs):
        raise ValueError("section broke")

    problems[PREFIX + "92"].report = broken
    with pytest.raises(ValueError, match="section broke"):
        report.write_report(tmp_path / "rep", results(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["render.log"]


def test_the_old_manifest_goes_before_the_new_files_move_in(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "1")
    out = tmp_path / "rep"
    report.write_report(out, results(tmp_path))

    def crash(src, dest, last=()):
        raise OSError("disk full")

    monkeypatch.setattr(report, "replace_tree", crash)
    with pytest.raises(OSError):
        report.write_report(out, results(tmp_path, names=("93",)), force=True)
    assert not (out / "solution.json").exists()     # the half-replaced folder is not vouched for
    assert (out / "report.md").exists()


def test_three_workers_when_asked_for(problems, tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "3")
    res = results(tmp_path, names=("91", "92", "93"))
    assert report._sections(res, tmp_path) == {n: f"Section {n} text." for n in res}
    assert str(os.getpid()) not in {pid for _, pid in log(tmp_path)}


def test_sections_are_handed_out_one_at_a_time(problems, tmp_path, monkeypatch):
    """Problem 1 (handed out first) waits for 3 and 2: done only if another worker takes both
    while it waits, i.e. the sections are handed out one by one (not two to a worker)."""
    import time

    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    for n in ("1", "2", "3"):
        monkeypatch.setitem(sys.modules, PREFIX + n, types.ModuleType(PREFIX + n))
        monkeypatch.setitem(sys.modules, PREFIX + n + "_report", sys.modules[PREFIX + n])
        sys.modules[PREFIX + n].report = lambda result, figs, n=n: _render(n, result, figs)

    def first(result, figs):
        deadline = time.monotonic() + 5.0      # a guard against waiting forever, not a timing
        while not ((figs / "p3.png").exists() and (figs / "p2.png").exists()):
            if time.monotonic() > deadline:
                raise TimeoutError("sections 3 and 2 were not rendered meanwhile")
            time.sleep(0.01)
        return _render("1", result, figs)

    sys.modules[PREFIX + "1"].report = first
    figs = tmp_path / "figs"
    figs.mkdir()
    res = results(tmp_path, names=("2", "3", "1"))
    assert report._sections(res, figs) == {n: f"Section {n} text." for n in ("2", "3", "1")}
    rendered = log(tmp_path)
    assert sorted(n for n, _ in rendered) == ["1", "2", "3"]
    assert str(os.getpid()) not in {pid for _, pid in rendered}


def test_the_pool_is_forked_with_sigint_blocked_and_its_workers_ignore_it(problems, tmp_path,
                                                                       monkeypatch):
    """A Ctrl-C that reaches a worker between its fork and its initializer must not interrupt it
    (it printed a ForkPoolWorker traceback): the pool is made with SIGINT blocked, the parent's
    mask is given back after, and the initializer ignores SIGINT and unblocks it."""
    import multiprocessing
    import os
    import signal

    masks = []

    class Pool:
        def __init__(self, n, initializer=None):
            masks.append(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def map(self, fn, items, chunksize=None):
            return [(True, n) for n in items]

    monkeypatch.setattr(multiprocessing, "get_context", lambda kind: types.SimpleNamespace(Pool=Pool))
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "2")
    before = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    report._sections({n: Result(data={"x": 1}) for n in ("1", "2")}, tmp_path)
    assert masks == [True]
    assert signal.pthread_sigmask(signal.SIG_BLOCK, set()) == before
    # the initializer, in a forked child born with SIGINT blocked and one pending
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:   # pragma: no cover - the child
        try:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            os.kill(os.getpid(), signal.SIGINT)            # pending while blocked
            report._ignore_sigint()                        # discarded here, not raised
            ok = (signal.getsignal(signal.SIGINT) == signal.SIG_IGN
                  and signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set()))
            os.write(w, b"1" if ok else b"0")
        finally:
            os._exit(0)
    os.close(w)
    got = os.read(r, 1)
    os.close(r)
    os.waitpid(pid, 0)
    assert got == b"1"
