"""The mutation tool's smoke run (cosmic-ray; docs/testing.md, "Mutation testing").

The full per-module runs are local and slow (minutes to hours on a shared machine); here the
session files are checked against the tree, and one real cosmic-ray session, with the project's
operator filter, runs on a small function copied into a temporary folder (never the checkout:
cosmic-ray mutates files in place) and must kill every mutant it runs.
"""
from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib                                  # Python >= 3.11
except ModuleNotFoundError:                         # 3.10: the backport, if installed
    tomllib = pytest.importorskip("tomli")

pytestmark = pytest.mark.mutation

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = sorted((ROOT / "tests" / "mutation").glob("*.toml"))


def test_every_session_names_an_existing_module_and_existing_tests():
    assert len(SESSIONS) >= 10
    for path in SESSIONS:
        cfg = tomllib.loads(path.read_text())["cosmic-ray"]
        assert (ROOT / cfg["module-path"]).is_file(), path.name
        argv = shlex.split(cfg["test-command"])
        assert argv[0] == "pytest" and "-x" in argv, path.name
        files = [a for a in argv if a.startswith("tests/")]
        assert files and all((ROOT / f).is_file() for f in files), path.name
        assert cfg["distributor"]["name"] == "local"     # one worker
        assert cfg["filters"]["operators-filter"]["exclude-operators"], path.name
    covered = {tomllib.loads(p.read_text())["cosmic-ray"]["module-path"] for p in SESSIONS}
    assert {"gnc_sym/trim.py", "models/mariner.py", "derivations/mariner.py"} <= covered


TOY = '''
def heun_amplification(z):
    """R(z) = 1 + z + z^2/2, the amplification factor of Heun's method (RK2)."""
    return 1 + z + z**2 / 2
'''

CHECK = '''
from fractions import Fraction as F
from toy import heun_amplification as R
# exact values by hand: R(-1/2) = 1 - 1/2 + 1/8 = 5/8, R(1/3) = 25/18, R(-2) = 1
assert R(F(-1, 2)) == F(5, 8), R(F(-1, 2))
assert R(F(1, 3)) == F(25, 18)
assert R(F(-2)) == 1
'''


@pytest.mark.skipif(shutil.which("cosmic-ray") is None, reason="cosmic-ray is not installed")
def test_a_cosmic_ray_session_kills_every_mutant_of_a_small_function(tmp_path):
    (tmp_path / "toy.py").write_text(TOY)
    (tmp_path / "check.py").write_text(CHECK)
    filt = tomllib.loads((ROOT / "tests" / "mutation" / "trim.toml").read_text())
    excl = filt["cosmic-ray"]["filters"]["operators-filter"]["exclude-operators"]
    cfg = tmp_path / "toy.toml"
    cfg.write_text("[cosmic-ray]\nmodule-path = \"toy.py\"\ntimeout = 30.0\nexcluded-modules = []\n"
                   f"test-command = \"{sys.executable} check.py\"\n\n"
                   "[cosmic-ray.distributor]\nname = \"local\"\n\n"
                   "[cosmic-ray.filters.operators-filter]\nexclude-operators = ["
                   + ", ".join(repr(e).replace("'", '"') for e in excl) + "]\n")
    bindir = Path(shutil.which("cosmic-ray")).parent
    db = tmp_path / "toy.sqlite"

    def run(*argv):
        return subprocess.run([str(bindir / argv[0]), *argv[1:]], cwd=tmp_path, text=True,
                              capture_output=True, timeout=120, check=True).stdout

    run("cosmic-ray", "init", str(cfg), str(db))
    run("cr-filter-operators", str(db), str(cfg))
    run("cosmic-ray", "exec", str(cfg), str(db))
    report = run("cr-report", str(db))
    assert (tmp_path / "toy.py").read_text() == TOY        # restored after every mutant
    killed = report.count("test outcome: TestOutcome.KILLED")
    survived = report.count("test outcome: TestOutcome.SURVIVED")
    assert killed >= 10 and survived == 0, report[-2000:]


def _fake_session(path, ids):
    """A cosmic-ray session sqlite with one pending mutant per id (rows 1..n), schema of 8.x."""
    import sqlite3
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE work_items (job_id VARCHAR NOT NULL PRIMARY KEY)")
    con.execute("CREATE TABLE mutation_specs (module_path VARCHAR, operator_name VARCHAR, "
                "operator_args JSON, occurrence INTEGER, start_pos_row INTEGER, start_pos_col "
                "INTEGER, end_pos_row INTEGER, end_pos_col INTEGER, definition_name VARCHAR, "
                "job_id VARCHAR NOT NULL PRIMARY KEY)")
    con.execute("CREATE TABLE work_results (worker_outcome VARCHAR(9), output TEXT, test_outcome "
                "VARCHAR(11), diff TEXT, job_id VARCHAR NOT NULL PRIMARY KEY)")
    for row, jid in enumerate(ids, start=1):
        con.execute("INSERT INTO work_items VALUES (?)", (jid,))
        con.execute("INSERT INTO mutation_specs VALUES ('m.py', 'op', '{}', 0, ?, 0, ?, 1, 'f', ?)",
                    (row, row, jid))
    con.commit()
    return con


def test_the_session_sample_depends_on_the_mutants_positions_not_on_cosmic_rays_job_ids(tmp_path):
    sys.path.insert(0, str(ROOT / "tests" / "mutation"))
    try:
        import session
    finally:
        sys.path.pop(0)
    kept = []
    for k, ids in enumerate([[f"a{i:02d}" for i in range(20)], [f"z{19 - i:02d}" for i in range(20)]]):
        db = tmp_path / f"s{k}.sqlite"
        _fake_session(db, ids).close()
        assert session.sample(db, 7, seed=3) == 7
        con = __import__("sqlite3").connect(db)
        rows = sorted(r[0] for r in con.execute("SELECT start_pos_row FROM mutation_specs"))
        items = con.execute("SELECT count(*) FROM work_items").fetchone()[0]
        assert len(rows) == 7 == items
        kept.append(rows)
    assert kept[0] == kept[1]                               # same lines kept, other job ids
    # a sample at least as large as the session keeps everything
    db = tmp_path / "all.sqlite"
    _fake_session(db, ["x", "y", "w"]).close()
    assert session.sample(db, 5, seed=0) == 3
    # the totals: killed / (killed + survived); timeouts and incompetents counted apart
    con = _fake_session(tmp_path / "t.sqlite", list("abcdef"))
    for jid, w, t in [("a", "NORMAL", "KILLED"), ("b", "NORMAL", "KILLED"), ("c", "NORMAL",
                      "KILLED"), ("d", "NORMAL", "SURVIVED"), ("e", "TIMEOUT", None),
                      ("f", "NORMAL", "INCOMPETENT")]:
        con.execute("INSERT INTO work_results VALUES (?, '', ?, ?, ?)", (w, t, f"diff {jid}", jid))
    con.commit()
    con.close()
    t = session.totals(tmp_path / "t.sqlite")
    assert (t["killed"], t["survived"], t["timeout"], t["incompetent"]) == (3, 1, 1, 1)
    assert t["score"] == 0.75 and t["survivors"] == ["diff d"] and "population" not in t
    # the population a sample was drawn from is kept beside it: 11 after the filter, 7 kept
    db = tmp_path / "pop.sqlite"
    _fake_session(db, [f"p{i}" for i in range(11)]).close()
    assert session.note_population(db, "filter") == 11
    session.sample(db, 7, seed=1)
    t = session.totals(db)
    assert t["mutants"] == 7 and t["population"] == {"filter": 11}


def _load(name):
    sys.path.insert(0, str(ROOT / "tests" / "mutation"))
    try:
        return __import__(name)
    finally:
        sys.path.pop(0)


SOURCE = '''\
X = 1


@decorator(2)
def outer(a):
    b = a + 1

    def inner(c):
        return c * 2
    return inner(b)


class K:
    y = 3

    def method(self):
        return self.y
'''


def test_the_fast_mode_maps_a_changed_line_to_the_tests_of_its_innermost_function(tmp_path):
    session, covered = _load("session"), _load("covered")
    # spans by hand: outer from its decorator (line 4) to line 10, inner 8-9, K.method 16-17
    spans = {f["name"]: (f["start"], f["end"]) for f in session.functions(SOURCE)}
    assert spans == {"outer": (4, 10), "outer.inner": (8, 9), "K.method": (16, 17)}
    before = SOURCE.splitlines()
    after = list(before)
    after[8] = "        return c / 2"                      # line 9 changed, in inner
    assert covered.changed_lines(before, after) == {9}
    assert covered.changed_lines(before, before) == set()
    fns = [dict(name=n, start=s, end=e, tests=t) for (n, (s, e)), t in
           zip(spans.items(), [["t::a", "t::b"], ["t::b"], []])]
    assert covered.innermost(fns, 9)["name"] == "outer.inner"
    assert covered.innermost(fns, 6)["name"] == "outer"
    assert covered.innermost(fns, 14) is None                # class level: acts at import
    cover = {"functions": fns}
    assert covered.tests_for(cover, before, after) == ["t::b"]
    at_import = list(before)
    at_import[0] = "X = 2"
    assert covered.tests_for(cover, before, at_import) is None        # the whole selection
    in_method = list(before)
    in_method[16] = "        return -self.y"
    assert covered.tests_for(cover, before, in_method) is None        # no test runs it
    both = list(after)
    both[5] = "    b = a - 1"
    assert covered.tests_for(cover, before, both) == ["t::a", "t::b"]
    # --only keeps the mutants inside the named functions: rows 1..17 of a fake session
    db = tmp_path / "s.sqlite"
    _fake_session(db, [f"j{i:02d}" for i in range(17)]).close()
    assert session.only(db, SOURCE, ["inner", "K.method"]) == 4       # rows 8, 9, 16, 17
    con = __import__("sqlite3").connect(db)
    assert sorted(r[0] for r in con.execute("SELECT start_pos_row FROM mutation_specs")) == [8, 9, 16, 17]


def test_the_conftest_keeps_only_the_tests_the_fast_mode_names(tmp_path):
    keep = tmp_path / "keep.txt"
    node = "tests/test_mutation_tool.py::test_every_session_names_an_existing_module_and_existing_tests"
    keep.write_text(node + "\n")
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p",
                          "no:cacheprovider", "tests/test_mutation_tool.py"], cwd=ROOT, text=True,
                         capture_output=True, env={**__import__("os").environ,
                                                   "GNC_SYM_MUT_TESTS": str(keep)}, timeout=120)
    listed = [ln for ln in out.stdout.splitlines() if "::" in ln]
    assert listed == [node], out.stdout
    # a file named keeps every test of it; a fixture's setup context selects its file
    keep.write_text("tests/test_mutation_tool.py\n")
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p",
                          "no:cacheprovider", "tests/test_mutation_tool.py", "tests/test_mut_errors.py"],
                         cwd=ROOT, text=True, capture_output=True, timeout=120,
                         env={**__import__("os").environ, "GNC_SYM_MUT_TESTS": str(keep)})
    listed = [ln for ln in out.stdout.splitlines() if "::" in ln]
    assert len(listed) >= 5 and all(ln.startswith("tests/test_mutation_tool.py::") for ln in listed)
    session = _load("session")
    assert session._selector("tests/t.py::test_a[1]|run") == "tests/t.py::test_a[1]"
    assert session._selector("tests/t.py::test_a[1]|setup") == "tests/t.py"


def test_the_fast_mode_stops_a_test_run_that_passes_its_memory_limit():
    covered = _load("covered")
    grow = [sys.executable, "-c", "import time\nx = []\nwhile True:\n    x.append(bytearray(10**7))\n"
            "    time.sleep(0.01)"]
    assert covered.run(grow, limit_mb=200) == 1                  # stopped, counts as killed
    assert covered.run([sys.executable, "-c", "x = bytearray(10**6)"], limit_mb=200) == 0
    assert covered.run([sys.executable, "-c", "raise SystemExit(3)"], limit_mb=200) == 3


def test_resume_puts_back_the_module_a_stopped_run_left_mutated(tmp_path, monkeypatch, capsys):
    session = _load("session")
    monkeypatch.setattr(session, "WORK", tmp_path)
    original = (ROOT / "gnc_sym" / "trim.py").read_text()
    (tmp_path / "trim" / "tree" / "gnc_sym").mkdir(parents=True)
    (tmp_path / "trim" / "pristine.py").write_text(original)
    left = tmp_path / "trim" / "tree" / "gnc_sym" / "trim.py"
    left.write_text(original.replace("def trim(", "def trim_(", 1))       # a mutant left in place
    with pytest.raises(SystemExit):                                    # no session to resume
        session.main(["trim", "--resume"])
    assert left.read_text() == original
    assert "restored" in capsys.readouterr().out


def test_only_survivors_of_a_subset_are_run_again_to_confirm(tmp_path):
    session, covered = _load("session"), _load("covered")
    con = _fake_session(tmp_path / "s.sqlite", list("abc"))
    for jid, out in [("a", covered.WHOLE + "\n...."), ("b", "...."), ("c", None)]:
        con.execute("INSERT INTO work_results VALUES ('NORMAL', ?, 'SURVIVED', '', ?)", (out, jid))
    con.commit()
    con.close()
    assert session.survivors_pending(tmp_path / "s.sqlite", subset_only=True) == 2
    con = __import__("sqlite3").connect(tmp_path / "s.sqlite")
    assert [r[0] for r in con.execute("SELECT job_id FROM work_results")] == ["a"]
    con.close()
    assert session.survivors_pending(tmp_path / "s.sqlite") == 1


def test_the_session_copy_leaves_out_caches_and_coverage_data(tmp_path, monkeypatch):
    """copy_tree: the checkout as the installed package (models and derivations linked under
    gnc_sym), without .git, bytecode, pytest's and coverage's data (a coverage run beside the
    session must not ride along into every session tree)."""
    session = _load("session")
    src = tmp_path / "src"
    for f in ("gnc_sym/a.py", "models/m.py", "derivations/d.py", "tests/test_a.py",
              ".git/HEAD", "gnc_sym/__pycache__/a.pyc", ".coverage", ".coverage.host.1",
              "htmlcov/index.html", ".pytest_cache/x"):
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        (src / f).write_text("x")
    monkeypatch.setattr(session, "ROOT", src)
    dest = tmp_path / "tree"
    session.copy_tree(dest)
    files = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert files == ["derivations/d.py", "gnc_sym/a.py", "models/m.py", "tests/test_a.py"]
    assert (dest / "gnc_sym" / "models").is_symlink() and (dest / "gnc_sym/models/m.py").is_file()
    assert (dest / "gnc_sym/derivations/d.py").is_file()
