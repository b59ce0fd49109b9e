"""Fuzz suite of the command line: bad values and bad outputs for every parameter of every command.

Every drawn case must end in exit status 2 with exactly one line on stderr that names the parameter
(or flag) at fault, no traceback, and no file created or changed. The cases run in-process
(``gnc_sym.cli.main``) because every refusal is decided before any computation; the signal and crash
cases live in tests/test_reliability.py (subprocesses).

Hypothesis profiles (environment variable ``GNC_SYM_FUZZ``): ``ci`` (default: fixed seed via
``derandomize=True``, few examples, a few seconds per test) and ``long`` (random seeds, many
examples) for local runs: ``GNC_SYM_FUZZ=long pytest tests/test_fuzz.py``. See docs/reliability.md.
"""
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gnc_sym import cli
from gnc_sym.errors import ParameterError

settings.register_profile("gnc_fuzz_ci", max_examples=25, derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                 HealthCheck.too_slow])
settings.register_profile("gnc_fuzz_long", max_examples=400, derandomize=False, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                 HealthCheck.too_slow])
FUZZ = settings.get_profile("gnc_fuzz_long" if os.environ.get("GNC_SYM_FUZZ") == "long"
                            else "gnc_fuzz_ci")

pytestmark = pytest.mark.usefixtures("private_cache")

# -------------------------------------------------------------------------- what can be drawn

#: (problem, name, domain, range or None) for every numeric --set parameter of solve
SOLVE_PARAMS = [(n, name, spec[1], getattr(cli.problem_module(n), "RANGES", {}).get(name))
                for n in cli.PROBLEMS for name, spec in cli.problem_module(n).PARAMS.items()]
MATRIX_PARAMS = [(n, name) for n in cli.PROBLEMS
                 for name in getattr(cli.problem_module(n), "MATRIX_PARAMS", {})]


def _scenario_params():
    """(scenario, name, domain, range) of the scenarios' --set parameters."""
    from gnc_sym.derivations import problem2, problem3, ship_scenarios

    out = [("ship-waypoints", k, v[1], ship_scenarios.RANGES.get(k))
           for k, v in ship_scenarios.PARAMS.items()]
    for sc in ("uav-altitude", "uav-montecarlo"):
        out += [(sc, k, v[1], problem2.RANGES.get(k)) for k, v in problem2.PARAMS.items()]
    out += [("ins-kf", k, v[1], problem3.RANGES.get(k)) for k, v in problem3.PARAMS.items()]
    return out


SCENARIO_PARAMS = _scenario_params()

#: text that is not one finite number
NOT_A_NUMBER = st.sampled_from(["", " ", "abc", "1e", "0x10", "nan", "NaN", "inf", "-inf",
                                "+Infinity", "1e400", "-1e400", "1,5", "2 3", "--1", "1e+-300",
                                "[1,2]", "[[1,0],[0,1]]", "[]", "None", "True"])


def _outside(domain, rng):
    """Numbers outside the domain, or outside the physical range of the parameter."""
    bad = []
    if domain in ("positive",):
        bad += [st.just(0.0), st.just(-0.0), st.floats(-1e300, -1e-300)]
    elif domain == "nonnegative":
        bad += [st.floats(-1e300, -1e-300)]
    elif domain == "nonzero":
        bad += [st.just(0.0)]
    if rng is not None:
        lo, hi = rng[0], rng[1]
        bad.append(st.floats(hi * 1.0001, 1e300).filter(lambda v: v > hi))
        if lo > 0:
            bad.append(st.floats(1e-300, lo * 0.9999).filter(lambda v: 0 < v < lo))
    return st.one_of(*bad) if bad else st.nothing()


def _value_text(v):
    return v if isinstance(v, str) else repr(float(v))


def _bad_case(params):
    """Strategy of (owner, name, value text) with a value that must be refused."""
    def for_param(p):
        owner, name, domain, rng = p
        choices = [NOT_A_NUMBER]
        outside = _outside(domain, rng)
        if not outside.is_empty:
            choices.append(outside.map(_value_text))
        return st.tuples(st.just(owner), st.just(name), st.one_of(*choices))
    return st.sampled_from(params).flatmap(for_param)


# -------------------------------------------------------------------------- checks

def _run(argv, capsys):
    try:
        rc = cli.main(argv)
    except SystemExit as e:   # argparse refusals exit from inside parse_args
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _snapshot(folder):
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in Path(folder).rglob("*")}


def assert_refused(rc, out, err, name):
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Error in Function" not in err
    assert re.search(rf"(^|[^A-Za-z0-9_]){re.escape(name)}([^A-Za-z0-9_]|$)", lines[0]), \
        f"{name!r} not named in {lines[0]!r}"
    assert out == ""


# -------------------------------------------------------------------------- the fuzz tests

@FUZZ
@given(case=_bad_case(SOLVE_PARAMS), with_report=st.booleans())
def test_solve_refuses_every_bad_value_by_name(case, with_report, capsys, tmp_path_factory):
    n, name, value = case
    work = tmp_path_factory.mktemp("solve")
    argv = ["solve", "--problem", n, "--set", f"{name}={value}", "--json"]
    if with_report:
        argv += ["--report", str(work / "report")]
    rc, out, err = _run(argv, capsys)
    assert_refused(rc, out, err, name)
    assert list(work.iterdir()) == []   # the refused run created nothing, not even the folder


BAD_MATRICES = st.sampled_from([
    "[[1,2,0],[0,1,0],[0,0,1]]",          # not symmetric
    "[[-5,0,0],[0,-5,0],[0,0,-5]]",       # negative definite
    "[[-1,0,0],[0,-1,0],[0,0,-1]]",
    "[[1,0,0],[0,-1,0],[0,0,1]]",          # indefinite
    "[[1e-300,0,0],[0,1e-300,0],[0,0,1e-300]]",
    "[[1e300,0,0],[0,1e300,0],[0,0,1e300]]",
    "[[0,0,0],[0,1,0],[0,0,1]]",           # singular
    "[[1,0],[0,1]]", "[1,2,3]", "[[1,0,0],[0,1,0]]", "[[1,0,0],[0,1,0],[0,0,1],[1,1,1]]",
    "[[nan,0,0],[0,1,0],[0,0,1]]", "[[1,0,0],[0,1,0],[0,0,1e400]]", "[[a,b]]", "[", "[[1,0,0],",
    '[["1",0,0],[0,1,0],[0,0,1]]', "[[true,0,0],[0,1,0],[0,0,1]]",
])
BAD_DAMPING = st.sampled_from([
    "[[1e300,0,0],[0,1e300,0],[0,0,1e300]]", "[[1,0],[0,1]]", "[[nan,0,0],[0,1,0],[0,0,1]]",
    "[[1,0,0],[0,1,0]]", "[1]", "[[x]]", "[[1,0,0],[0,1,0],[0,0,1e400]]",
])


@FUZZ
@given(case=st.sampled_from(MATRIX_PARAMS), m=BAD_MATRICES, d=BAD_DAMPING)
def test_matrix_parameters_are_refused_by_name(case, m, d, capsys):
    n, name = case
    value = m if name == "M" else d
    rc, out, err = _run(["solve", "--problem", n, "--set", f"{name}={value}", "--json"], capsys)
    assert_refused(rc, out, err, name)


@FUZZ
@given(name=st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True),
       problem=st.sampled_from(cli.PROBLEMS + ("all",)))
def test_unknown_parameters_are_refused_by_name(name, problem, capsys):
    known = {k for n in cli.PROBLEMS for k in cli._known(cli.problem_module(n))}
    if name in known:
        return
    rc, out, err = _run(["solve", "--problem", problem, "--set", f"{name}=1"], capsys)
    assert_refused(rc, out, err, name)


@FUZZ
@given(case=_bad_case(SCENARIO_PARAMS), with_out=st.booleans())
def test_simulate_refuses_every_bad_value_by_name_and_writes_nothing(case, with_out, capsys,
                                                                      tmp_path_factory):
    sc, name, value = case
    work = tmp_path_factory.mktemp("sim")
    argv = ["simulate", sc, "--steps", "20", "--set", f"{name}={value}"]
    if with_out:
        argv += ["--out", str(work / "run.csv"), "--plots", str(work / "plots")]
    rc, out, err = _run(argv, capsys)
    assert_refused(rc, out, err, name)
    assert list(work.iterdir()) == []


STEPS = st.one_of(st.sampled_from(["0", "-5", "abc", "1.5", "", "1e3", "0x10", "nan"]),
                  st.integers(10 ** 11, 10 ** 15).map(str))


@FUZZ
@given(sc=st.sampled_from(["ship-waypoints", "uav-altitude", "uav-montecarlo", "ins-kf"]),
       steps=STEPS, command=st.sampled_from(["simulate", "bench"]))
def test_steps_refused_before_any_work(sc, steps, command, capsys, tmp_path_factory):
    work = tmp_path_factory.mktemp("steps")
    argv = [command, sc if command == "simulate" else "--scenario", *([] if command == "simulate"
                                                                       else [sc]),
            f"--steps={steps}"]
    if command == "simulate":
        argv += ["--out", str(work / "o.csv")]
    rc, out, err = _run(argv, capsys)
    assert_refused(rc, out, err, "steps")
    assert list(work.iterdir()) == []


def test_bench_solve_all_refuses_steps(capsys):
    rc, out, err = _run(["bench", "--scenario", "solve-all", "--steps", "1000000000000"], capsys)
    assert_refused(rc, out, err, "steps")


def test_huge_steps_refusal_gives_the_memory_figure(capsys):
    rc, out, err = _run(["simulate", "ins-kf", "--steps", str(10 ** 12)], capsys)
    assert_refused(rc, out, err, "steps")
    assert "B per step" in err and re.search(r"\d+(\.\d+)? [KMGTP]iB", err)


# -------------------------------------------------------------------------- outputs

def _existing(work):
    f = work / "keep.csv"
    f.write_text("mine\n")
    return f


OUTPUT_FAULTS = ["existing_file", "folder_as_file", "missing_folder", "nonempty_plots",
                 "plots_is_file"]


@FUZZ
@given(sc=st.sampled_from(["ship-waypoints", "uav-altitude", "uav-montecarlo", "ins-kf"]),
       fault=st.sampled_from(OUTPUT_FAULTS))
def test_simulate_output_refusals_write_nothing(sc, fault, capsys, tmp_path_factory):
    work = tmp_path_factory.mktemp("out")
    (work / "busy").mkdir()
    (work / "busy" / "note.txt").write_text("mine")
    (work / "file.txt").write_text("mine")
    keep = _existing(work)
    out, plots, needle = str(work / "new.csv"), str(work / "newplots"), None
    if fault == "existing_file":
        out, needle = str(keep), str(keep)
    elif fault == "folder_as_file":
        out, needle = str(work / "busy"), str(work / "busy")
    elif fault == "missing_folder":
        out, needle = str(work / "nodir" / "a.csv"), "nodir"
    elif fault == "nonempty_plots":
        plots, needle = str(work / "busy"), str(work / "busy")
    elif fault == "plots_is_file":
        plots, needle = str(work / "file.txt"), str(work / "file.txt")
    before = _snapshot(work)
    rc, o, err = _run(["simulate", sc, "--steps", "20", "--out", out, "--plots", plots], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert needle in err and ".tmp" not in err
    assert _snapshot(work) == before   # nothing created, nothing changed


@pytest.mark.parametrize("fault", ["file", "nonempty"])
@pytest.mark.parametrize("target", ["ship-autopilot", "uav-altitude"])
def test_codegen_output_refusals(target, fault, capsys, tmp_path):
    dest = tmp_path / "dest"
    if fault == "file":
        dest.write_text("mine")
    else:
        dest.mkdir()
        (dest / "note.txt").write_text("mine")
    before = _snapshot(tmp_path)
    rc, out, err = _run(["codegen", target, "--out", str(dest)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert ("is a file" in err) if fault == "file" else ("not empty" in err)
    assert _snapshot(tmp_path) == before


def test_report_refusal_of_nonempty_folder_before_solving(capsys, tmp_path, monkeypatch):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "note.txt").write_text("mine")

    def must_not_run(*a, **k):
        raise AssertionError("solved before refusing the output")

    monkeypatch.setattr(cli, "solve_all", must_not_run)
    before = _snapshot(tmp_path)
    rc, out, err = _run(["solve", "--problem", "4", "--report", str(busy)], capsys)
    assert rc == 2 and "not empty" in err and len(err.strip().splitlines()) == 1
    assert _snapshot(tmp_path) == before


def test_montecarlo_refuses_existing_csv_before_running(capsys, tmp_path, monkeypatch):
    """The issue's case: `simulate uav-montecarlo --out a.csv --plots newP` with a.csv existing."""
    from gnc_sym.derivations import problem2

    def must_not_run(*a, **k):
        raise AssertionError("the Monte Carlo ran before the refusal")

    monkeypatch.setattr(problem2, "monte_carlo_robustness", must_not_run)
    a = tmp_path / "a.csv"
    a.write_text("mine\n")
    before = _snapshot(tmp_path)
    rc, out, err = _run(["simulate", "uav-montecarlo", "--out", str(a), "--plots",
                         str(tmp_path / "newP")], capsys)
    assert rc == 2 and "exists" in err and "--force" in err
    assert _snapshot(tmp_path) == before


def test_altitude_with_nonempty_plots_writes_no_csv(capsys, tmp_path, monkeypatch):
    """The issue's case: `simulate uav-altitude --out new.csv --plots P` with P non-empty."""
    from gnc_sym.derivations import problem2

    monkeypatch.setattr(problem2, "run_altitude_step",
                        lambda *a, **k: (_ for _ in ()).throw(AssertionError("ran")))
    P = tmp_path / "P"
    P.mkdir()
    (P / "x.png").write_bytes(b"mine")
    before = _snapshot(tmp_path)
    rc, out, err = _run(["simulate", "uav-altitude", "--out", str(tmp_path / "new.csv"),
                         "--plots", str(P)], capsys)
    assert rc == 2 and "not empty" in err
    assert _snapshot(tmp_path) == before and not (tmp_path / "new.csv").exists()


def test_json_of_a_refused_value_is_nothing_and_valid_json_otherwise(capsys):
    """An extreme value inside the range: exit 0 and strict JSON (no NaN/Infinity tokens)."""
    import json

    rc, out, err = _run(["solve", "--problem", "4", "--set", "thrust_4b=1e8", "--json"], capsys)
    assert rc == 0, err
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))

    def finite(x):
        if isinstance(x, float):
            assert math.isfinite(x)
        elif isinstance(x, dict):
            for v in x.values():
                finite(v)
        elif isinstance(x, list):
            for v in x:
                finite(v)
    finite(doc)


# -------------------------------------------------------------------------- the issue's own cases

I3 = "[[{0},0,0],[0,{0},0],[0,0,{0}]]"


@pytest.mark.parametrize("problem,name,value", [
    ("1", "K", "1e300"), ("1", "K", "-1e300"), ("1", "K", "1e-300"), ("1", "U", "1e300"),
    ("1", "U", "1e-300"), ("1", "zeta", "1e300"), ("1", "omega_b", "1e300"),
    ("1", "omega_b", "1e-300"), ("1", "y_e_max", "1e300"), ("1", "y_e_max", "1e-300"),
    ("1", "z_max", "1e300"), ("1", "z_max", "1e-300"), ("1", "delta_max_deg", "1e300"),
    ("1", "delta_max_deg", "1e-300"), ("1", "T", "1e-3"),
    ("2", "k1", "1e-300"), ("2", "k1", "1e300"), ("2", "h_d", "1e300"), ("2", "Va", "1e300"),
    ("2", "Va", "1e-300"), ("2", "Va", "340"),
    ("3", "omega_ins", "1e-300"), ("3", "omega_ins", "1e300"), ("3", "zeta_ins", "1e300"),
    ("3", "omega_ins", "100"), ("3", "M", I3.format("1e-300")), ("3", "D", I3.format("1e300")),
    ("3", "M", "[[1,2,0],[0,1,0],[0,0,1]]"), ("3", "M", I3.format(-5)), ("3", "M", I3.format(-1)),
    ("4", "D_prop_4b", "1e300"), ("4", "D_prop_4b", "1e-300"), ("4", "omega_n_4c", "1e300"),
    ("4", "omega_n_4c", "100"), ("4", "d_4c", "1e300"), ("4", "d_4c", "-1e300"),
])
def test_issue_cases_are_refused_by_name(problem, name, value, capsys):
    rc, out, err = _run(["solve", "--problem", problem, "--set", f"{name}={value}", "--json"],
                        capsys)
    assert_refused(rc, out, err, name)


@FUZZ
@given(name=st.from_regex(r"[a-z][a-z0-9-]{0,15}", fullmatch=True),
       command=st.sampled_from(["simulate", "bench", "codegen"]))
def test_unknown_scenarios_and_targets_are_refused(name, command, capsys, tmp_path_factory):
    known = set(cli._registries("SCENARIOS")) | set(cli._registries("CODEGEN"))
    if name in known:
        return
    work = tmp_path_factory.mktemp("unknown")
    argv = {"simulate": ["simulate", name], "bench": ["bench", "--scenario", name],
            "codegen": ["codegen", name, "--out", str(work / "c")]}[command]
    rc, out, err = _run(argv, capsys)
    assert_refused(rc, out, err, "scenario")
    assert name in err and list(work.iterdir()) == []


def test_force_does_not_let_a_folder_be_overwritten_as_a_file(capsys, tmp_path):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "note.txt").write_text("mine")
    before = _snapshot(tmp_path)
    rc, out, err = _run(["simulate", "ship-waypoints", "--steps", "20", "--out", str(busy),
                         "--force"], capsys)
    assert rc == 2 and "is a folder" in err and ".tmp" not in err
    assert _snapshot(tmp_path) == before


# -------------------------------------------------------------------------- the checker's parser
# (issue 23): every expression is bounded before SymPy evaluates it; refusals name the matrix

#: texts that must be refused quickly, each with a word of the rule it breaks
BAD_ENTRIES = [("10**10**10", "exponent"), ("9**9**9", "exponent"), ("T**(10**9)", "exponent"),
               ("(T+1)**100000", "exponent"), ("T**-100", "exponent"),
               ("2**5000", "exponent"), ("2**2000", "floating-point"), ("1e999", "finite"),
               ("-1e999", "finite"), ("1e309*0", "finite"), ("T,", "trailing comma"),
               ("[[0,U,0],[0,0,1],[0,0,T,]]", "trailing comma"), ("1/(T-T)", "zero"),
               ("10**300*10**300", "floating-point"), ("9" * 50, "digits"),
               ("+".join(["sin(T)"] * 700), "too large"),
               ("sin(" * 45 + "T" + ")" * 45, "nested")]


@pytest.mark.parametrize("text,rule", BAD_ENTRIES, ids=[r for _t, r in BAD_ENTRIES])
def test_checker_refuses_unbounded_or_non_finite_entries(text, rule, capsys):
    rc, out, err = _run(["check", "cross-track", f"--A={text}"], capsys)
    assert_refused(rc, out, err, "A")
    assert rule in err


@FUZZ
@given(base=st.sampled_from(["2", "10", "T", "(T+1)", "U", "9**9", "pi"]),
       exp=st.integers(4097, 10 ** 12), sign=st.sampled_from(["", "-"]),
       where=st.sampled_from(["{e}", "[[0,U,0],[0,0,1],[0,0,{e}]]", "[0,0,{e}]"]))
def test_checker_bounds_every_exponent(base, exp, sign, where, capsys):
    from gnc_sym import checking

    e = f"{base}**({sign}{exp})"
    syms = checking.param_symbols(__import__("gnc_sym.models.registry", fromlist=["x"])
                                  .build("cross-track"))
    with pytest.raises(ParameterError, match="'A'.*(exponent|floating-point)"):
        checking.parse_matrix(where.format(e=e), syms, "A")


@FUZZ
@given(mant=st.floats(1, 9.99), exp=st.integers(309, 100000), neg=st.booleans(),
       times=st.sampled_from(["", "*0", "*T", "-T"]))
def test_checker_refuses_non_finite_literals_by_entry(mant, exp, neg, times, capsys):
    lit = f"{'-' if neg else ''}{mant:.3f}e{exp}{times}"
    rc, out, err = _run(["check", "cross-track", "--B", f"[0, 0, {lit}]"], capsys)
    assert_refused(rc, out, err, "B")
    assert "entry (2, 0)" in err and "finite" in err


@FUZZ
@given(n=st.integers(2, 120))
def test_checker_long_sums_and_products_are_no_recursion_error(n, capsys):
    """A sum of n equal terms -1/(n T) is the model's -1/T: identical, whatever n; a product
    of up to 64 T's is T**n (sizes under the bounds are accepted, not refused)."""
    from gnc_sym import checking
    from gnc_sym.models import registry

    s = "+".join([f"-1/({n}*T)"] * n)
    res = checking.check_linearisation(registry.build("cross-track"),
                                       {"A": f"[[0,U,0],[0,0,1],[0,0,{s}]]"}, [0, 0, 0], [0],
                                       symbolic_fixed={"chi_p": 0.0})["check"]
    assert res["equal"] and res["verdict"] == "identical"
    prod = "*".join(["T"] * min(n, 64))
    syms = checking.param_symbols(registry.build("cross-track"))
    T = syms["T"]
    assert checking.parse_expression(prod, syms, "A") == T ** min(n, 64)


# -------------------------------------------------------------------------- the checker's verdict

def _check_json(capsys, *args):
    import json

    rc, out, err = _run(["check", "cross-track", *args, "--json"], capsys)
    assert rc == 0, err
    return json.loads(out)["check"]


@pytest.mark.parametrize("entry,eps", [("-1/T+1e-9", 1e-9), ("-1/T+1e-12", 1e-12)])
def test_check_near_miss_is_within_tolerance_not_identical(entry, eps, capsys):
    """-1/T + eps differs from -1/T as an expression: "within_tolerance", with the gap at the
    largest T tried; at T the relative gap is eps / (1/T) = eps T (worked by hand)."""
    c = _check_json(capsys, "--A", f"[[0,U,0],[0,0,1],[0,0,{entry}]]")
    e = c["entries"][8]
    assert c["equal"] is True and c["verdict"] == "within_tolerance"
    assert e["verdict"] == "within_tolerance" and e["points"] >= 20
    # the points tried include T = 2 and stay within T <= 11: 2 eps <= gap <= 11 eps
    assert 2 * eps * (1 - 1e-3) <= e["max_rel_gap"] <= 11 * eps * (1 + 1e-3)  # doubles
    assert c["max_rel_gap"] == e["max_rel_gap"]
    assert all(x["verdict"] == "identical" for x in c["entries"][:8])
    rc, out, _err = _run(["check", "cross-track", "--A", f"[[0,U,0],[0,0,1],[0,0,{entry}]]"],
                         capsys)
    assert rc == 0 and out.startswith("equal within rtol") and "not shown identical" in out
    assert "A[2,2]" in out and "largest relative gap" in out


def test_check_relative_near_miss_and_identical_and_different(capsys):
    c = _check_json(capsys, "--A", "[[0,U,0],[0,0,1],[0,0,-(1+1e-10)/T]]")
    assert c["verdict"] == "within_tolerance"
    assert c["max_rel_gap"] == pytest.approx(1e-10, rel=1e-6)   # (1+1e-10)/T vs 1/T
    c = _check_json(capsys, "--A", "[[0,U,0],[0,0,1],[0,0,-1/T]]")
    assert c["verdict"] == "identical" and c["max_rel_gap"] == 0
    assert c["entries"][8]["points"] == 0     # proved, not sampled
    c = _check_json(capsys, "--A", "[[0,U,0],[0,0,1],[0,0,-1/T+1e-3]]")
    assert c["verdict"] == "different" and c["equal"] is False and c["counterexample"]
    # a number: identical only when it is the model's double exactly
    c = _check_json(capsys, "--set", "T=4", "--A", "[[0,10,0],[0,0,1],[0,0,-0.25]]")
    assert c["verdict"] == "identical" and c["rtol"] == 1e-6 and c["atol"] == 1e-9
    c = _check_json(capsys, "--set", "T=4", "--A", "[[0,10,0],[0,0,1],[0,0,-0.2500000001]]")
    assert c["verdict"] == "within_tolerance"
    assert c["max_rel_gap"] == pytest.approx(1e-10 / 0.25, rel=1e-4)


# -------------------------------------------------------------------------- the Python API
# (issue 23, class 9): mistakes refused by name with a GncError, never a foreign exception

def _boat():
    from gnc_sym.model import Model

    m = Model("boat")
    r = m.state("r")
    d = m.input("delta")
    T = m.param("T", 2.0, domain="positive")
    m.set_dynamics(r=(d - r) / T)
    m.output("r_m", r)
    return m, r


@pytest.mark.parametrize("name", [None, 123, "", "  ", 1.5, ["boat"]])
def test_model_name_must_be_a_string(name):
    from gnc_sym.errors import ModelError
    from gnc_sym.model import Model

    with pytest.raises(ModelError, match="name"):
        Model(name)


def test_outputs_twice_or_named_like_a_variable_are_refused():
    from gnc_sym.errors import ModelError

    m, r = _boat()
    for name, what in [("r_m", "twice"), ("r", "state"), ("delta", "input"), ("T", "parameter")]:
        with pytest.raises(ModelError, match=what):
            m.output(name, r)
    assert m.output_names == ["r_m"]


@FUZZ
@given(c=st.sampled_from([math.inf, -math.inf, math.nan]), op=st.sampled_from(["*", "+", "/"]))
def test_non_finite_constants_in_dynamics_are_refused(c, op):
    from gnc_sym.errors import ModelError
    from gnc_sym.model import Model

    m = Model("b2")
    x = m.state("x")
    e = {"*": c * x, "+": x + c, "/": x / c if c == c else x * c}[op]
    with pytest.raises(ModelError, match="not finite"):
        m.set_dynamics(x=e)


def test_simulate_refuses_what_is_not_a_step_by_name():
    import casadi as ca

    from gnc_sym.simulate import simulate

    a = ca.SX.sym("a")
    four = ca.Function("four", [a, ca.SX.sym("b"), ca.SX.sym("c"), ca.SX.sym("d")], [a])
    for step, rule in [("f", "must be a Step"), (None, "must be a Step"), (four, "4 inputs"),
                       (ca.Function("g", [xx := ca.SX.sym("x", 2)], [xx[0]]), "differs")]:
        with pytest.raises(ParameterError, match=f"'step'.*{rule}"):
            simulate(step, [0.0, 0.0], 10)


def test_simulate_checks_memory_before_allocating(monkeypatch):
    from gnc_sym.simulate import simulate

    m, _r = _boat()
    monkeypatch.setenv("GNC_SYM_MEMORY", str(2 ** 30))
    with pytest.raises(ParameterError, match="'N'.*memory"):
        simulate(m.step(0.1), {"r": 0.0}, 10 ** 12)


@pytest.mark.parametrize("call,name", [
    (lambda d: d.lqr(np.eye(2), [[0], [1]], np.eye(3), 1), "Q"),
    (lambda d: d.lqr([[0, 1], [0, 0]], [[0], [1], [0]], np.eye(2), 1), "B"),
    (lambda d: d.lqr([[np.nan, 1], [0, 0]], [[0], [1]], np.eye(2), 1), "A"),
    (lambda d: d.lqr([[0, 1], [0, 0]], [[0], [1]], [[np.inf, 0], [0, 1]], 1), "Q"),
    (lambda d: d.lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), [[np.nan]]), "R"),
    (lambda d: d.lqr(np.ones((2, 3)), [[0], [1]], np.eye(2), 1), "A"),
    (lambda d: d.place([[0, 1], [0, 0]], [[0], [1]], [-1 + 1j, -2]), "poles"),
    (lambda d: d.place([[0, 1], [0, 0]], [[0], [1]], [-1 + 1j, -1 + 1j]), "poles"),
    (lambda d: d.place([[0, 1], [0, 0]], [[0], [1]], [-1, np.inf]), "poles"),
    (lambda d: d.place([[0, 1], [0, 0]], [[0], [1]], [-1]), "poles"),
])
def test_design_inputs_are_checked_by_name(call, name):
    from gnc_sym import design

    with pytest.raises(ParameterError) as e:
        call(design)
    assert e.value.name == name and "\n" not in str(e.value)


def test_place_accepts_conjugate_pairs():
    """A double integrator placed at -1 ± 1j: s² + 2s + 2, so K = [2, 2] (by hand)."""
    from gnc_sym import design

    K = design.place([[0, 1], [0, 0]], [[0], [1]], [-1 + 1j, -1 - 1j])
    assert K == pytest.approx(np.array([[2.0, 2.0]]), abs=1e-12)


@pytest.mark.parametrize("Phi,name", [(np.ones((2, 3)), "Phi"), ([[np.nan, 0], [0, 1]], "Phi"),
                                      (np.eye(3), "Gamma")])
def test_kalman_filter_matrices_are_checked_by_name(Phi, name):
    from gnc_sym import estimation

    with pytest.raises(ParameterError) as e:
        estimation.discrete_kalman_filter(Phi, np.zeros((2, 1)), [[1, 0]], np.eye(2), [1])
    assert e.value.name == name


def test_linearisation_checks_the_operating_point():
    from gnc_sym import checking
    from gnc_sym.models import registry

    m = registry.build("nomoto")
    with pytest.raises(ParameterError, match="'x0'.*1 entries"):
        checking.linearisation(m, [0, 0, 0, 0], [0])
    with pytest.raises(ParameterError, match="'x0'.*finite"):
        checking.linearisation(m, [np.nan], [0])
    with pytest.raises(ParameterError, match="'u0'"):
        checking.linearisation(m, [0], [])


@pytest.mark.parametrize("bad", [math.nan, math.inf, "abc"])
def test_trim_refuses_non_finite_fixed_values(bad):
    from gnc_sym.trim import trim

    m, _r = _boat()
    with pytest.raises(ParameterError, match="'r'.*finite"):
        trim(m, ["delta"], ["r"], fixed={"r": bad})


# -------------------------------------------------------------------------- results that look right
# (issue 23, class 7)

def test_ud_update_keeps_a_bad_prior_visible():
    """Bierman's update factorises P; the pivot clamp must not turn a NaN or an indefinite
    prior into a valid-looking posterior. Joseph: P = NaN stays NaN."""
    import casadi as ca

    from gnc_sym import estimation

    args = (np.eye(2), np.zeros((2, 1)), [[1, 0]], 0.01 * np.eye(2), [2.0])
    ud = estimation.discrete_kalman_filter(*args, update="ud")
    jo = estimation.discrete_kalman_filter(*args)
    upd = lambda kf, P: [np.array(v) for v in kf.update([1, 1], P, [0], [0], ca.DM(0, 1), [1])]
    for P in (np.full((2, 2), np.nan), np.diag([1.0, np.nan])):
        assert np.isnan(upd(jo, P)[1]).any()
        x, Pp = upd(ud, P)
        assert np.isnan(Pp).all() and np.isnan(x).all()
    x, Pp = upd(ud, -np.eye(2))          # not PSD: Joseph gives -2 (visible), ud now NaN
    assert np.isnan(Pp).all()
    assert upd(jo, -np.eye(2))[1][0, 0] == pytest.approx(-2.0)   # -1 + 1/(r-1)... by hand: -2
    # a good prior is unchanged by the check: P = I, r = 2: P+ = diag(1 - 1/3, 1) = diag(2/3, 1)
    x, Pp = upd(ud, np.eye(2))
    assert Pp == pytest.approx(np.diag([2 / 3, 1.0]), abs=1e-15)
    assert x.ravel() == pytest.approx([1 - 1 / 3, 1.0], abs=1e-15)


def test_trim_tolerance_is_relative(capsys):
    """uav-altitude-loop at h_d = 1e6 m: Newton's floor is ~eps * 1e6; the trim is found."""
    import json

    rc, out, err = _run(["linearise", "uav-altitude-loop", "--trim", "--set", "h_d=1e6",
                         "--json"], capsys)
    assert rc == 0, err
    x0 = json.loads(out)["linearise"]["x0"]
    assert x0["h"] == pytest.approx(1e6, rel=1e-9) and x0["h_ref"] == pytest.approx(1e6)


# -------------------------------------------------------------------------- sizes and ranges
# (issue 23, class 4): parameters silently ignored or extreme are refused before any work

@pytest.mark.parametrize("argv,name", [
    (["nomoto", "--vessel", "mariner", "--set", "V_c=1"], "V_c"),
    (["nomoto", "--set", "beta_c=0.3"], "beta_c"),
    (["nomoto", "--set", "U0=1e-300"], "U0"), (["nomoto", "--set", "U0=1e300"], "U0"),
    (["nomoto", "--set", "L=1e-300"], "L"),
    (["manoeuvre", "turning-circle", "--set", "h=1e-6"], "h"),
    (["manoeuvre", "zigzag", "--set", "h=10"], "h"),
    (["manoeuvre", "turning-circle", "--set", "delta_dot_max=1e-9"], "delta_dot_max"),
    (["manoeuvre", "turning-circle", "--set", "T_delta=1e9"], "T_delta"),
    (["identify", "nomoto", "--set", "sample=1e-3"], "sample"),
    (["identify", "nomoto", "--set", "reversals=1e9"], "reversals"),
])
def test_mariner_extremes_and_ignored_parameters_are_refused(argv, name, capsys, monkeypatch):
    from gnc_sym.derivations import mariner

    def boom(*a, **k):
        raise AssertionError("the run started")
    monkeypatch.setattr(mariner, "_run_until", boom)
    monkeypatch.setattr(mariner, "nomoto_symbolic", boom)
    rc, out, err = _run([*argv, "--json"], capsys)
    assert_refused(rc, out, err, name)


@FUZZ
@given(U0=st.one_of(st.floats(1e-300, 0.49), st.floats(15.01, 1e300)),
       kind=st.sampled_from(["nomoto", "turning-circle", "zigzag", "identify"]))
def test_mariner_speed_outside_its_range_is_refused(U0, kind, capsys):
    argv = {"nomoto": ["nomoto"], "identify": ["identify", "nomoto"]}.get(kind,
                                                                          ["manoeuvre", kind])
    rc, out, err = _run([*argv, "--set", f"U0={U0!r}", "--json"], capsys)
    assert_refused(rc, out, err, "U0")


def test_check_work_names_the_estimate_and_the_limit(monkeypatch):
    from gnc_sym.io import check_work

    monkeypatch.setenv("GNC_SYM_MEMORY", str(2 ** 30))
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "60")
    with pytest.raises(ParameterError, match=r"'runs'.*2 GiB.*1 GiB"):
        check_work("runs", "many runs", nbytes=2 * 2 ** 30, seconds=1, force_large=True)
    with pytest.raises(ParameterError, match=r"'runs'.*2 h.*60 s"):
        check_work("runs", "many runs", nbytes=1, seconds=7200)
    check_work("runs", "many runs", nbytes=1, seconds=7200, force_large=True)   # lifted
    with pytest.raises(ParameterError, match="forever"):
        check_work("steps", "x", seconds=math.inf)


@settings(FUZZ, max_examples=min(FUZZ.max_examples, 6))   # each builds the scenario's loop
@given(runs=st.integers(10 ** 9, 10 ** 13), scenario=st.sampled_from(["ship-waypoints",
                                                                       "uav-altitude"]))
def test_montecarlo_sizes_are_refused_before_any_run(runs, scenario, capsys, monkeypatch):
    """runs x stored values beyond half the memory: refused by name with the figure, and the
    sweep is never entered (it would fail the test)."""
    from gnc_sym import sweep

    def boom(*a, **k):
        raise AssertionError("the sweep started")
    monkeypatch.setattr(sweep, "sweep", boom)
    monkeypatch.setenv("GNC_SYM_MEMORY", str(2 ** 32))
    rc, out, err = _run(["montecarlo", scenario, "--runs", str(runs)], capsys)
    assert_refused(rc, out, err, "runs")
    assert "half the memory" in err


@settings(FUZZ, max_examples=min(FUZZ.max_examples, 6))   # each builds the scenario's loop
@given(steps=st.integers(10 ** 9, 10 ** 12), force=st.booleans())
def test_montecarlo_long_runs_are_refused_before_any_run(steps, force, capsys, monkeypatch):
    """A billion steps or more: beyond the time limit (refused unless --force-large), and with
    --force-large still refused when the stored values exceed the memory budget; in one line,
    and the sweep is never entered."""
    from gnc_sym import sweep

    def boom(*a, **k):
        raise AssertionError("the sweep started")
    monkeypatch.setattr(sweep, "sweep", boom)
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "1")
    if force:
        monkeypatch.setenv("GNC_SYM_MEMORY", "10")
    else:                       # (the fixture outlives one example)
        monkeypatch.delenv("GNC_SYM_MEMORY", raising=False)
    rc, out, err = _run(["montecarlo", "ship-waypoints", "--runs", "1", "--steps", str(steps),
                         *(["--force-large"] if force else [])], capsys)
    assert_refused(rc, out, err, "runs")
    assert ("half the memory" if force else "would take about") in err


@FUZZ
@given(N=st.integers(10 ** 10, 10 ** 15), runs=st.integers(1, 10 ** 6))
def test_python_sweep_checks_sizes_like_the_cli(N, runs, monkeypatch):
    """sweep.sweep() from Python: the same refusal, before anything is built; force_large=True
    never lifts the memory budget."""
    from gnc_sym import sweep
    from gnc_sym.model import Model

    m = Model("decay")
    x = m.state("x")
    m.set_dynamics(x=-m.param("k", 1.0, domain="positive") * x)
    prob = sweep.SweepProblem(name="decay", step=m.step(0.1), x0={"x": 1.0}, N=N,
                              params={"k": 1.0},
                              vary={"k": sweep.Uniform(0.5, 1.5)})
    monkeypatch.setattr(sweep, "build_artefact", lambda *a: pytest.fail("built"))
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "1")
    monkeypatch.delenv("GNC_SYM_MEMORY", raising=False)      # (the fixture outlives one example)
    with pytest.raises(ParameterError, match=r"'runs, steps'.*would take about.*the limit is 1 s"):
        sweep.sweep(prob, runs, progress=False)
    monkeypatch.setenv("GNC_SYM_MEMORY", "10")
    with pytest.raises(ParameterError, match=r"'runs'.*half the memory"):
        sweep.sweep(prob, runs, progress=False, force_large=True)


@FUZZ
@given(timeout=st.sampled_from(["inf", "-inf", "nan", "0", "-1", "1e9", "", "abc", "1e400"]))
def test_montecarlo_timeout_is_parsed_and_checked(timeout, capsys):
    rc, out, err = _run(["montecarlo", "ship-waypoints", "--runs", "2",
                         f"--timeout={timeout}"], capsys)
    assert_refused(rc, out, err, "timeout")


@FUZZ
@given(values=st.lists(st.sampled_from(["1", "2.5", "", " ", "3"]), min_size=2, max_size=5)
       .filter(lambda v: any(not x.strip() for x in v)))
def test_montecarlo_grid_with_an_empty_value_is_refused(values, capsys):
    rc, out, err = _run(["montecarlo", "ship-waypoints", "--runs", "2", "--grid",
                         "T=" + ",".join(values)], capsys)
    assert_refused(rc, out, err, "T")
