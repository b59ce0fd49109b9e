"""Run one module's cosmic-ray session, whole or by seeded sample, on a copy of the tree.

One line, from the top of a checkout (docs/testing.md, "Mutation testing")::

    python tests/mutation/session.py trim                 # every mutant of gnc_sym/trim.py
    python tests/mutation/session.py guidance --sample 40 --seed 0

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
4. ``nice -n 15 cosmic-ray exec`` (one worker), then prints the totals and the diff of every
   surviving mutant; ``--json`` prints the totals as one JSON object instead.

A session resumes where it stopped: run the same line again with ``--resume`` (no new copy, no
new init). After turning survivors into tests, ``--rerun-survivors`` copies the tests again into
the session's tree (the module under test must be unchanged: the mutants' positions refer to it)
and runs only the mutants that survived. The score is killed / (killed + survived); incompetent mutants (the test command
could not run, e.g. a syntax error) and timeouts are counted apart.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import sqlite3
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SESSIONS = ROOT / "tests" / "mutation"
WORK = Path(os.environ.get("GNC_SYM_MUTATION_DIR", "/tmp/gnc_sym_mut"))
IGNORE = shutil.ignore_patterns(".git", "__pycache__", "*.pyc", ".pytest_cache", "_build",
                                "*.egg-info", ".ipynb_checkpoints", "build", "dist", ".hypothesis")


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


def totals(db: Path) -> dict:
    """Counts of the session's outcomes and the survivors' diffs."""
    con = sqlite3.connect(db)
    total = con.execute("SELECT count(*) FROM mutation_specs").fetchone()[0]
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
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = SESSIONS / f"{a.name}.toml"
    if not cfg.is_file():
        ap.error(f"name: no session file {cfg.relative_to(ROOT)}")
    if a.sample is not None and a.sample < 1:
        ap.error("--sample: must be a positive number of mutants")
    base = WORK / a.name
    tree, db = base / "tree", base / "session.sqlite"
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if a.rerun_survivors:
        if not db.is_file():
            ap.error(f"--rerun-survivors: no session of {a.name} under {base}")
        module = tomllib.loads(cfg.read_text())["cosmic-ray"]["module-path"]
        if (ROOT / module).read_bytes() != (tree / module).read_bytes():
            ap.error(f"--rerun-survivors: {module} changed since the session began; start anew")
        shutil.rmtree(tree / "tests")
        shutil.copytree(ROOT / "tests", tree / "tests", ignore=IGNORE)
        con = sqlite3.connect(db)
        con.execute("DELETE FROM work_results WHERE lower(test_outcome) = 'survived'")
        con.commit()
        con.close()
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
        if a.sample is not None:
            sample(db, a.sample, a.seed)
    if not db.is_file():
        ap.error(f"--resume/--report: no session of {a.name} under {base}")
    if not a.report:
        subprocess.run(["nice", "-n", "15", "cosmic-ray", "exec",
                        str(tree / cfg.relative_to(ROOT)), str(db)], cwd=tree, env=env, check=True)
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
