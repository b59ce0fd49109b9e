"""Run one module's cosmic-ray session, whole or by seeded sample, on a copy of the tree.

One line, from the top of a checkout (docs/testing.md, "Mutation testing")::

    python tests/mutation/session.py trim                 # every mutant of gnc_sym/trim.py
    python tests/mutation/session.py guidance --sample 40 --seed 0
    python tests/mutation/session.py design --only care_solution_ok,care   # these functions only

What it does, in order:

1. copies the working tree (tracked and untracked files, no .git, no caches) to
   ``/tmp/gnc_sym_mut/<name>/tree``, laid out as the installed package (``gnc_sym/models`` and
   ``gnc_sym/derivations`` are links to ``models/`` and ``derivations/``), so that cosmic-ray's
   in-place mutation never touches the checkout and the tests import the mutated copy
   (``PYTHONPATH`` first);
2. ``cosmic-ray init`` and ``cr-filter-operators`` with the session file
   ``tests/mutation/<name>.toml`` (its operator filter keeps realistic slips);
3. with ``--sample N``: keeps N of the mutants, drawn by ``random.Random(seed).sample`` from the
   list sorted by (line, column, operator, occurrence) -- the same N for the same source, whatever
   cosmic-ray's job ids -- and deletes the others from the session's sqlite;
4. runs the session's whole test selection once under coverage (pytest-cov, one context per
   test) and writes, for every function of the module, the tests that execute it;
5. ``nice -n 15 cosmic-ray exec`` (one worker) with the test command wrapped by ``covered.py``:
   each mutant runs only the tests that execute the function it changed (the whole selection
   for a mutant at module or class level, or in a function no test runs in-process); then every
   survivor is run again with the whole selection, so the outcome is the whole selection's
   (``--all-tests``: the whole selection for every mutant, no coverage run);
6. prints the totals and the diff of every surviving mutant; ``--json`` prints the totals as one
   JSON object instead.

A session resumes where it stopped: run the same line again with ``--resume`` (no new copy, no
new init). After turning survivors into tests, ``--rerun-survivors`` copies the tests again into
the session's tree (the module under test must be unchanged: the mutants' positions refer to it)
and runs only the mutants that survived, with the whole selection. The score is killed / (killed + survived); incompetent mutants (the test command
could not run, e.g. a syntax error) and timeouts are counted apart.
"""
from __future__ import annotations

import argparse
import ast
import json
import re
import shlex
import os
import random
import shutil
import sqlite3
import subprocess
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from covered import WHOLE  # noqa: E402  (printed by the wrapper where it ran the whole selection)

ROOT = Path(__file__).resolve().parents[2]
SESSIONS = ROOT / "tests" / "mutation"
WORK = Path(os.environ.get("GNC_SYM_MUTATION_DIR", "/tmp/gnc_sym_mut"))
IGNORE = shutil.ignore_patterns(".git", "__pycache__", "*.pyc", ".pytest_cache", "_build",
                                "*.egg-info", ".ipynb_checkpoints", "build", "dist", ".hypothesis",
                                ".coverage", ".coverage.*", "htmlcov")


def copy_tree(dest: Path) -> None:
    """Copy the checkout to ``dest`` laid out as the installed package."""
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(ROOT, dest, ignore=IGNORE, symlinks=True)
    for sub in ("models", "derivations"):
        link = dest / "gnc_sym" / sub
        if not link.exists():
            link.symlink_to(Path("..") / sub)


def sample(db: Path, n: int, seed: int) -> int:
    """Keep a seeded sample of ``n`` pending mutants in the session ``db``; return how many."""
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT job_id, start_pos_row, start_pos_col, operator_name, occurrence "
        "FROM mutation_specs WHERE job_id NOT IN (SELECT job_id FROM work_results)").fetchall()
    rows.sort(key=lambda r: (r[1], r[2], r[3], r[4]))
    if n >= len(rows):
        return len(rows)
    keep = {r[0] for r in random.Random(seed).sample(rows, n)}
    drop = [(r[0],) for r in rows if r[0] not in keep]
    con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", drop)
    con.executemany("DELETE FROM work_items WHERE job_id = ?", drop)
    con.commit()
    con.close()
    return n


def only(db: Path, source: str, names: list[str]) -> int:
    """Keep only the mutants inside the named functions (qualified, ``Class.method``, or plain
    names); return how many are left."""
    spans = [f for f in functions(source) if set(_names(f)) & set(names)]
    con = sqlite3.connect(db)
    rows = con.execute("SELECT job_id, start_pos_row FROM mutation_specs").fetchall()
    drop = [(j,) for j, row in rows if not any(f["start"] <= row <= f["end"] for f in spans)]
    con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", drop)
    con.executemany("DELETE FROM work_items WHERE job_id = ?", drop)
    con.commit()
    con.close()
    return len(rows) - len(drop)


def _names(f: dict) -> tuple[str, str]:
    """The two names ``--only`` accepts for a function: qualified (``Class.method``) and plain."""
    return f["name"], f["name"].split(".")[-1]


def functions(source: str) -> list[dict]:
    """Every function of a module's source: its qualified name and span (decorators included)."""
    out = []

    def walk(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + child.name
                if not isinstance(child, ast.ClassDef):
                    start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                    out.append({"name": name, "start": start, "end": child.end_lineno})
                walk(child, name + ".")
            else:
                walk(child, prefix)
    walk(ast.parse(source), "")
    return out


def _selector(context: str) -> str:
    """The tests to keep for a pytest-cov context ``nodeid|phase``: the test itself for its run,
    its whole file for a fixture's setup (a module-scoped fixture is set up once, in the context
    of the first test that asks for it, and its value is read by the others)."""
    node, _, phase = context.rpartition("|")
    return node.split("::")[0] if phase == "setup" else node


def covermap(tree: Path, cfg: dict, base: Path, env: dict) -> Path:
    """Run the session's whole selection once under coverage, one context per test (pytest-cov's
    ``--cov-context=test``), and write ``base/covermap.json``: per function of the module, the
    tests that executed a line of its span. Refuses if the selection fails on the unmutated tree."""
    module = tree / cfg["module-path"]
    pristine = base / "pristine.py"
    shutil.copyfile(module, pristine)
    rc = base / "coveragerc"
    rc.write_text(f"[run]\ninclude =\n    {module}\n    {module.resolve()}\n")
    data = base / "coverage.data"
    data.unlink(missing_ok=True)
    argv = shlex.split(cfg["test-command"]) + [
        "--cov", f"--cov-config={rc}", "--cov-context=test", "--cov-report="]
    done = subprocess.run(["nice", "-n", "15", *argv], cwd=tree, capture_output=True, text=True,
                          env=dict(env, COVERAGE_FILE=str(data)))
    if done.returncode != 0:
        sys.exit(f"{cfg['module-path']}: the session's tests fail on the unmutated tree "
                 f"(exit {done.returncode}):\n{done.stdout[-2000:]}")
    from coverage import CoverageData
    cov = CoverageData(basename=str(data))
    cov.read()
    by_line: dict[int, set[str]] = {}
    for f in cov.measured_files():
        if Path(f).resolve() == module.resolve():
            for line, contexts in (cov.contexts_by_lineno(f) or {}).items():
                by_line.setdefault(line, set()).update(_selector(c) for c in contexts if c)
    funcs = functions(pristine.read_text())
    for fn in funcs:
        fn["tests"] = sorted(set().union(*[by_line.get(n, set())
                                           for n in range(fn["start"], fn["end"] + 1)]))
    out = base / "covermap.json"
    out.write_text(json.dumps({"module": str(module), "pristine": str(pristine),
                               "functions": funcs}, indent=1))
    return out


def fast_config(cfg_path: Path, cfg: dict, tree: Path, cover: Path, base: Path) -> Path:
    """The session file with its test command wrapped by ``covered.py`` (the fast mode)."""
    wrapped = (f"{sys.executable} {tree / 'tests' / 'mutation' / 'covered.py'} {cover} -- "
               + cfg["test-command"])
    text, n = re.subn(r"(?m)^test-command\s*=.*$", lambda _: "test-command = " + json.dumps(wrapped),
                      cfg_path.read_text())
    if n != 1:
        sys.exit(f"{cfg_path.name}: expected one test-command line, found {n}")
    out = base / "fast.toml"
    out.write_text(text)
    return out


def survivors_pending(db: Path, subset_only: bool = False) -> int:
    """Delete the survivors' results (so that ``exec`` runs them again); return how many. With
    ``subset_only``, only those whose tests were a subset (the others already had the whole
    selection)."""
    con = sqlite3.connect(db)
    n = con.execute("DELETE FROM work_results WHERE lower(test_outcome) = 'survived'"
                    + (" AND instr(coalesce(output, ''), ?) = 0" if subset_only else ""),
                    (WHOLE,) if subset_only else ()).rowcount
    con.commit()
    con.close()
    return n


def note_population(db: Path, stage: str) -> int:
    """Record in ``db`` how many mutants the session has at ``stage`` ("filter": after the
    operator filter, the module's population; "only": after ``--only``); return the count."""
    con = sqlite3.connect(db)
    n = con.execute("SELECT count(*) FROM mutation_specs").fetchone()[0]
    con.execute("CREATE TABLE IF NOT EXISTS gnc_population (stage TEXT PRIMARY KEY, n INTEGER)")
    con.execute("INSERT OR REPLACE INTO gnc_population VALUES (?, ?)", (stage, n))
    con.commit()
    con.close()
    return n


def totals(db: Path) -> dict:
    """Counts of the session's outcomes and the survivors' diffs; ``population``: the mutants
    after the filter (and after ``--only``) that a sample was drawn from, where recorded."""
    con = sqlite3.connect(db)
    total = con.execute("SELECT count(*) FROM mutation_specs").fetchone()[0]
    has = con.execute("SELECT count(*) FROM sqlite_master WHERE name = 'gnc_population'").fetchone()[0]
    population = dict(con.execute("SELECT stage, n FROM gnc_population")) if has else {}
    res = con.execute("SELECT r.worker_outcome, r.test_outcome, r.diff, s.start_pos_row "
                      "FROM work_results r JOIN mutation_specs s USING (job_id)").fetchall()
    con.close()
    out = {"mutants": total, "run": len(res), "killed": 0, "survived": 0, "incompetent": 0,
           "timeout": 0, "other": 0}
    survivors = []
    for worker, test, diff, row in res:
        worker, test = (worker or "").lower(), (test or "").lower()
        if worker == "normal" and test == "killed":
            out["killed"] += 1
        elif worker == "normal" and test == "survived":
            out["survived"] += 1
            survivors.append((row, diff))
        elif worker == "normal" and test == "incompetent":
            out["incompetent"] += 1
        elif worker == "timeout":
            out["timeout"] += 1
        else:
            out["other"] += 1
    scored = out["killed"] + out["survived"]
    out["score"] = round(out["killed"] / scored, 4) if scored else None
    if population:
        out["population"] = population
    out["survivors"] = [d for _, d in sorted(survivors)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("name", help="session name: tests/mutation/<name>.toml")
    ap.add_argument("--sample", type=int, default=None, help="run a seeded sample of N mutants")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true", help="continue the last session of NAME")
    ap.add_argument("--rerun-survivors", action="store_true",
                    help="copy the tests again and re-run only the surviving mutants")
    ap.add_argument("--report", action="store_true", help="only print the last session's totals")
    ap.add_argument("--only", default=None, metavar="F[,G...]",
                    help="only the mutants inside these functions (e.g. new code)")
    ap.add_argument("--all-tests", action="store_true",
                    help="run the whole selection for every mutant (no coverage-guided subset)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = SESSIONS / f"{a.name}.toml"
    if not cfg.is_file():
        ap.error(f"name: no session file {cfg.relative_to(ROOT)}")
    if a.sample is not None and a.sample < 1:
        ap.error("--sample: must be a positive number of mutants")
    spec = tomllib.loads(cfg.read_text())["cosmic-ray"]
    module = spec["module-path"]          # the module under test, relative to the checkout
    if a.only:
        defined = functions((ROOT / module).read_text())
        missing = set(a.only.split(",")) - {n for f in defined for n in _names(f)}
        if missing:
            ap.error(f"--only: the module defines no function {', '.join(sorted(missing))}")
    base = WORK / a.name
    tree, db = base / "tree", base / "session.sqlite"
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    pristine = base / "pristine.py"
    if (a.rerun_survivors or a.resume) and pristine.is_file():
        mutated = tree / module
        if mutated.is_file() and mutated.read_bytes() != pristine.read_bytes():
            shutil.copyfile(pristine, mutated)   # a stopped exec left its mutant in place
            print(f"{mutated.name}: restored from {pristine} (a stopped run left a mutant in it)")
    if a.rerun_survivors:
        if not db.is_file():
            ap.error(f"--rerun-survivors: no session of {a.name} under {base}")
        if (ROOT / module).read_bytes() != (tree / module).read_bytes():
            ap.error(f"--rerun-survivors: {module} changed since the session began; start anew")
        shutil.rmtree(tree / "tests")
        shutil.copytree(ROOT / "tests", tree / "tests", ignore=IGNORE)
        survivors_pending(db)
    elif not (a.resume or a.report):
        base.mkdir(parents=True, exist_ok=True)
        copy_tree(tree)
        db.unlink(missing_ok=True)
        run = lambda *c: subprocess.run(c, cwd=tree, env=env, check=True)   # noqa: E731
        run("cosmic-ray", "init", "--force", str(tree / cfg.relative_to(ROOT)), str(db))
        run("cr-filter-operators", str(db), str(tree / cfg.relative_to(ROOT)))
        con = sqlite3.connect(db)   # the filter marks skipped mutants with a result: drop them
        skipped = [r for r in con.execute("SELECT job_id FROM work_results WHERE lower(worker_outcome)"
                                          " = 'skipped'")]
        con.executemany("DELETE FROM work_results WHERE job_id = ?", skipped)
        con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", skipped)
        con.executemany("DELETE FROM work_items WHERE job_id = ?", skipped)
        con.commit()
        con.close()
        note_population(db, "filter")
        if a.only:
            only(db, (tree / module).read_text(), a.only.split(","))
            note_population(db, "only")
        if a.sample is not None:
            sample(db, a.sample, a.seed)
    if not db.is_file():
        ap.error(f"--resume/--report: no session of {a.name} under {base}")
    if not a.report:
        session = str(tree / cfg.relative_to(ROOT))
        execute = lambda config, **more: subprocess.run(   # noqa: E731
            ["nice", "-n", "15", "cosmic-ray", "exec", config, str(db)], cwd=tree,
            env=dict(env, **more), check=True)
        fast = base / "fast.toml"
        if a.all_tests or a.rerun_survivors:
            execute(session)   # the survivors again: the whole selection, as the confirmation
        else:
            if not (a.resume and fast.is_file()):
                fast = fast_config(cfg, spec, tree, covermap(tree, spec, base, env), base)
            execute(str(fast))
            if survivors_pending(db, subset_only=True):   # confirm with the whole selection
                execute(str(fast), GNC_SYM_MUT_ALL="1")
    t = totals(db)
    if a.json:
        print(json.dumps({k: v for k, v in t.items() if k != "survivors"}))
    else:
        for d in t["survivors"]:
            print(d)
        print({k: v for k, v in t.items() if k != "survivors"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
