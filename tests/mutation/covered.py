"""cosmic-ray's test command in the fast mode of ``session.py``: only the tests that run the mutant.

``python covered.py MAP -- pytest -x -q ... tests/...`` (written into the session's derived
config by ``session.py``; not meant to be typed). ``MAP`` is the JSON that ``session.py`` wrote
after one coverage run of the session's whole test selection (pytest-cov, one context per test):
for every function of the module, its lines and the tests that executed one of them.

For the mutant in place, the changed lines are found by comparing the module with its pristine
copy (cosmic-ray rewrites the file through parso, which keeps every other byte); each changed line
is looked up in the innermost function that contains it, and the selection's pytest command runs
with only those tests kept (``GNC_SYM_MUT_TESTS``: tests/conftest.py deselects the others; a
test file named there keeps all its tests, for a function a fixture's setup runs). A
mutant outside every function (module or class level: it acts at import), in a function that no
test of the selection runs in-process, or one that pytest cannot select (exit 4 or 5) gets the
whole selection, as does every mutant when ``GNC_SYM_MUT_ALL`` is set (``session.py`` sets it to
confirm each survivor with the whole selection). A test outside the subset can therefore only turn
a survivor into a kill, which the confirmation does; a kill by the subset is a kill by a test of
the selection.
"""
from __future__ import annotations

import difflib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def changed_lines(before: list[str], after: list[str]) -> set[int]:
    """The 1-based lines of ``before`` that differ in ``after`` (an insertion: the lines beside it)."""
    out: set[int] = set()
    for tag, i1, i2, _, _ in difflib.SequenceMatcher(None, before, after, autojunk=False).get_opcodes():
        if tag in ("replace", "delete"):
            out.update(range(i1 + 1, i2 + 1))
        elif tag == "insert":
            out.update(n for n in (i1, i1 + 1) if 1 <= n <= len(before))
    return out


def innermost(functions: list[dict], line: int) -> dict | None:
    """The function of smallest span (``start`` to ``end``, decorators included) holding ``line``."""
    holding = [f for f in functions if f["start"] <= line <= f["end"]]
    return min(holding, key=lambda f: f["end"] - f["start"]) if holding else None


def tests_for(cover: dict, before: list[str], after: list[str]) -> list[str] | None:
    """The tests to run for the mutant, or None for the whole selection."""
    lines = changed_lines(before, after)
    if not lines:
        return None
    tests: set[str] = set()
    for line in lines:
        f = innermost(cover["functions"], line)
        if f is None or not f["tests"]:
            return None
        tests.update(f["tests"])
    return sorted(tests)


WHOLE = "covered.py: the whole selection ran"
MEM_MB = float(os.environ.get("GNC_SYM_MUT_MEM_MB", "6000"))


def rss_mb(pid: int) -> float:
    """Resident memory of a process, MB (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run(command: list[str], env: dict | None = None, limit_mb: float = MEM_MB) -> int:
    """Run the test command; stop it (exit 1: the mutant is killed) when its resident memory
    passes ``limit_mb`` (``GNC_SYM_MUT_MEM_MB``, 6000 by default): a mutant that grows a list
    without end would otherwise take the shared machine's memory. Resident memory, not an address
    space limit, which AddressSanitizer's tests could not live with."""
    proc = subprocess.Popen(command, env=env)   # in cosmic-ray's process group: its timeout kills it
    while True:
        try:
            return proc.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            if rss_mb(proc.pid) > limit_mb:
                proc.kill()
                proc.wait()
                print(f"covered.py: the tests passed {limit_mb:.0f} MB of resident memory; "
                      "stopped (the mutant counts as killed)", file=sys.stderr)
                return 1


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[1] != "--":
        print("usage: covered.py MAP -- TEST-COMMAND...", file=sys.stderr)
        return 2
    cover = json.loads(Path(argv[0]).read_text())
    command = argv[2:]
    def whole() -> int:
        print(WHOLE, flush=True)   # session.py does not run this mutant again to confirm it
        return run(command)
    if os.environ.get("GNC_SYM_MUT_ALL"):
        return run(command)
    before = Path(cover["pristine"]).read_text().splitlines()
    after = Path(cover["module"]).read_text().splitlines()
    tests = tests_for(cover, before, after)
    if tests is None:
        return whole()
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        fh.write("\n".join(tests) + "\n")
    try:
        rc = run(command, env=dict(os.environ, GNC_SYM_MUT_TESTS=fh.name))
    finally:
        os.unlink(fh.name)
    return whole() if rc in (4, 5) else rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
