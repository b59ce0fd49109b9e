"""gnc_sym.cli in-process: what a user sees (exit status, the one-line message, stdout, files).

Every call is ``cli.main([...])`` in this process (no console script started), but for the fast
exit of ``console_main`` (``os._exit`` would end pytest): a small Python per case, with ``main``
replaced, that reports the interpreter's teardown from a ``__del__``. The commands run
against stand-in derivation modules written to two temporary folders that replace
``gnc_sym.derivations.__path__`` for the test: problems 7, 8 and 10, scenario registries
declared as literal dicts, as a call, annotated, in a package, and a ``cli_zz`` plug-in with
commands that print, warn, write on file descriptor 2, refuse and fail. Expected texts, JSON and
numbers are written out by hand (DESIGN.md "Contract": exit 2 and one line for a refusal, one
JSON object on stdout).
"""
import importlib
import io
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import types
import warnings

import pytest

import gnc_sym.derivations as derivations
from gnc_sym import cli, progress
from gnc_sym.errors import ParameterError

pytestmark = pytest.mark.filterwarnings("ignore:careful now:UserWarning")

PKG = "gnc_sym.derivations."

FILES_A = {
    "problem7.py": '''
        from gnc_sym.io import Result
        from gnc_sym.errors import ParameterError
        TITLE = "Seven"
        PARAMS = {"T": 22.0, "K": 0.1}
        MATRIX_PARAMS = {"M": "[[1]]"}
        ALIASES = {"T_old": "T"}
        CALLS = []
        def solve(p):
            CALLS.append(dict(p))
            if p.get("T", 22.0) > 100:
                raise ParameterError("T", "must be <= 100", p["T"])
            T = p.get("T", p.get("T_old", 22.0))
            return Result({"7a": {"twice_T": 2 * T}, "params": {"T": T, "K": p.get("K", 0.1)}},
                          data={"x": 1})
        def text(res):
            return f"7a: twice T = {res['7a']['twice_T']}"
        def report(res, figs):
            return "Problem seven."
    ''',
    "problem8.py": '''
        from gnc_sym.io import Result
        PARAMS = {"K": 1.0, "U": 5.0}
        CALLS = []
        def solve(p):
            CALLS.append(dict(p))
            return Result({"8a": p.get("U", 5.0) + 1, "params": {"U": p.get("U", 5.0),
                                                                "K": p.get("K", 1.0)}},
                          data={"x": 1})
        def text(res):
            return f"8a: {res['8a']}"
        def report(res, figs):
            return "Problem eight."
    ''',
    "problem7_notes.py": "# not a problem: its name has more than digits\n",
    "problemx.py": "PARAMS = {}\n",
    "zz_scen.py": '''
        from gnc_sym.errors import ParameterError
        LOG = []

        class Toy:
            bytes_per_step = 1024
            def __init__(self, name, bench=True):
                self.name = name
                if bench:
                    self.bench = self._bench
            def simulate(self, steps, out, plots, force, params):
                LOG.append(("simulate", self.name, steps, out, plots, force, params))
                return {"final": [1.5, 2.0], "steps": steps}
            def _bench(self, steps):
                LOG.append(("bench", self.name, steps))
                return {"steps": steps, "ns_per_step": {"generated_c": 3.0}}

        class Worded(Toy):
            text_params = ("gust",)
            max_steps = 50
            max_steps_why = "the gust table has 50 rows"
            def text(self, summary):
                return f"worded: {summary['final'][0]} after {summary['steps']} steps"

        class NoSteps(Toy):
            steps_apply = False

        SCENARIOS = {
            "toy": Toy("toy"),

            "worded": Worded("worded"),
            "nosteps": NoSteps("nosteps", bench=False),
        }
        CODEGEN = {"toy-c": lambda out, force: [f"{out}/toy.c", f"{out}/toy.h"] if not force
                   else [f"{out}/forced.c"]}
    ''',
    "zz_call.py": '''
        from gnc_sym.derivations.zz_scen import Toy
        SCENARIOS = dict(called=Toy("called"))
    ''',
    "zz_ann.py": '''
        from gnc_sym.derivations.zz_scen import Toy
        SCENARIOS: dict = {"annotated": Toy("annotated", bench=False)}
    ''',
    "zz_ghost.py": '''
        SCENARIOS = {"ghost": None}
        del SCENARIOS["ghost"]
    ''',
    "zz_cut.py": '''
        from gnc_sym.derivations.zz_scen import Toy
        SCENARIOS = {
        "cut": Toy("cut", bench=False)}
    ''',
    "zz_none.py": '''
        raise ImportError("a module without a registry is never imported")
        X = 1  # SCENARIOS = {"fake": 1} is not at the start of a line
    ''',
}

FILES_B = {
    "problem10.py": '''
        from gnc_sym.io import Result
        PARAMS = {}
        CALLS = []
        def solve(p):
            CALLS.append(dict(p))
            return Result({"10a": "YES", "x_note": "a key after 'params' in order",
                           "params": {}}, data={"x": 1})
        def text(res):
            return "10a: YES"
        def report(res, figs):
            return "Problem ten."
    ''',
    "zz_later.py": '''
        from gnc_sym.derivations.zz_scen import Toy
        SCENARIOS = {"toy": Toy("shadowed"), "later": Toy("later")}
    ''',
    "zz_pkg/__init__.py": '''
        from gnc_sym.derivations.zz_scen import Toy
        SCENARIOS = {"packaged": Toy("packaged", bench=False)}
    ''',
    "cli_zz.py": '''
        import os
        import sys
        import warnings
        from gnc_sym.cli import Command, print_json
        from gnc_sym.errors import OutputExistsError, ParameterError

        def args(p):
            p.add_argument("--n", type=int, default=3)
            p.add_argument("--fail", default="")
            p.add_argument("--quiet", action="store_true")

        def run(a):
            os.write(2, b"C-level notice\\n")
            print("python notice", file=sys.stderr)
            warnings.warn("careful now", UserWarning)
            if a.fail == "param":
                raise ParameterError("n", "must be >= 0", a.n)
            if a.fail == "exists":
                raise OutputExistsError("output folder 'd' is not empty; pass force=True to "
                                        "write into it")
            if a.fail == "multi":
                raise ParameterError("n", "first rule\\n\\n   second rule  ")
            if a.fail == "crash":
                raise RuntimeError("broke here\\nand there")
            if a.fail == "long":
                raise RuntimeError("x" * 400)
            if a.fail == "file":
                raise FileNotFoundError(2, "No such file or directory", "/no/such/dir/x.csv")
            if a.fail == "os":
                raise OSError("plain failure")
            if a.fail == "ctrl-c":
                raise KeyboardInterrupt
            if a.fail == "pipe":
                raise BrokenPipeError
            if a.fail.startswith("exit"):     # the command's own sys.exit(code)
                raise SystemExit({"exit": 5, "exit-none": None, "exit-zero": 0,
                                  "exit-text": "stopped\\n here"}[a.fail])
            if a.fail == "bar":
                from gnc_sym import progress
                progress._STREAM.write("BAR 1/2\\n")     # what tqdm writes while it runs
                raise ParameterError("n", "must be >= 0", a.n)
            print_json({"zz": {"n": a.n}})
            return 0 if a.n >= 0 else 3

        COMMANDS = {"zz-echo": Command("echo n as JSON", args, run),
                    "zz-bare": Command("no quiet flag", lambda p: None, lambda a: 0)}
    ''',
}


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    out = []
    for name, files in (("a", FILES_A), ("b", FILES_B)):
        d = tmp_path_factory.mktemp(f"derivations_{name}")
        for rel, text in files.items():
            (d / rel).parent.mkdir(exist_ok=True)
            (d / rel).write_text(textwrap.dedent(text))
        out.append(str(d))
    importlib.invalidate_caches()
    return out


FAKE = ("problem7", "problem8", "problem10", "problem7_notes", "problemx", "zz_scen", "zz_call",
        "zz_ann", "zz_ghost", "zz_cut", "zz_none", "zz_later", "zz_pkg", "cli_zz")


@pytest.fixture
def fake(dirs, monkeypatch):
    """The stand-in derivations (fresh imports), bars allowed, quiet restored after."""
    def forget():
        for m in FAKE:
            sys.modules.pop(PKG + m, None)

    forget()
    monkeypatch.setattr(derivations, "__path__", list(dirs))
    monkeypatch.setattr(cli, "PROBLEMS", ("7", "8", "10"))
    monkeypatch.setattr(progress, "_QUIET", False)
    monkeypatch.delenv("GNC_SYM_STDERR", raising=False)
    monkeypatch.delenv("GNC_SYM_DEBUG", raising=False)
    monkeypatch.setenv("GNC_SYM_REPORT_JOBS", "1")
    yield sys.modules
    forget()


def mod(name):
    return sys.modules[PKG + name]


def one_line(err):
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    return lines[0]


# --- discovery of problems and registries -------------------------------------------------------

def test_problems_are_the_modules_named_problem_and_digits_in_number_order(fake):
    assert cli._discover_problems() == ("7", "8", "10")
    assert PKG + "problem7" not in sys.modules          # found without importing


def test_registry_modules_are_found_from_their_source(fake):
    found = cli._registry_modules("SCENARIOS")
    assert sorted(found) == ["zz_ann", "zz_call", "zz_cut", "zz_ghost", "zz_later", "zz_pkg",
                             "zz_scen"]
    assert cli._registry_modules("SCENARIOS", prefix="zz_s") == ["zz_scen"]
    assert cli._registry_modules("COMMANDS", prefix="cli_") == ["cli_zz"]
    # folder by folder; a package has no source file to read: imported to know
    assert cli._registry_modules("CODEGEN") == ["zz_scen", "zz_pkg"]


def test_declared_keys_of_a_literal_dict_and_when_they_cannot_be_read():
    text = textwrap.dedent(FILES_A["zz_scen.py"])
    assert cli._declared_keys(text, "SCENARIOS") == ["toy", "worded", "nosteps"]
    assert cli._declared_keys(text, "CODEGEN") == ["toy-c"]
    assert cli._declared_keys("A = 1\n", "SCENARIOS") is None
    assert cli._declared_keys("SCENARIOS = dict(a=1)\n", "SCENARIOS") is None
    assert cli._declared_keys('SCENARIOS: dict = {"a": 1}\n', "SCENARIOS") is None
    assert cli._declared_keys('SCENARIOS = {\n"a": 1}\n', "SCENARIOS") is None    # cut: syntax
    assert cli._declared_keys('SCENARIOS = {K: 1, "b": 2}\n', "SCENARIOS") is None
    assert cli._declared_keys('SCENARIOS = {1: 1}\n', "SCENARIOS") is None
    assert cli._declared_keys('SCENARIOS = {\n\t"a": 1,\n    "b": [\n]}\nX = {"c": 3}\n',
                              "SCENARIOS") == ["a", "b"]
    assert cli._declared_keys('SCENARIOS = {"a": (\n)}\n', "SCENARIOS") == ["a"]
    # the registry's own statement is the first of its line, whatever follows it there
    assert cli._declared_keys('SCENARIOS = {"a": 1}; X = 2\n', "SCENARIOS") == ["a"]


def test_registry_index_reads_literal_registries_without_importing_them(fake):
    index = cli._registry_index("SCENARIOS")
    assert index == {"toy": "zz_scen", "worded": "zz_scen", "nosteps": "zz_scen",
                     "called": "zz_call", "annotated": "zz_ann", "cut": "zz_cut",
                     "later": "zz_later", "packaged": "zz_pkg", "ghost": "zz_ghost"}
    imported = {m for m in FAKE if PKG + m in sys.modules}    # the registries that are no literal
    assert imported == {"zz_scen", "zz_call", "zz_ann", "zz_cut", "zz_pkg"}


def test_lookup_imports_only_the_declaring_module(fake):
    sc = cli._lookup("SCENARIOS", "later")
    assert sc.name == "later"
    assert PKG + "zz_later" in sys.modules
    assert PKG + "zz_ghost" not in sys.modules and PKG + "zz_none" not in sys.modules
    assert cli._lookup("SCENARIOS", "toy").name == "toy"       # the first module declaring it


def test_lookup_of_an_unknown_name_lists_the_known_ones(fake):
    with pytest.raises(ParameterError) as e:
        cli._lookup("CODEGEN", "nope")
    assert str(e.value) == "parameter 'scenario': must be one of toy-c (got 'nope')"


def test_registries_merge_every_module(fake):
    reg = cli._registries("SCENARIOS")
    assert sorted(reg) == ["annotated", "called", "cut", "later", "nosteps", "packaged", "toy",
                           "worded"]
    assert reg["toy"].name == "shadowed"      # merged in module order: the later module wins
    assert sorted(cli._registries("SCENARIOS", prefix="zz_c")) == ["called", "cut"]


def test_a_name_declared_but_not_kept_is_looked_up_everywhere(fake, monkeypatch):
    with pytest.raises(ParameterError) as e:
        cli._lookup("SCENARIOS", "ghost")
    assert str(e.value) == ("parameter 'scenario': must be one of annotated, called, cut, later, "
                            "nosteps, packaged, toy, worded (got 'ghost')")
    monkeypatch.setattr(cli, "_registry_index", lambda attr, prefix="": {"called": "zz_ghost"})
    assert cli._lookup("SCENARIOS", "called").name == "called"


# --- --set parsing and routing -----------------------------------------------------------------

def test_parse_sets():
    assert cli.parse_sets(["T=30", " K = -2.5e-1", "M=[[1,0],[0,1]] ", "gust= light"],
                          text=("gust",)) == {"T": 30.0, "K": -0.25, "M": "[[1,0],[0,1]]",
                                              "gust": "light"}
    assert cli.parse_sets(None) == {} and cli.parse_sets([]) == {}
    assert cli.parse_sets(["a=b=1"], text=("a",)) == {"a": "b=1"}
    with pytest.raises(ParameterError) as e:
        cli.parse_sets(["T"])
    assert str(e.value) == "parameter 'T': must be given as NAME=VALUE"
    with pytest.raises(ParameterError) as e:
        cli.parse_sets(["gust=light"])
    assert str(e.value) == "parameter 'gust': must be a number (got 'light')"


def test_split_params_gives_each_problem_the_names_it_knows(fake):
    per = cli.split_params({"T": 30.0, "K": 2.0, "U": 1.0, "M": "[[2]]", "T_old": 9.0},
                           ("7", "8", "10"))
    assert per == {"7": {"T": 30.0, "K": 2.0, "M": "[[2]]", "T_old": 9.0},
                   "8": {"K": 2.0, "U": 1.0}, "10": {}}
    with pytest.raises(ParameterError) as e:
        cli.split_params({"bogus": 1.0}, ("7", "8"))
    assert str(e.value) == "parameter 'bogus': unknown parameter (known: K, M, T, T_old, U)"
    with pytest.raises(ParameterError) as e:
        cli.split_params({"U": 1.0}, ("7",))
    assert str(e.value) == "parameter 'U': unknown parameter (known: K, M, T, T_old)"
    with pytest.raises(ParameterError) as e:
        cli.split_params({"K": "[[1]]"}, ("7", "8"))
    assert str(e.value) == "parameter 'K': must be a number (got '[[1]]')"


# --- solve ------------------------------------------------------------------------------------

def test_solve_json_is_one_object_of_answers_and_params(fake, capsys):
    assert cli.main(["solve", "--json", "--set", "T=30", "--set", "U=2"]) == 0
    out, err = capsys.readouterr()
    assert out == ('{\n "7a": {\n  "twice_T": 60.0\n },\n "8a": 3.0,\n "10a": "YES",\n'
                   ' "x_note": "a key after \'params\' in order",\n "params": {\n  "T": 30.0,\n  "K": 1.0,\n  "U": 2.0\n }\n}\n')
    assert err == ""
    assert mod("problem7").CALLS == [{"T": 30.0}] and mod("problem8").CALLS == [{"U": 2.0}]


def test_solve_one_problem_prints_its_text(fake, capsys):
    assert cli.main(["solve", "--problem", "7", "--set", "T_old=4"]) == 0
    assert capsys.readouterr() == ("7a: twice T = 8.0\n", "")
    assert PKG + "problem8" not in sys.modules
    assert cli.main(["solve"]) == 0
    assert capsys.readouterr().out == "7a: twice T = 44.0\n8a: 6.0\n10a: YES\n"


def test_solve_report_writes_the_folder_and_says_where(fake, tmp_path, capsys):
    d = tmp_path / "rep"
    assert cli.main(["solve", "--problem", "8", "--report", str(d)]) == 0
    out, err = capsys.readouterr()
    assert out == "" and err == f"report written to {d / 'report.md'}\n"
    assert "## Problem 8\n\nProblem eight." in (d / "report.md").read_text()
    assert json.loads((d / "solution.json").read_text()) == {"8a": 6.0, "params": {"U": 5.0,
                                                                                  "K": 1.0}}


def test_solve_report_refusals_come_before_any_work(fake, tmp_path, capsys):
    d = tmp_path / "rep"
    d.mkdir()
    (d / "mine.txt").write_text("keep me")
    assert cli.main(["solve", "--problem", "7", "--report", str(d)]) == 2
    assert one_line(capsys.readouterr().err) == (
        f"gnc-sym: error: output folder '{d}' is not empty; use --force to write into it")
    assert PKG + "problem7" not in sys.modules          # not even imported
    assert [p.name for p in d.iterdir()] == ["mine.txt"]
    assert cli.main(["solve", "--problem", "7", "--report", str(d), "--force"]) == 0
    assert (d / "mine.txt").read_text() == "keep me" and (d / "report.md").exists()
    capsys.readouterr()
    # a refusal inside the solve leaves no report folder behind
    new = tmp_path / "new"
    assert cli.main(["solve", "--problem", "7", "--set", "T=200", "--report", str(new)]) == 2
    assert one_line(capsys.readouterr().err) == (
        "gnc-sym: error: parameter 'T': must be <= 100 (got 200.0)")
    assert not new.exists()


def test_solve_all_records_each_problems_time(fake, monkeypatch):
    ticks = iter([10.0, 1.0, 10.5, 1.25, 20.0, 2.0, 23.0, 2.5])
    fake_time = types.SimpleNamespace(perf_counter=lambda: next(ticks),
                                      process_time=lambda: next(ticks))
    monkeypatch.setattr(cli, "time", fake_time)
    monkeypatch.setattr(cli, "PROFILE", {})
    merged, results = cli.solve_all(("7", "8"), {"K": 3.0})
    assert cli.PROFILE == {"7": (0.5, 0.25), "8": (3.0, 0.5)}
    assert merged == {"7a": {"twice_T": 44.0}, "8a": 6.0, "params": {"T": 22.0, "K": 3.0,
                                                                      "U": 5.0}}
    assert list(results) == ["7", "8"] and results["8"]["params"] == {"U": 5.0, "K": 3.0}


def test_profile_prints_where_the_time_went(fake, monkeypatch, capsys):
    from gnc_sym import codegen, resultcache

    monkeypatch.setattr(cli, "time", types.SimpleNamespace(perf_counter=lambda: 102.5,
                                                           process_time=lambda: 11.25))
    monkeypatch.setattr(cli, "PROFILE", {"7": (1.5, 1.0)})
    monkeypatch.setattr(codegen, "stats", lambda: types.SimpleNamespace(
        compiles=2, cache_hits=5, fallbacks=1))
    monkeypatch.setattr(resultcache, "stats", lambda: types.SimpleNamespace(
        hits=3, computed=4, rejected=0))
    monkeypatch.setattr(resultcache, "enabled", lambda: False)
    monkeypatch.setattr(cli, "_import_baseline_cpu", lambda: 0.5)
    cli._print_profile((100.0, 10.0, 0.75, 0.5))
    assert capsys.readouterr().err.splitlines() == [
        "profile (s):     wall      cpu",
        "  start-up (imports, parser)     0.750    0.500",
        "  problem 7                      1.500    1.000",
        "  total                          3.250    1.750",
        "  compiled libraries: 2 compiled, 5 from the cache, 1 on the CasADi VM",
        "  results: 3 from the cache (verified), 4 computed, 0 rejected "
        "(GNC_SYM_RESULT_CACHE=off)",
        "  cpu 1.750 s = 3.5x python -c 'import casadi, numpy' (0.500 s, measured now)"]
    monkeypatch.setattr(resultcache, "enabled", lambda: True)

    def fails():
        raise RuntimeError("no python")

    monkeypatch.setattr(cli, "_import_baseline_cpu", fails)
    cli._print_profile((100.0, 10.0, 0.75, 0.5))
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == "  results: 3 from the cache (verified), 4 computed, 0 rejected"


def test_solve_profile_flag(fake, monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(cli, "_print_profile", lambda t: seen.append(len(t)))
    assert cli.main(["solve", "--problem", "10"]) == 0 and seen == []
    assert cli.main(["solve", "--problem", "10", "--profile"]) == 0 and seen == [4]


def test_import_baseline_is_the_childrens_cpu_time_of_one_python(monkeypatch):
    import resource
    import subprocess

    usage = iter([types.SimpleNamespace(ru_utime=1.0, ru_stime=0.25),
                  types.SimpleNamespace(ru_utime=2.0, ru_stime=0.5)])
    who, ran = [], []
    monkeypatch.setattr(resource, "getrusage", lambda w: (who.append(w), next(usage))[1])
    monkeypatch.setattr(subprocess, "run", lambda argv, **kw: ran.append((argv, kw)))
    assert cli._import_baseline_cpu() == 1.25
    assert who == [resource.RUSAGE_CHILDREN] * 2
    assert ran == [([sys.executable, "-c", "import casadi, numpy"],
                    {"check": True, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL})]


def test_since_start_from_proc(monkeypatch):
    # /proc/PID/stat: the 22nd field is the start time in clock ticks; the name may hold ") "
    fields = " ".join(str(i) for i in range(3, 60)).replace(" 22 ", " 500 ")
    files = {f"/proc/{os.getpid()}/stat": f"42 (gnc) sym) {fields}", "/proc/uptime": "12.5 99.0"}

    class F:
        def __init__(self, path):
            self.text = files[path]

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def read(self):
            return self.text

    monkeypatch.setattr(cli, "open", F, raising=False)
    monkeypatch.setattr(cli.os, "sysconf", lambda name: {"SC_CLK_TCK": 100}[name])
    monkeypatch.setattr(cli, "time", types.SimpleNamespace(process_time=lambda: 0.25))
    assert cli._since_start() == (7.5, 0.25)
    for bad in ("garbage", "1 (x) 2"):     # not numbers, too few fields: the CPU time stands in
        files["/proc/uptime"] = bad if bad == "garbage" else "12.5"
        files[f"/proc/{os.getpid()}/stat"] = bad
        assert cli._since_start() == (0.25, 0.25)

    def missing(path):
        raise FileNotFoundError(2, "No such file", path)

    monkeypatch.setattr(cli, "open", missing, raising=False)
    assert cli._since_start() == (0.25, 0.25)


# --- simulate, codegen, bench ---------------------------------------------------------------------

def test_simulate_json_text_and_plain_summaries(fake, capsys):
    assert cli.main(["simulate", "toy", "--steps", "1", "--json", "--out", "a.csv", "--plots",
                     "figs", "--force", "--set", "k=2"]) == 0
    assert capsys.readouterr().out == '{\n "final": [\n  1.5,\n  2.0\n ],\n "steps": 1\n}\n'
    assert mod("zz_scen").LOG == [("simulate", "toy", 1, "a.csv", "figs", True, {"k": 2.0})]
    assert cli.main(["simulate", "worded", "--set", "gust=light"]) == 0
    assert capsys.readouterr().out == "worded: 1.5 after None steps\n"
    assert mod("zz_scen").LOG[-1] == ("simulate", "worded", None, None, None, False,
                                      {"gust": "light"})
    assert cli.main(["simulate", "nosteps"]) == 0
    assert capsys.readouterr().out == "final: [1.5, 2.0]\nsteps: None\n"


def test_a_builtin_command_imports_no_plug_in(fake, monkeypatch, capsys):
    """The parser of a built-in command is built without the plug-in commands (their modules are
    not imported): from main's argv when given (sys.argv not read), else from sys.argv after the
    program's name."""
    monkeypatch.setattr(sys, "argv", ["gnc-sym", "zz-echo"])
    assert cli.main(["simulate", "toy", "--json"]) == 0
    assert PKG + "cli_zz" not in sys.modules
    monkeypatch.setattr(sys, "argv", ["gnc-sym", "simulate", "toy", "--json"])
    assert cli.main() == 0
    assert PKG + "cli_zz" not in sys.modules
    monkeypatch.setattr(sys, "argv", ["gnc-sym", "zz-echo", "--n", "2"])
    assert cli.main() == 0
    assert PKG + "cli_zz" in sys.modules
    assert capsys.readouterr().out.endswith('{\n "zz": {\n  "n": 2\n }\n}\n')


@pytest.mark.parametrize("args,message", [
    (["simulate", "toy", "--steps", "0"], "parameter 'steps': must be > 0 (got 0)"),
    (["simulate", "toy", "--steps", "-3"], "parameter 'steps': must be > 0 (got -3)"),
    (["simulate", "nosteps", "--steps", "5"], "parameter 'steps': does not apply to scenario "
     "'nosteps' (choose another --scenario or drop --steps) (got 5)"),
    (["simulate", "worded", "--steps", "51"], "parameter 'steps': must be <= 50 (the gust table "
     "has 50 rows) (got 51)"),
    (["simulate", "toy", "--steps", "1001"], "parameter 'steps': must be <= 1000 on this machine "
     "(1001 steps need about 1e+03 KiB at 1024 B per step; the budget is half the memory, "
     "1e+03 KiB) (got 1001)"),
    (["simulate", "annotated", "--steps", "1001"], "parameter 'steps': must be <= 1000 on this "
     "machine (1001 steps need about 1e+03 KiB at 1024 B per step; the budget is half the memory, "
     "1e+03 KiB) (got 1001)"),
    (["simulate", "worded", "--set", "wind=light"], "parameter 'wind': must be a number (got "
     "'light')"),
    (["simulate", "nope"], "parameter 'scenario': must be one of annotated, called, cut, ghost, "
     "later, "
     "nosteps, packaged, toy, worded (got 'nope')"),
    (["bench", "--steps", "0"], "parameter 'steps': must be > 0 (got 0)"),
    (["bench", "--steps", "-3"], "parameter 'steps': must be > 0 (got -3)"),
    (["bench", "--scenario", "nosteps"], "parameter 'scenario': 'nosteps' has no benchmark"),
    (["bench", "--steps", "51"], "parameter 'steps': must be <= 50 (the gust table has 50 rows) "
     "(got 51)"),
    (["codegen", "nope", "--out", "d"], "parameter 'scenario': must be one of toy-c (got 'nope')"),
])
def test_refusals_are_one_line_exit_2_before_any_work(args, message, fake, capsys, monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "1024000")      # 1000 steps of 1024 B
    assert cli.main(args) == 2
    out, err = capsys.readouterr()
    assert out == "" and one_line(err) == "gnc-sym: error: " + message
    assert PKG + "zz_scen" not in sys.modules or mod("zz_scen").LOG == []


def test_steps_at_the_limits_are_accepted(fake, capsys, monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "1024000")
    assert cli.main(["simulate", "toy", "--steps", "1000"]) == 0
    assert cli.main(["simulate", "worded", "--steps", "50"]) == 0
    assert cli.main(["simulate", "annotated", "--steps", "1000"]) == 0
    assert [e[1:3] for e in mod("zz_scen").LOG] == [("toy", 1000), ("worded", 50),
                                                   ("annotated", 1000)]


def test_codegen_prints_each_file(fake, capsys):
    assert cli.main(["codegen", "toy-c", "--out", "d"]) == 0
    assert capsys.readouterr().out == "d/toy.c\nd/toy.h\n"
    assert cli.main(["codegen", "toy-c", "--out", "d", "--force"]) == 0
    assert capsys.readouterr().out == "d/forced.c\n"


def test_bench_every_scenario_with_a_benchmark(fake, capsys, monkeypatch):
    assert cli.main(["bench", "--steps", "7", "--json"]) == 0
    text = capsys.readouterr().out
    out = json.loads(text)
    # one object, indented by one space like every --json of the CLI (written out by hand)
    assert text.startswith('{\n "called": {\n  "steps": 7,\n  "ns_per_step": {\n'
                           '   "generated_c": 3.0\n  }\n },\n') and text.endswith("\n }\n}\n")
    assert sorted(out) == ["called", "later", "toy", "worded"]
    assert out["later"] == {"steps": 7, "ns_per_step": {"generated_c": 3.0}}
    assert [e[1] for e in mod("zz_scen").LOG] == ["called", "later", "shadowed", "worded"]
    ticks = iter([10.0, 12.5])
    monkeypatch.setattr(cli, "time", types.SimpleNamespace(perf_counter=lambda: next(ticks)))
    assert cli.main(["bench", "--scenario", "toy"]) == 0
    assert capsys.readouterr().out == (
        'toy: {"steps": null, "ns_per_step": {"generated_c": 3.0}}  (2.5 s)\n')


# --- the parser, plug-ins, held-back diagnostics, failures ---------------------------------------

def test_plugged_in_command_prints_one_json_object(fake, capfd):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["zz-echo", "--n", "4"]) == 0
    out, err = capfd.readouterr()
    assert out == '{\n "zz": {\n  "n": 4\n }\n}\n'
    # held back while it ran, released after it succeeded: fd 2 first, then Python's stderr
    assert err == "C-level notice\npython notice\n"
    assert [(str(w.message), w.category, os.path.basename(w.filename)) for w in caught] == [
        ("careful now", UserWarning, "cli_zz.py")]      # issued again, as it was
    assert cli.main(["zz-echo", "--n", "-1"]) == 3        # the command's own status


@pytest.mark.parametrize("fail,status,message", [
    ("param", 2, "parameter 'n': must be >= 0 (got 3)"),
    ("exists", 2, "output folder 'd' is not empty; use --force to write into it"),
    ("multi", 2, "parameter 'n': first rule; second rule"),
    ("file", 2, "cannot use '/no/such/dir/x.csv': No such file or directory"),
    ("os", 2, "cannot use: plain failure"),
    ("ctrl-c", 130, "interrupted"),
    ("crash", 1, "internal error RuntimeError: broke here; and there (a bug in gnc_sym; "
     "GNC_SYM_DEBUG=1 shows the traceback)"),
    ("long", 1, "internal error RuntimeError: " + "x" * 300 + " (a bug in gnc_sym; "
     "GNC_SYM_DEBUG=1 shows the traceback)"),
])
def test_a_failure_is_exactly_one_line(fail, status, message, fake, capfd):
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli.main(["zz-echo", "--fail", fail]) == status
    out, err = capfd.readouterr()
    assert out == "" and err == f"gnc-sym: error: {message}\n"
    os.write(2, b"fd 2 is back\n")
    print("stderr is back", file=sys.stderr)
    assert capfd.readouterr().err == "fd 2 is back\nstderr is back\n"
    assert progress._STREAM is None


def test_live_stderr_lets_the_notices_through_even_on_failure(fake, capfd, monkeypatch):
    monkeypatch.setenv("GNC_SYM_STDERR", "live")
    assert cli.main(["zz-echo", "--fail", "param"]) == 2
    err = capfd.readouterr().err
    assert err.startswith("C-level notice\npython notice\n")
    assert err.endswith("\ngnc-sym: error: parameter 'n': must be >= 0 (got 3)\n")
    monkeypatch.setenv("GNC_SYM_STDERR", "held")
    assert cli.main(["zz-echo", "--fail", "param"]) == 2
    assert capfd.readouterr().err == "gnc-sym: error: parameter 'n': must be >= 0 (got 3)\n"


def test_debug_shows_the_real_exception_and_a_commands_system_exit_is_its_status(fake, monkeypatch, capfd):
    monkeypatch.setenv("GNC_SYM_DEBUG", "1")
    with pytest.raises(RuntimeError, match="broke here"):
        cli.main(["zz-echo", "--fail", "crash"])
    monkeypatch.delenv("GNC_SYM_DEBUG")
    capfd.readouterr()
    # the command's own sys.exit(5) is its status, and what it printed meanwhile is not lost
    # (held back, then released as after any command that ended without an error)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["zz-echo", "--fail", "exit"]) == 5
    assert capfd.readouterr().err == "C-level notice\npython notice\n"
    assert [str(w.message) for w in caught] == ["careful now"]


@pytest.mark.parametrize("fail, status", [("exit-none", 0), ("exit-zero", 0), ("exit", 5)])
def test_a_commands_sys_exit_with_a_status_is_that_status_and_its_output_is_kept(
        fail, status, fake, capfd):
    """``sys.exit()`` and ``sys.exit(0)`` are success, ``sys.exit(5)`` is 5 (as Python's own exit
    means them); what the command printed meanwhile is released, as after any success."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = cli.main(["zz-echo", "--fail", fail])
    assert type(got) is int and got == status
    assert capfd.readouterr() == ("", "C-level notice\npython notice\n")
    assert [str(w.message) for w in caught] == ["careful now"]


def test_a_commands_sys_exit_with_a_message_is_status_1_and_that_one_line(fake, capfd):
    """``sys.exit("text")``: Python prints the text and exits 1; here the text is the one error
    line (joined to one line), and the held-back notices are dropped like after any error."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["zz-echo", "--fail", "exit-text"]) == 1
    assert capfd.readouterr() == ("", "gnc-sym: error: stopped; here\n")
    assert caught == []


def test_a_reader_leaving_the_pipe_is_not_an_error(fake, capfd):
    saved = os.dup(1)
    try:
        assert cli.main(["zz-echo", "--fail", "pipe"]) == 0
        os.write(1, b"into devnull\n")
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    out, err = capfd.readouterr()
    assert "into devnull" not in out and "error" not in err


def test_quiet_flag_hides_the_bars(fake, capfd):
    assert cli.main(["zz-bare"]) == 0 and progress.is_quiet() is False
    assert cli.main(["zz-echo"]) == 0 and progress.is_quiet() is False
    assert cli.main(["zz-echo", "--quiet"]) == 0 and progress.is_quiet() is True


@pytest.mark.parametrize("args,needle", [
    ([], "the following arguments are required: cmd"),
    (["solve", "--problem", "9"], "argument --problem: invalid choice: '9'"),
    (["codegen", "toy-c"], "the following arguments are required: --out"),
    (["zz-echo", "--n", "x"], "argument --n: invalid int value: 'x'"),
    (["simulate", "toy", "--steps", "2.5"], "argument --steps: invalid int value: '2.5'"),
    (["nonsense"], "argument cmd: invalid choice: 'nonsense'"),
])
def test_usage_errors_exit_2_with_one_line(args, needle, fake, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(args)
    assert e.value.code == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("gnc-sym: error: ") and needle in line


def test_the_module_runs_as_a_script(fake, monkeypatch, capsys):
    import runpy

    monkeypatch.setattr(sys, "argv", ["gnc-sym", "codegen", "toy-c", "--out", "d"])
    with pytest.raises(SystemExit) as e:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # already imported as gnc_sym.cli
            runpy.run_module("gnc_sym.cli", run_name="__main__")
    assert e.value.code == 0 and capsys.readouterr().out == "d/toy.c\nd/toy.h\n"


def test_the_module_run_under_another_name_runs_no_command(fake, monkeypatch, capsys):
    """Only ``__main__`` runs the command: a program running the module under another name
    (``runpy`` with its own ``run_name``, one that sorts before ``__main__``) gets no exit."""
    import runpy

    monkeypatch.setattr(sys, "argv", ["gnc-sym", "codegen", "toy-c", "--out", "d"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # already imported as gnc_sym.cli
        ns = runpy.run_module("gnc_sym.cli", run_name="A_host")
    assert ns["__name__"] == "A_host" and callable(ns["main"])
    assert capsys.readouterr() == ("", "")


def test_a_python_stderr_that_cannot_flush_does_not_change_the_ending(fake, capfd, monkeypatch):
    """Flushing Python's stderr after the command may fail (the reader left meanwhile: OSError;
    closed: ValueError); the command's status and its one error line stand."""
    class Unflushable(io.StringIO):
        def __init__(self, exc):
            super().__init__()
            self.exc, self.flushes = exc, 0

        def flush(self):                    # the first flush (before the command) works
            self.flushes += 1
            if self.flushes > 1:
                raise self.exc

    for exc in (BrokenPipeError(32, "Broken pipe"), ValueError("I/O operation on closed file")):
        err = Unflushable(exc)
        monkeypatch.setattr(sys, "stderr", err)
        assert cli.main(["zz-echo", "--fail", "param"]) == 2
        assert err.getvalue() == "gnc-sym: error: parameter 'n': must be >= 0 (got 3)\n"
        assert err.flushes >= 2


def test_without_a_file_descriptor_2_only_pythons_stderr_is_held(fake, capfd, monkeypatch):
    def no_dup(fd):
        raise OSError(9, "Bad file descriptor")

    with monkeypatch.context() as m:
        m.setattr(cli.os, "dup", no_dup)      # embedded use: nothing to save and redirect
        assert cli.main(["zz-echo", "--fail", "param"]) == 2
    assert capfd.readouterr().err == (
        "C-level notice\ngnc-sym: error: parameter 'n': must be >= 0 (got 3)\n")
    assert progress._STREAM is None


def test_no_descriptor_left_for_the_bars_sends_them_to_pythons_stderr(fake, capfd, monkeypatch):
    """fd 2 saved, but no second descriptor for the bars (e.g. EMFILE): the bars go to Python's
    own stderr, the command still runs, and its one error line follows them."""
    real_dup, calls = os.dup, []

    def dup_once(fd):
        calls.append(fd)
        if len(calls) > 1:
            raise OSError(24, "Too many open files")
        return real_dup(fd)

    with monkeypatch.context() as m:
        m.setattr(cli.os, "dup", dup_once)
        assert cli.main(["zz-echo", "--fail", "bar"]) == 2
    assert len(calls) == 2
    assert capfd.readouterr().err == (
        "BAR 1/2\ngnc-sym: error: parameter 'n': must be >= 0 (got 3)\n")
    assert progress._STREAM is None


def test_bars_reach_the_terminal_while_the_rest_is_held(fake, capfd, monkeypatch):
    # Python's stderr writing to file descriptor 2, as on a terminal (pytest's capture does not)
    monkeypatch.setattr(sys, "stderr", os.fdopen(2, "w", buffering=1, closefd=False))
    assert cli.main(["zz-echo", "--fail", "bar"]) == 2
    assert capfd.readouterr().err == (
        "BAR 1/2\ngnc-sym: error: parameter 'n': must be >= 0 (got 3)\n")


# --- console_main's fast exit, each case in its own Python (its os._exit would end pytest) ------

OUTSIDE = tempfile.gettempdir()

# A program that runs console_main with main() replaced; an object of __main__ says, from its
# __del__, that the interpreter's teardown ran (os._exit skips it), an atexit handler says it ran.
PROG = """
import atexit, os, sys, threading, time
from gnc_sym import cli

class Teardown:
    def __del__(self, write=os.write):
        write(2, b"teardown\\n")

keep = Teardown()
atexit.register(lambda write=os.write: write(2, b"atexit\\n"))

def main():
    print("answer")            # left in stdout's buffer: the fast exit must flush it
    mode = sys.argv[1]
    if mode == "thread":       # a thread still running when the command returns
        def late():
            time.sleep(0.3)
            os.write(2, b"thread done\\n")
        threading.Thread(target=late).start()
    if mode in ("flush-oserror", "flush-valueerror"):
        exc = OSError if mode == "flush-oserror" else ValueError
        class Broken:              # its first flush fails, later ones (Python's at exit) work
            failed = False
            def write(self, s):
                return len(s)
            def flush(self):
                if not Broken.failed:
                    Broken.failed = True
                    raise exc("closed")
        sys.stdout = Broken()
    return eval(sys.argv[2])

cli.main = main
cli.console_main()
"""


def run_console(mode, status, **env):
    e = {k: v for k, v in os.environ.items() if k != "GNC_SYM_FAST_EXIT"}
    e.update(env)
    return subprocess.run([sys.executable, "-c", PROG, mode, repr(status)], capture_output=True,
                          text=True, cwd=OUTSIDE, env=e, timeout=120)


@pytest.mark.parametrize("status, code", [(None, 0), (0, 0), (3, 3), ("bad", 1)])
def test_fast_exit_skips_the_teardown_runs_atexit_and_keeps_the_status(status, code):
    p = run_console("plain", status)
    assert p.returncode == code
    assert p.stdout == "answer\n" and p.stderr == "atexit\n"


@pytest.mark.parametrize("value", ["0", "no", " OFF ", "False"])
def test_fast_exit_turned_off_is_the_ordinary_exit(value):
    p = run_console("plain", 3, GNC_SYM_FAST_EXIT=value)
    assert p.returncode == 3
    assert p.stdout == "answer\n" and p.stderr == "atexit\nteardown\n"


def test_fast_exit_left_on_by_other_values():
    p = run_console("plain", 3, GNC_SYM_FAST_EXIT="1")
    assert (p.returncode, p.stderr) == (3, "atexit\n")


def test_a_running_thread_gets_the_ordinary_exit_and_is_joined():
    p = run_console("thread", 4)
    assert p.returncode == 4
    assert p.stdout == "answer\n" and p.stderr == "thread done\natexit\nteardown\n"


@pytest.mark.parametrize("mode", ["flush-oserror", "flush-valueerror"])
def test_a_failed_flush_gets_the_ordinary_exit_with_the_status(mode):
    p = run_console(mode, 5)
    assert p.returncode == 5
    assert p.stderr == "atexit\nteardown\n"


# --- _check_steps' defaults, for a scenario that states none of them --------------------------

def test_a_scenario_stating_nothing_is_counted_at_1_kib_per_step_without_a_cap(monkeypatch):
    """``bytes_per_step`` defaults to 1 KiB (the docstring), ``max_steps`` to no cap, and
    ``steps_apply`` to true: under ``GNC_SYM_MEMORY=1024000`` exactly 1000 steps fit."""
    monkeypatch.setenv("GNC_SYM_MEMORY", "1024000")
    bare = types.SimpleNamespace()
    assert cli._check_steps(bare, 1000, "bare") is None
    assert cli._check_steps(bare, None, "bare") is None
    with pytest.raises(ParameterError) as e:
        cli._check_steps(bare, 1001, "bare")
    assert str(e.value) == ("parameter 'steps': must be <= 1000 on this machine (1001 steps need "
                            "about 1e+03 KiB at 1024 B per step; the budget is half the memory, "
                            "1e+03 KiB) (got 1001)")
    capped = types.SimpleNamespace(max_steps=5)         # a cap without its reason
    assert cli._check_steps(capped, 5, "capped") is None
    with pytest.raises(ParameterError) as e:
        cli._check_steps(capped, 6, "capped")
    assert str(e.value) == "parameter 'steps': must be <= 5 (got 6)"
    # steps that do not apply are refused only when given
    assert cli._check_steps(types.SimpleNamespace(steps_apply=False), None, "x") is None


# --- a process started with its stderr closed (`gnc-sym ... 2>&-`) -----------------------------

CLOSED_PROG = """
import os, sys
from gnc_sym import cli
rc = cli.main(["solve", "--set", "bogus"])          # refused before any import: exit 2
null = os.path.samestat(os.fstat(2), os.stat(os.devnull))
fd = os.open(os.devnull, os.O_RDONLY)               # a file opened next does not take fd 2
sys.stderr.close()                                  # Python's stderr never closes fd 2
print(rc, null, fd != 2, os.path.samestat(os.fstat(2), os.stat(os.devnull)))
"""


@pytest.mark.parametrize("redirect", ["2>&-", "0<&- 2>&-"])
def test_a_closed_stderr_is_replaced_by_the_null_device_and_the_refusal_stands(redirect):
    """Real bug: with descriptor 2 closed Python's ``sys.stderr`` is None and every command
    ended in an AttributeError (exit 1) before it ran; now stderr is the null device (at
    descriptor 2 too, also when descriptor 0 is closed as well) and the refusal exits 2."""
    done = subprocess.run(["sh", "-c", f'exec "$0" -c "$1" {redirect}', sys.executable,
                           CLOSED_PROG], capture_output=True, text=True, cwd=OUTSIDE)
    assert (done.returncode, done.stdout) == (0, "2 True True True\n")


def test_no_python_stderr_with_descriptor_2_open_writes_to_descriptor_2(fake, capfd, monkeypatch):
    """Embedded use with ``sys.stderr`` None but descriptor 2 open: descriptor 2 is left as it
    is and Python's stderr writes to it, line by line: the one error line is there when
    ``main`` returns (the C-level notices held back and dropped as ever)."""
    before = os.fstat(2)
    monkeypatch.setattr(sys, "stderr", None)
    assert cli.main(["zz-echo", "--fail", "param"]) == 2
    assert sys.stderr.fileno() == 2 and os.path.samestat(os.fstat(2), before)
    assert capfd.readouterr() == ("", "gnc-sym: error: parameter 'n': must be >= 0 (got 3)\n")


def test_no_python_stderr_in_a_process_whose_descriptor_2_is_open_keeps_it():
    """``sys.stderr`` None with descriptor 2 open (a host that dropped Python's stderr), in a
    process with no other descriptor open past 2: descriptor 2 is checked itself (not replaced
    by the null device) and the one error line reaches it."""
    code = ("import sys\nsys.stderr = None\nfrom gnc_sym import cli\n"
            "print(cli.main(['solve', '--set', 'bogus']))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=OUTSIDE)
    assert (done.returncode, done.stdout) == (0, "2\n")
    assert done.stderr == "gnc-sym: error: parameter 'bogus': must be given as NAME=VALUE\n"
