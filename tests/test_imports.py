"""A command imports only what it uses: the module set of a run, not its time (the machine is noisy).

``gnc-sym simulate ship-waypoints`` finds its scenario by reading the registries' source
(gnc_sym.cli._lookup) and imports only the ship module: no SymPy, no FMU code, no scipy at all
(scipy.linalg is imported inside design's and linear's Riccati/expm functions), no plotting, no cvxpy,
fmpy or Dask, no other derivation."""
import json
import os
import subprocess
import tempfile
import sys

import pytest

from gnc_sym import cli, codegen

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")

_PROBE = """
import json, sys
from gnc_sym import cli
status = cli.main(sys.argv[1:])
print(json.dumps({"status": status, "modules": sorted(sys.modules)}))
"""


# `python -c` puts the working folder first on sys.path: run outside the checkout, or its gnc_sym/
# (without the mapped models/ and derivations/) shadows the installed package
OUTSIDE = tempfile.gettempdir()


def _modules(args, cache):
    env = dict(os.environ, GNC_SYM_CACHE=str(cache), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True,
                          env=env, timeout=600, cwd=OUTSIDE)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == 0
    return set(out["modules"])


@needs_cc
@pytest.mark.slow
def test_simulate_ship_waypoints_imports_neither_sympy_nor_fmu_nor_scipy(cache):
    # no --quiet: stderr is a pipe here, so no bar, and tqdm is not even imported
    mods = _modules(["simulate", "ship-waypoints", "--steps", "200", "--json"], cache)
    assert "gnc_sym.derivations.ship_scenarios" in mods and "casadi" in mods
    for heavy in ("gnc_sym.fmu", "gnc_sym.symbolic", "gnc_sym.sweep",
                  "gnc_sym.derivations.problem1", "gnc_sym.derivations.problem2",
                  "gnc_sym.derivations.mariner", "gnc_sym.derivations.fmu_bench"):
        assert heavy not in mods, heavy
    # a built-in command's parser leaves the plugged-in subcommands (cli_* modules) out
    assert not [m for m in mods if m.startswith("gnc_sym.derivations.cli_")]
    # no package of these, not even a submodule (scipy.linalg came in through design and linear)
    for package in ("scipy", "sympy", "matplotlib", "cvxpy", "fmpy", "dask", "tqdm"):
        loaded = sorted(m for m in mods if m == package or m.startswith(package + "."))
        assert not loaded, loaded[:5]


def test_registry_index_reads_every_scenario_without_importing_it():
    """The index read from the source names the same entries as importing every module."""
    for attr in ("SCENARIOS", "CODEGEN"):
        index = cli._registry_index(attr)
        assert sorted(index) == sorted(cli._registries(attr))
    assert cli._registry_index("SCENARIOS")["ship-waypoints"] == "ship_scenarios"
    assert cli._declared_keys('X = 1\nSCENARIOS = {"a": f(1,\n  2), "b": g}\nY = 2\n',
                              "SCENARIOS") == ["a", "b"]
    assert cli._declared_keys("SCENARIOS = make()\n", "SCENARIOS") is None
    assert cli._declared_keys("SCENARIOS = {NAME: f}\n", "SCENARIOS") is None


def test_codegen_sits_below_the_model_layer():
    """gnc_sym.codegen imports no other gnc_sym module than errors (the circle codegen -> io ->
    model -> simulate -> codegen is broken: io is imported inside export_standalone)."""
    code = ("import sys, gnc_sym.codegen; "
            "print(sorted(m for m in sys.modules if m.startswith('gnc_sym')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == str(["gnc_sym", "gnc_sym.codegen", "gnc_sym.errors"])


@pytest.mark.slow
def test_solve_profile_says_where_the_time_went(cache):
    """``solve --profile`` prints start-up, each problem and the compiled-code counts on stderr
    (held back until the command succeeds) and leaves the JSON on stdout unchanged."""
    env = dict(os.environ, GNC_SYM_CACHE=str(cache), MPLBACKEND="Agg")
    probe = "import sys; from gnc_sym import cli; sys.exit(cli.main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", probe, "solve", "--problem", "1", "--json",
                           "--quiet", "--profile"], capture_output=True, text=True, env=env,
                          timeout=900, cwd=OUTSIDE)
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)
    lines = proc.stderr.splitlines()
    rows = {ln.split("  ")[1].strip(): ln for ln in lines if ln.startswith("  ") and "   " in ln}
    assert "problem 1" in rows and "total" in rows and "start-up (imports, parser)" in rows
    wall, cpu = map(float, rows["total"].split()[-2:])
    w1, c1 = map(float, rows["problem 1"].split()[-2:])
    assert 0 < w1 <= wall and 0 < c1 <= cpu
    assert any("compiled libraries:" in ln for ln in lines)


def test_an_annotated_registry_is_found_by_importing_it():
    assert cli._registry_line("SCENARIOS").search("x = 1\nSCENARIOS: dict = {'a': 1}\n")
    assert cli._declared_keys("SCENARIOS: dict = {'a': 1}\n", "SCENARIOS") is None  # -> import
    assert not cli._registry_line("SCENARIOS").search("MY_SCENARIOS = {}\n  SCENARIOS = {}\n")


@needs_cc
def test_console_exit_runs_atexit_flushes_and_keeps_the_status(tmp_path, cache):
    """``console_main`` (the ``gnc-sym`` script) ends with ``os._exit`` after the command: the
    JSON on a pipe is complete, atexit handlers still ran, a refusal still exits 2 with one line."""
    flag = tmp_path / "atexit_ran"
    code = ("import atexit, sys; from gnc_sym import cli; "
            f"atexit.register(lambda: open({str(flag)!r}, 'w').write('yes')); "
            "sys.argv = ['gnc-sym'] + sys.argv[1:]; cli.console_main()")
    env = dict(os.environ, GNC_SYM_CACHE=str(cache))
    ok = subprocess.run([sys.executable, "-c", code, "simulate", "ship-waypoints", "--steps",
                         "50", "--json"],
                        capture_output=True, text=True, env=env, cwd=OUTSIDE, timeout=300)
    bad = subprocess.run([sys.executable, "-c", code, "simulate", "no-such-scenario"],
                         capture_output=True, text=True, env=env, cwd=OUTSIDE, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["steps"] == 50 and flag.read_text() == "yes"
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and "scenario" in bad.stderr


def test_the_whole_parser_still_has_the_plugged_in_commands():
    """build_parser() (the docs' CLI reference) and a plugged-in command's own argv keep every
    subcommand; a built-in command's argv builds only the built-in ones."""
    names = lambda p: set(p._subparsers._group_actions[0].choices)  # noqa: E731
    whole = names(cli.build_parser())
    assert {"explain", "solve", "simulate"} <= whole
    assert names(cli.build_parser(["explain", "1a"])) == whole
    assert names(cli.build_parser(["simulate", "ship-waypoints"])) == set(cli.BUILTIN_COMMANDS)
