"""gnc_sym.fmu without a compiler: the FmuSystem's functions, variables, start values, XML and C
table against values worked by hand (a numpy RK4 typed again, the FMI 2.0 attribute rules) --
the survivors of its mutation session (docs/testing.md) turned into tests.
"""
import sys
import xml.etree.ElementTree as ET

import casadi as ca
import numpy as np
import pytest

from gnc_sym import fmu
from gnc_sym.codegen import CompileError
from gnc_sym.errors import OutputExistsError, ParameterError
from gnc_sym.model import Model
from test_mut_simulate import rk4_np   # Butcher's RK4 typed in numpy (tests/), not the engine's


def counter():
    """x' = z + u (z sampled), z+ = z - k x; output y = x u; x in m, z and u in m/s."""
    m = Model("ctr")
    x = m.state("x", "m", doc="position")
    z = m.state("z", "m/s")
    u = m.input("u", "m/s")
    k = m.param("k", 0.5, "1/s", "positive", doc="gain")
    c = m.param("c", 0.0, "", "nonnegative")
    m.set_dynamics(x=z + u - c * x, z=0 * z)
    m.set_update(z=z - k * x)
    m.output("y", x * u, "m2/s")
    return m


def system(**kw):
    return fmu.FmuSystem.from_model(counter(), 0.2, x0={"x": 1.5, "z": -0.25}, u0=[0.75], **kw)


def test_from_model_splits_continuous_and_sampled_states_and_keeps_start_values():
    s = system()
    assert [n for _, n, _ in s.variables] == ["x", "z", "u", "k", "c", "h", "y"]
    kinds = [k for k, _, _ in s.variables]
    assert kinds == ["xc", "xd", "u", "p", "p", "h", "y"]
    starts = {n: o for _, n, o in s.variables}
    assert starts["x"].start == 1.5 and starts["z"].start == -0.25 and starts["u"].start == 0.75
    assert starts["k"].default == 0.5 and starts["h"].default == 0.2 and starts["h"].fixed
    assert starts["x"].doc == "position" and starts["y"].unit == "m2/s"
    assert s.param_defaults() == {"k": 0.5, "c": 0.0, "h": 0.2}


def test_the_step_function_is_rk4_then_the_sample_at_the_end():
    F = system().functions()
    xc, xd, u, p, h = 1.5, -0.25, 0.75, [0.4, 0.1], 0.2
    # z and u held over the step: x' = z + u - c x
    x1 = float(rk4_np(lambda x: xd + u - 0.1 * x, np.array(xc), h))
    xc_next, xd_next = F["step"](xc, xd, u, p, h)
    assert float(xc_next) == pytest.approx(x1, rel=1e-15)
    assert float(xd_next) == pytest.approx(xd - 0.4 * x1, rel=1e-15)   # sampled at x(t + h)
    assert float(F["rhs"](xc, xd, u, p)) == pytest.approx(-0.25 + 0.75 - 0.15, rel=1e-15)
    assert float(F["sample"](xc, xd, u, p)) == pytest.approx(-0.25 - 0.6, rel=1e-15)
    assert float(F["out"](xc, xd, u, p)) == pytest.approx(1.5 * 0.75, rel=1e-15)
    # J = d(xdot, y)/d(xc, u): [[-c, 1], [u, x]]
    np.testing.assert_allclose(np.array(F["jac"](xc, xd, u, p)), [[-0.1, 1.0], [0.75, 1.5]],
                               rtol=1e-15)
    # no rules: check(p) gives no value (a 0 would read as a broken rule, c > 0 required)
    assert np.array(F["check"](p)).size == 0 and F["check"].size_out(0) == (0, 1)
    assert [f.name() for f in F.values()] == ["ctr_rhs", "ctr_sample", "ctr_out", "ctr_rk4",
                                              "ctr_check", "ctr_jac"]


def test_held_signal_becomes_a_sampled_state_seeing_the_updated_states():
    """A loop with a held control: u = -g (x - w), w sampled with w+ = w + 1."""
    from gnc_sym.model import interconnect

    plant = Model("pl")
    x = plant.state("x")
    u = plant.input("u")
    plant.set_dynamics(x=u)
    ctrl = Model("ct")
    w = ctrl.state("w")
    xm = ctrl.input("x")
    g = ctrl.param("g", 2.0)
    ctrl.set_dynamics(w=0 * w)
    ctrl.set_update(w=w + 1.0)
    ctrl.output("u", -g * (xm - w))
    loop = interconnect([plant, ctrl], name="lp")
    s = fmu.FmuSystem.from_model(loop, 0.1, x0={"x": 0.5, "w": 0.0}, hold=["u"])
    assert [n for k, n, _ in s.variables if k == "xd"] == ["w", "u"]
    F = s.functions()
    # at the sample: w+ = w + 1 = 1, u+ = -2 (x - w+) = -2 (0.5 - 1) = 1
    np.testing.assert_allclose(np.array(F["sample"](0.5, [0.0, 7.0], [], 2.0)).ravel(), [1.0, 1.0])
    # between samples x' = u (held, here 7)
    assert float(F["rhs"](0.5, [0.0, 7.0], [], 2.0)) == 7.0
    with pytest.raises(Exception, match="cannot hold 'v'"):
        fmu.FmuSystem.from_model(loop, 0.1, hold=["v"])


def test_start_vectors_of_the_wrong_length_are_refused_by_name():
    with pytest.raises(ParameterError, match="parameter 'x0': must have 2 values"):
        fmu.FmuSystem.from_model(counter(), 0.2, x0=[1.0])
    with pytest.raises(ParameterError, match="parameter 'u0': must have 1 values"):
        fmu.FmuSystem.from_model(counter(), 0.2, u0=[1.0, 2.0])
    s = fmu.FmuSystem.from_model(counter(), 0.2, x0=[3.0, 4.0])
    assert [o.start for _, _, o in s.variables[:3]] == [3.0, 4.0, 0.0]


def test_with_params_checks_names_domains_and_the_step():
    s = system()
    t = s.with_params({"k": 2.0, "h": 0.05})
    assert t.param_defaults() == {"k": 2.0, "c": 0.0, "h": 0.05}
    assert s.param_defaults()["k"] == 0.5            # a copy
    with pytest.raises(ParameterError, match="parameter 'kk': unknown parameter of FMU 'ctr'"):
        s.with_params({"kk": 1.0})
    with pytest.raises(ParameterError, match="parameter 'k': must be > 0"):
        s.with_params({"k": 0.0})
    with pytest.raises(ParameterError, match="parameter 'c': must be >= 0"):
        s.with_params({"c": -1e-9})
    with pytest.raises(ParameterError, match="parameter 'h': must be > 0"):
        s.with_params({"h": 0.0})


def test_rules_refuse_the_first_broken_one_at_the_default():
    a = ca.SX.sym("a")
    b = ca.SX.sym("b")
    xs = ca.SX.sym("x")
    mk = lambda A, B: fmu.FmuSystem(  # noqa: E731
        "r", [(xs, fmu.Signal("x"))], [], [],
        [(a, fmu.Parameter("a", A)), (b, fmu.Parameter("b", B))], -a * xs,
        rules=[fmu.Rule("a", a - 1.0, "must be more than 1"),
               fmu.Rule("b", b - a, "must be more than a")])
    mk(2.0, 3.0).check_rules()
    with pytest.raises(ParameterError, match="parameter 'a': must be more than 1"):
        mk(1.0, 3.0).check_rules()                   # c = 0 is not > 0
    with pytest.raises(ParameterError, match="parameter 'b': must be more than a"):
        mk(2.0, 1.5).check_rules()
    with pytest.raises(ParameterError, match="parameter 'b': must be more than a"):
        mk(2.0, 3.0).with_params({"b": 2.0})
    c = np.array(mk(2.0, 3.0).functions()["check"]([2.0, 5.0])).ravel()
    np.testing.assert_allclose(c, [1.0, 3.0])


def test_constructor_refusals_name_what_is_wrong():
    x, z, p = ca.SX.sym("x"), ca.SX.sym("z"), ca.SX.sym("p")
    with pytest.raises(ParameterError, match="twice: x"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [], [(p, fmu.Parameter("x", 1.0))], x)
    with pytest.raises(ParameterError, match="twice: h"):
        fmu.FmuSystem("d", [(x, fmu.Signal("h"))], [], [], [], x)
    with pytest.raises(ParameterError, match="parameter 'p': domain must be one of"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [], [(p, fmu.Parameter("p", 1.0, domain="pos"))], x)
    with pytest.raises(ParameterError, match="parameter 'p': must be > 0"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [],
                      [(p, fmu.Parameter("p", -1.0, domain="positive"))], x)
    with pytest.raises(ValueError, match="xdot has 2 elements for 1 states"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [], [], ca.vertcat(x, x))
    with pytest.raises(ValueError, match="sampled states need a sample expression"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [(z, fmu.Signal("z"))], [], [], x)
    with pytest.raises(ValueError, match="sample has 2 elements for 1 sampled states"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [(z, fmu.Signal("z"))], [], [], x,
                      sample=ca.vertcat(z, z))
    with pytest.raises(ParameterError, match="parameter 'h': must be > 0"):
        fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [], [], x, h=0.0)


def _xml(kind, s=None, stop_time=None):
    s = s or system()
    root = ET.fromstring(fmu.model_description(s, kind, "{g}", stop_time).encode())
    return root, {v.get("name"): v for v in root.iter("ScalarVariable")}


@pytest.mark.parametrize("kind", ["CS", "ab", "", "mx"])
def test_model_description_refuses_a_kind_other_than_cs_or_me(kind):
    with pytest.raises(ParameterError, match="parameter 'kind': must be 'cs' or 'me'"):
        fmu.model_description(system(), kind, "{g}")


@pytest.mark.parametrize("kind", fmu.KINDS)
def test_model_description_variables_by_the_fmi_rules(kind):
    root, v = _xml(kind)
    refs = {n: int(e.get("valueReference")) for n, e in v.items()}
    assert [n for n in refs if not n.startswith("der(")] == ["x", "z", "u", "k", "c", "h", "y"]
    assert [refs[n] for n in ("x", "z", "u", "k", "c", "h", "y")] == list(range(7))
    assert v["x"].get("variability") == "continuous" and v["x"].get("causality") == "output"
    assert v["z"].get("variability") == "discrete" and v["z"].get("initial") == "exact"
    assert v["u"].get("causality") == "input" and v["u"].find("Real").get("start") == "0.75"
    assert v["x"].find("Real").get("start") == "1.5" and v["x"].get("description") == "position"
    assert v["k"].get("variability") == "tunable" and v["h"].get("variability") == "fixed"
    assert v["k"].get("description") == "gain (domain: > 0)"
    assert v["c"].get("description") == "domain: >= 0" and v["c"].find("Real").get("min") == "0"
    assert v["k"].find("Real").get("min") is None
    assert v["y"].get("initial") == "calculated" and v["y"].find("Real").get("unit") == "m2/s"
    assert v["y"].find("Real").get("start") is None
    # ModelStructure indices are 1-based: outputs x, z, y are 1, 2, 7
    outs = [int(u.get("index")) for u in root.find("ModelStructure/Outputs")]
    assert outs == [1, 2, 7]
    de = root.find("DefaultExperiment")
    assert de.get("stepSize") == "0.2" and de.get("stopTime") is None
    tag = "CoSimulation" if kind == "cs" else "ModelExchange"
    assert root.find(tag).get("modelIdentifier") == "ctr"
    if kind == "me":
        assert v["der(x)"].get("valueReference") == "7"
        assert v["der(x)"].find("Real").get("derivative") == "1"
        assert v["der(x)"].find("Real").get("unit") == "m/s"
        assert [int(u.get("index")) for u in root.find("ModelStructure/Derivatives")] == [8]
        assert [int(u.get("index")) for u in root.find("ModelStructure/InitialUnknowns")] == [7, 8]
    else:
        assert "der(x)" not in v and root.find("ModelStructure/Derivatives") is None
        assert [int(u.get("index")) for u in root.find("ModelStructure/InitialUnknowns")] == [7]
    units = [u.get("name") for u in root.find("UnitDefinitions")]
    assert units == ["m", "m/s", "1/s", "s", "m2/s"]     # der(x) is in m/s, already there
    root2, _ = _xml(kind, stop_time=12.5)
    assert root2.find("DefaultExperiment").get("stopTime") == "12.5"


def test_config_header_table_in_value_reference_order():
    src = fmu.fmu_sources(system(), "me", "{abc}")["gnc_model_config.h"]
    assert "#define GNC_KIND 1" in src and '#define GNC_GUID "{abc}"' in src
    for line in ("#define GNC_NX 1", "#define GNC_ND 1", "#define GNC_NU 1", "#define GNC_NP 2",
                 "#define GNC_NY 1", "#define GNC_NR 0"):
        assert line in src, line
    assert ('GNC_NAMES[8] = {"x", "z", "u", "k", "c", "h", "y", "der(x)"}' in src)
    assert "GNC_START[6] = {1.5, -0.25, 0.75, 0.5, 0.0, 0.2}" in src
    assert "GNC_DOMAIN[2] = {1, 2}" in src and "GNC_FIXED[2] = {0, 0}" in src
    cs = fmu.fmu_sources(system(), "cs")["gnc_model_config.h"]
    assert "#define GNC_KIND 0" in cs


def test_output_path_refusals_come_first(tmp_path):
    with pytest.raises(ParameterError, match="parameter 'out': must be a file name ending in .fmu"):
        fmu.check_output_path(tmp_path / "a.zip")
    with pytest.raises(ParameterError, match="parameter 'out': folder does not exist"):
        fmu.check_output_path(tmp_path / "no" / "a.fmu")
    (tmp_path / "d.fmu").mkdir()
    with pytest.raises(OutputExistsError, match="is a folder"):
        fmu.check_output_path(tmp_path / "d.fmu", force=True)
    (tmp_path / "e.fmu").write_text("keep")
    with pytest.raises(OutputExistsError, match="exists"):
        fmu.check_output_path(tmp_path / "e.fmu")
    assert fmu.check_output_path(tmp_path / "e.fmu", force=True) == tmp_path / "e.fmu"
    with pytest.raises(ParameterError, match="parameter 'kind'"):
        fmu.export_fmu(system(), tmp_path / "f.fmu", kind="xx")
    assert (tmp_path / "e.fmu").read_text() == "keep" and not (tmp_path / "f.fmu").exists()


def test_unit_definitions_carry_every_si_exponent():
    """V = kg m2 s-3 A-1, K (kelvin) and deg = (pi/180) rad (FMI 2.0 BaseUnit)."""
    m = Model("el")
    v = m.state("v", "V")
    T = m.state("T", "K")
    a = m.input("a", "deg")
    m.set_dynamics(v=-v + a, T=-T)
    root, _ = _xml("cs", fmu.FmuSystem.from_model(m, 0.1))
    base = {u.get("name"): dict(u.find("BaseUnit").attrib) for u in root.find("UnitDefinitions")
            if u.find("BaseUnit") is not None}
    assert base["V"] == {"kg": "1", "m": "2", "s": "-3", "A": "-1"}
    assert base["K"] == {"K": "1"}
    assert base["deg"]["rad"] == "1"
    assert float(base["deg"]["factor"]) == pytest.approx(3.141592653589793 / 180, rel=1e-15)


def test_every_function_takes_column_vectors_even_when_a_group_is_empty():
    """A system with one state and no sampled states, inputs, parameters or outputs: its empty
    arguments are 0 x 1 columns like the others (the C call layer and the FMU read them as
    vectors), not 1 x 1 or 0 x 2; the step's h is a scalar."""
    m = Model("lag")
    x = m.state("x")
    m.set_dynamics(x=-x)
    s = fmu.FmuSystem.from_model(m, 0.1)
    shape = {"xc": (1, 1), "xd": (0, 1), "u": (0, 1), "p": (0, 1), "h": (1, 1),
             "xcdot": (1, 1), "xd_next": (0, 1), "y": (0, 1), "xc_next": (1, 1), "c": (0, 1),
             "J": (1, 1)}
    for f in s.functions().values():
        for i in range(f.n_in()):
            assert f.size_in(i) == shape[f.name_in(i)], (f.name(), f.name_in(i))
        for i in range(f.n_out()):
            assert f.size_out(i) == shape[f.name_out(i)], (f.name(), f.name_out(i))


def test_the_default_step_is_a_tenth_of_a_second():
    x = ca.SX.sym("x")
    s = fmu.FmuSystem("d", [(x, fmu.Signal("x"))], [], [], [], -x)
    assert s.h == 0.1 and s.param_defaults() == {"h": 0.1}


def test_the_compiled_library_is_cached_by_every_source_file(tmp_path, monkeypatch):
    """Two FMUs of one name whose sources differ get two libraries; the same sources get the
    library already built (the compiler is not run again). A stand-in compiler (Python) writes
    the sources it was given into the library file."""
    cc = tmp_path / "fakecc.py"
    cc.write_text("import sys\nargs = sys.argv[1:]\nout = args[args.index('-o') + 1]\n"
                  "srcs = [a for a in args if a.endswith('.c')]\n"
                  "open(out, 'w').write(''.join(open(s).read() for s in srcs))\n"
                  "open(sys.argv[0] + '.log', 'a').write('ran\\n')\n")
    monkeypatch.setattr(fmu, "find_compiler", lambda: [sys.executable, str(cc)])
    monkeypatch.setattr(fmu, "cache_dir", lambda: tmp_path)
    files = {"fmi2_wrapper.c": "/* w */\n", "m_call.c": "/* call */\n", "m_casadi.c": "/* A */\n",
             "gnc_model_config.h": "#define X 1\n"}
    a = fmu._compile(files, "m")
    b = fmu._compile(dict(files, **{"m_casadi.c": "/* B */\n"}), "m")
    c = fmu._compile(dict(files, **{"gnc_model_config.h": "#define X 2\n"}), "m")
    assert len({a, b, c}) == 3
    assert a.read_text() == "/* w */\n/* call */\n/* A */\n"
    assert b.read_text() == "/* w */\n/* call */\n/* B */\n"
    assert fmu._compile(dict(files), "m") == a
    assert (tmp_path / "fakecc.py.log").read_text() == "ran\n" * 3


def test_each_domain_code_in_the_table_is_the_wrappers_case_for_that_rule():
    """GNC_DOMAIN holds, per parameter, the code the C wrapper's ``domain_rule`` switch reads:
    a parameter of each domain gets the case that states its rule (none for a real one)."""
    import re

    m = Model("dom")
    x = m.state("x")
    ps = [m.param(f"p_{d}", 1.0, "", d) for d in ("real", "positive", "nonnegative", "nonzero")]
    m.set_dynamics(x=-x * ps[0] * ps[1] * ps[2] * ps[3])
    src = fmu.fmu_sources(fmu.FmuSystem.from_model(m, 0.1), "cs")
    codes = re.search(r"GNC_DOMAIN\[4\] = \{(.*)\};", src["gnc_model_config.h"]).group(1)
    cases = dict(re.findall(r'case (\d): return "(must be [^"]*)";',
                            src["fmi2_wrapper.c"].split("domain_rule")[1].split("}")[0]))
    rules = [cases.get(c.strip(), "none") for c in codes.split(",")]
    assert rules == ["none", "must be > 0", "must be >= 0", "must be != 0"]


@pytest.mark.parametrize("unit", ["K**0.5", "A**0.5", "cd**0.5", "m**0.5"])
def test_a_unit_with_a_fractional_si_exponent_keeps_its_name_only(unit):
    """FMI 2.0's BaseUnit exponents are integers: sqrt(K) (a noise density's unit) has none."""
    assert fmu._unit_definition(unit) == f'    <Unit name="{unit}"/>\n'


def test_a_held_signal_without_sampled_states_is_the_only_sampled_state():
    """x' = u with a static controller u = -2 x held over the step (no discrete update): between
    samples x' = u_held; at the sample u+ = -2 x(t + h). One step from x = 1, u = -3:
    x(h) = 1 - 3 h exactly (u is constant), u+ = -2 (1 - 3 h)."""
    from gnc_sym.model import interconnect

    plant = Model("pl")
    plant.state("x")
    plant.set_dynamics(x=plant.input("u"))
    ctrl = Model("ct")
    ctrl.output("u", -2.0 * ctrl.input("x"))
    loop = interconnect([plant, ctrl], name="lp")
    sys_ = fmu.FmuSystem.from_model(loop, 0.1, x0=[1.0], hold=["u"])
    assert [(k, n) for k, n, _ in sys_.variables][:2] == [("xc", "x"), ("xd", "u")]
    F = sys_.functions()
    assert float(F["rhs"](1.0, -3.0, [], [])) == -3.0
    assert float(F["sample"](0.25, -3.0, [], [])) == -0.5
    xc, xd = F["step"](1.0, -3.0, [], [], 0.1)
    assert float(xc) == pytest.approx(0.7, rel=1e-15) and float(xd) == pytest.approx(-1.4, rel=1e-15)


def test_a_compiler_that_fails_is_reported_with_the_last_lines_of_its_errors(tmp_path, monkeypatch):
    """A compiler exiting non-zero: CompileError naming the FMU and the last 20 lines of what the
    compiler wrote to stderr (25 lines written: lines 6..25 shown), no library left behind."""
    cc = tmp_path / "badcc.py"
    cc.write_text("import sys\nfor k in range(1, 26):\n    print(f'error line {k}', file=sys.stderr)\n"
                  "print('to stdout')\nsys.exit(1)\n")
    monkeypatch.setattr(fmu, "find_compiler", lambda: [sys.executable, str(cc)])
    monkeypatch.setattr(fmu, "cache_dir", lambda: tmp_path)
    files = {"fmi2_wrapper.c": "", "m_call.c": "", "m_casadi.c": "", "gnc_model_config.h": ""}
    with pytest.raises(CompileError) as e:
        fmu._compile(files, "m")
    msg = str(e.value)
    assert msg.startswith("compiling the FMU m failed:\n")
    assert msg.splitlines()[1:] == [f"error line {k}" for k in range(6, 26)]
    assert not list(tmp_path.glob("*.so"))


def test_model_exchange_derivatives_have_their_own_value_references():
    """Model Exchange, two continuous states: der(x1), der(x2) follow the n variables with value
    references n and n + 1 (each distinct from every variable's), and each ModelStructure
    derivative names its own der() by index."""
    m = Model("two")
    x1, x2 = m.state("x1"), m.state("x2")
    m.set_dynamics(x1=x2, x2=-x1)
    s = fmu.FmuSystem.from_model(m, 0.1)
    root = ET.fromstring(fmu.model_description(s, "me", "{g}").encode())
    svs = list(root.iter("ScalarVariable"))
    refs = {v.get("name"): int(v.get("valueReference")) for v in svs}
    n = len(s.variables)
    assert refs["der(x1)"] == n and refs["der(x2)"] == n + 1
    assert len(set(refs.values())) == len(refs)
    order = [v.get("name") for v in svs]
    ders = [int(u.get("index")) for u in root.find("ModelStructure").find("Derivatives")]
    assert [order[i - 1] for i in ders] == ["der(x1)", "der(x2)"]


# ------------------------------------------------------------------ export without a compiler
def _fake_library(tmp_path, monkeypatch):
    """export_fmu with its compiler step replaced by a file of known bytes (no C compiler)."""
    lib = tmp_path / "lib.so"
    lib.write_bytes(b"\x7fELF stand-in")
    seen = []

    def compile_(files, name):
        seen.append((sorted(files), name))
        return lib
    monkeypatch.setattr(fmu, "_compile", compile_)
    return seen


def test_export_writes_the_zip_the_fmi_layout_names(tmp_path, monkeypatch):
    """The zip holds modelDescription.xml, binaries/linux64/<id>.so (the library's bytes), every
    source under sources/ and the headers' licence; the GUID of the XML is the one returned and
    the one of the C table; the result names the variables by role."""
    import re
    import zipfile

    seen = _fake_library(tmp_path, monkeypatch)
    out = fmu.export_fmu(system(), tmp_path / "c.fmu", kind="me")
    with zipfile.ZipFile(tmp_path / "c.fmu") as z:
        names = set(z.namelist())
        xml = z.read("modelDescription.xml").decode()
        lib = z.read("binaries/linux64/ctr.so")
        cfg = z.read("sources/gnc_model_config.h").decode()
        lic = z.read("documentation/licenses/fmi2-headers.txt").decode()
    assert lib == b"\x7fELF stand-in"
    srcs = {"ctr_casadi.c", "ctr_casadi.h", "ctr_call.c", "ctr_call.h", "gnc_model_config.h",
            "fmi2_wrapper.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
            "Makefile"}
    assert names == ({"modelDescription.xml", "binaries/linux64/ctr.so",
                      "documentation/licenses/fmi2-headers.txt"} | {f"sources/{s}" for s in srcs})
    assert seen == [(sorted(srcs), "ctr")]
    assert "2-Clause BSD" in lic and "fmi2TypesPlatform.h" in lic
    guid = out["guid"]
    assert re.fullmatch(r"\{[0-9a-f]{8}-[0-9a-f]{4}-5[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}\}", guid)
    assert f'guid="{guid}"' in xml and f"#define GNC_GUID \"{guid}\"" in cfg
    assert ET.fromstring(xml.encode()).find("ModelExchange") is not None
    assert out == {"path": str(tmp_path / "c.fmu"), "kind": "me", "guid": guid,
                   "model_identifier": "ctr",
                   "variables": {"states": ["x"], "sampled": ["z"], "inputs": ["u"],
                                 "parameters": ["k", "c", "h"], "outputs": ["x", "z", "y"]}}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.fmu", "lib.so"]   # no temporary


def test_the_guid_is_a_name_based_uuid_of_the_sources_and_the_description(tmp_path, monkeypatch):
    """GUID = uuid5(URL, "gnc_sym:" + sha256(sources in name order + the XML lines without the
    date), the sources taken with fmu_sources' default all-zero GUID and the XML with "{}"):
    rebuilt here from the zip's own files; the same export at another time gives the same GUID, another kind or start value
    another one."""
    import datetime as dt
    import hashlib
    import uuid
    import zipfile

    _fake_library(tmp_path, monkeypatch)
    times = iter([dt.datetime(2020, 1, 1, 0, 0, k, tzinfo=dt.timezone.utc) for k in range(60)])

    class _Clock(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return next(times)

    class _Mod:
        datetime, timezone = _Clock, dt.timezone
    monkeypatch.setattr(fmu, "datetime", _Mod)
    g1 = fmu.export_fmu(system(), tmp_path / "a.fmu")["guid"]
    with zipfile.ZipFile(tmp_path / "a.fmu") as z:
        files = {n[len("sources/"):]: z.read(n).decode() for n in z.namelist()
                 if n.startswith("sources/")}
        xml = z.read("modelDescription.xml").decode()
    zero = "{00000000-0000-0000-0000-000000000000}"
    text = "".join(files[k].replace(g1, zero) for k in sorted(files))
    lines = "\n".join(li for li in xml.replace(g1, "{}").splitlines()
                      if "generationDateAndTime" not in li)
    digest = hashlib.sha256(text.encode() + lines.encode()).hexdigest()
    assert g1 == "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "gnc_sym:" + digest)) + "}"
    g2 = fmu.export_fmu(system(), tmp_path / "b.fmu")["guid"]          # another second
    assert g2 == g1
    assert fmu.export_fmu(system(), tmp_path / "c.fmu", kind="me")["guid"] != g1
    assert fmu.export_fmu(system(), tmp_path / "d.fmu", params={"k": 0.75})["guid"] != g1


def test_export_params_and_stop_time_reach_the_description(tmp_path, monkeypatch):
    import zipfile

    _fake_library(tmp_path, monkeypatch)

    def xml_of(path):
        with zipfile.ZipFile(path) as z:
            return ET.fromstring(z.read("modelDescription.xml"))
    s = system()
    s.stop_time = 7.5
    fmu.export_fmu(s, tmp_path / "a.fmu", params={"k": 0.25, "h": 0.05})
    root = xml_of(tmp_path / "a.fmu")
    v = {e.get("name"): e for e in root.iter("ScalarVariable")}
    assert v["k"].find("Real").get("start") == "0.25" and v["h"].find("Real").get("start") == "0.05"
    assert root.find("DefaultExperiment").get("stopTime") == "7.5"
    assert root.find("DefaultExperiment").get("stepSize") == "0.05"
    fmu.export_fmu(s, tmp_path / "b.fmu", stop_time=3.0)
    assert xml_of(tmp_path / "b.fmu").find("DefaultExperiment").get("stopTime") == "3.0"
    with pytest.raises(ParameterError, match="parameter 'k': must be > 0"):
        fmu.export_fmu(s, tmp_path / "c.fmu", params={"k": -1.0})
    assert not (tmp_path / "c.fmu").exists()


def test_export_checks_the_rules_of_the_system_itself(tmp_path, monkeypatch):
    """A system built with a parameter breaking its rule is refused before anything is written."""
    seen = _fake_library(tmp_path, monkeypatch)
    a, xs = ca.SX.sym("a"), ca.SX.sym("x")
    s = fmu.FmuSystem("r", [(xs, fmu.Signal("x"))], [], [], [(a, fmu.Parameter("a", 0.5))], -a * xs,
                      rules=[fmu.Rule("a", a - 1.0, "must be more than 1")])
    with pytest.raises(ParameterError, match=r"parameter 'a': must be more than 1 \(got 0.5\)"):
        fmu.export_fmu(s, tmp_path / "r.fmu")
    assert seen == [] and not (tmp_path / "r.fmu").exists()


def test_export_names_the_users_file_when_writing_fails(tmp_path, monkeypatch):
    """A full disk while the zip is written, or a temporary that cannot be made: an OSError
    naming the .fmu asked for (not the temporary), and no temporary left behind."""
    import errno
    import zipfile

    _fake_library(tmp_path, monkeypatch)
    real = zipfile.ZipFile.writestr

    def full(self, name, data, *a, **k):
        if str(name).startswith("sources/"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, name, data, *a, **k)
    monkeypatch.setattr(zipfile.ZipFile, "writestr", full)
    with pytest.raises(OSError) as e:
        fmu.export_fmu(system(), tmp_path / "a.fmu")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "a.fmu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib.so"]
    monkeypatch.setattr(zipfile.ZipFile, "writestr", real)

    def no_temp(*a, **k):
        raise OSError(errno.EACCES, "Permission denied", "/somewhere/.a.fmu.x.tmp")
    monkeypatch.setattr(fmu.tempfile, "mkstemp", no_temp)
    with pytest.raises(OSError) as e:
        fmu.export_fmu(system(), tmp_path / "a.fmu")
    assert e.value.errno == errno.EACCES and e.value.filename == str(tmp_path / "a.fmu")


def test_the_fmu_file_gets_the_mode_of_any_new_file(tmp_path, monkeypatch):
    import os
    import stat

    _fake_library(tmp_path, monkeypatch)
    old = os.umask(0o022)
    try:
        fmu.export_fmu(system(), tmp_path / "a.fmu")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.fmu").stat().st_mode) == 0o644


def test_a_relative_fmu_path_is_checked_in_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert fmu.check_output_path("a.fmu") == fmu.Path("a.fmu")
    (tmp_path / "a.fmu").write_text("keep")
    with pytest.raises(OutputExistsError, match="file 'a.fmu' exists; pass force=True"):
        fmu.check_output_path("a.fmu")


# ------------------------------------------------------------------ compiler
def test_no_compiler_is_a_clear_error(monkeypatch):
    from gnc_sym.errors import GncError

    monkeypatch.setattr(fmu, "find_compiler", lambda: None)
    with pytest.raises(GncError, match="FMU export needs a C compiler"):
        fmu._compile({"fmi2_wrapper.c": ""}, "m")


def test_the_compiler_gets_the_flags_the_sources_and_libm(tmp_path, monkeypatch):
    """The command is cc FMU_CFLAGS -o <tmp>/<id>.so wrapper call casadi -lm (written out here);
    the library lands in the cache as fmu_<id>_<24 hex>.so with no temporary beside it; another
    compiler is another key."""
    import json
    import re

    cc = tmp_path / "logcc.py"
    cc.write_text("import sys, json\nargs = sys.argv[1:]\nopen(args[args.index('-o') + 1], 'w')"
                  ".write('lib')\nopen(sys.argv[0] + '.json', 'a').write(json.dumps(args) + '\\n')\n")
    monkeypatch.setattr(fmu, "find_compiler", lambda: [sys.executable, str(cc)])
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setattr(fmu, "cache_dir", lambda: cache)
    files = {"fmi2_wrapper.c": "w", "q_call.c": "c", "q_casadi.c": "a", "gnc_model_config.h": "h"}
    lib = fmu._compile(files, "q")
    args = json.loads((tmp_path / "logcc.py.json").read_text())
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared",
             "-fvisibility=hidden"]
    assert args[:len(flags)] == flags and args[len(flags)] == "-o"
    assert fmu.Path(args[len(flags) + 1]).name == "q.so"
    assert [fmu.Path(a).name for a in args[len(flags) + 2:]] == ["fmi2_wrapper.c", "q_call.c",
                                                                 "q_casadi.c", "-lm"]
    assert re.fullmatch(r"fmu_q_[0-9a-f]{24}\.so", lib.name) and lib.read_text() == "lib"
    assert [p.name for p in cache.iterdir()] == [lib.name]
    monkeypatch.setattr(fmu, "find_compiler", lambda: [sys.executable, "-B", str(cc)])
    assert fmu._compile(files, "q") != lib


# ------------------------------------------------------------------ model description, sources
def test_repr_names_every_group():
    assert repr(system()) == "FmuSystem('ctr', xc=['x'], xd=['z'], u=['u'], p=['k', 'c'], y=['y'])"


def test_model_exchange_defines_the_unit_of_a_derivative_not_yet_defined():
    """psi in rad: der(psi) in rad/s, a unit no variable has, appended to UnitDefinitions with
    rad = 1, s = -1; a state without unit gives a derivative without unit."""
    m = Model("hd")
    psi = m.state("psi", "rad")
    n = m.state("n")
    m.set_dynamics(psi=-psi, n=-n)
    root, v = _xml("me", fmu.FmuSystem.from_model(m, 0.1))
    assert v["der(psi)"].find("Real").get("unit") == "rad/s"
    assert v["der(n)"].find("Real").get("unit") is None
    defs = root.find("UnitDefinitions")
    assert [u.get("name") for u in defs] == ["rad", "s", "rad/s"]
    assert dict(defs[2].find("BaseUnit").attrib) == {"rad": "1", "s": "-1"}
    root, v = _xml("cs", fmu.FmuSystem.from_model(m, 0.1))
    assert [u.get("name") for u in root.find("UnitDefinitions")] == ["rad", "s"]


def test_a_system_without_outputs_has_no_outputs_element():
    """Only an input (no state, no output): ModelStructure has no Outputs, Derivatives or
    InitialUnknowns; the h parameter is variable 1 in s."""
    u = ca.SX.sym("u")
    s = fmu.FmuSystem("io", [], [], [(u, fmu.Signal("u"))], [], None)
    for kind in fmu.KINDS:
        root, v = _xml(kind, s)
        assert list(root.find("ModelStructure")) == []
        assert list(v) == ["u", "h"] and v["h"].get("valueReference") == "1"


@pytest.mark.parametrize("kind", fmu.KINDS)
def test_model_description_header_and_capabilities_by_kind(kind):
    root, _ = _xml(kind)
    assert root.get("fmiVersion") == "2.0" and root.get("modelName") == "ctr"
    assert root.get("description") == "ctr" and root.get("guid") == "{g}"
    assert root.get("numberOfEventIndicators") == "0"
    assert root.get("variableNamingConvention") == "structured"
    assert root.get("generationTool").startswith("gnc_sym ")
    assert f"(CasADi {ca.__version__})" in root.get("generationTool")
    cs, me = root.find("CoSimulation"), root.find("ModelExchange")
    el = cs if kind == "cs" else me
    assert (cs is None) == (kind == "me") and (me is None) == (kind == "cs")
    assert el.get("providesDirectionalDerivative") == "true"
    assert el.get("needsExecutionTool") == "false"
    if kind == "cs":
        assert el.get("canHandleVariableCommunicationStepSize") == "true"
        assert el.get("canInterpolateInputs") == "false"
        assert el.get("maxOutputDerivativeOrder") == "0"
        assert el.get("completedIntegratorStepNotNeeded") is None
    else:
        assert el.get("completedIntegratorStepNotNeeded") == "true"
        assert el.get("canHandleVariableCommunicationStepSize") is None
    assert [c.get("name") for c in root.find("LogCategories")] == ["logStatusError", "logAll"]
    assert root.find("DefaultExperiment").get("startTime") == "0.0"
    d = fmu.FmuSystem("dd", [(ca.SX.sym("x"), fmu.Signal("x"))], [], [], [], -ca.SX.sym("x"),
                      description="a lag")
    assert _xml(kind, d)[0].get("description") == "a lag"


def test_parameter_domains_and_fixed_ones_in_the_description_and_table():
    """Fixed parameters are variability "fixed" and 1 in GNC_FIXED; only a nonnegative one has
    min="0"; the domain's rule is the description of a parameter without doc; a real one keeps
    its doc alone."""
    x = ca.SX.sym("x")
    ps = [ca.SX.sym(n) for n in "abcd"]
    s = fmu.FmuSystem("pd", [(x, fmu.Signal("x"))], [], [],
                      [(ps[0], fmu.Parameter("a", 1.0, doc="plain")),
                       (ps[1], fmu.Parameter("b", 2.0, domain="positive", fixed=True)),
                       (ps[2], fmu.Parameter("c", 0.0, domain="nonnegative")),
                       (ps[3], fmu.Parameter("d", -1.0, domain="nonzero", fixed=True))],
                      -x * ps[0])
    _, v = _xml("cs", s)
    assert [v[n].get("variability") for n in "abcd"] == ["tunable", "fixed", "tunable", "fixed"]
    assert [v[n].get("description") for n in "abcd"] == ["plain", "domain: > 0", "domain: >= 0",
                                                        "domain: != 0"]
    assert [v[n].find("Real").get("min") for n in "abcd"] == [None, None, "0", None]
    assert [v[n].find("Real").get("start") for n in "abcd"] == ["1.0", "2.0", "0.0", "-1.0"]
    cfg = fmu.fmu_sources(s, "cs")["gnc_model_config.h"]
    assert "GNC_FIXED[4] = {0, 1, 0, 1}" in cfg and "GNC_DOMAIN[4] = {0, 1, 2, 3}" in cfg


def test_config_header_rules_are_c_strings_and_functions_are_named():
    """Rule names and texts in C string syntax (a quote and a backslash escaped), GNC_NR their
    count, the call macros named <id>_<role>_call; the names table carries der() in CS too."""
    a, xs = ca.SX.sym("a"), ca.SX.sym("x")
    s = fmu.FmuSystem("rr", [(xs, fmu.Signal("x"))], [], [], [(a, fmu.Parameter("a", 2.0))], -a * xs,
                      rules=[fmu.Rule("a", a - 1.0, 'must be "more" than 1 \\ one'),
                             fmu.Rule("a", 5.0 - a, "must be less than 5")])
    cfg = fmu.fmu_sources(s, "cs")["gnc_model_config.h"]
    assert "#define GNC_NR 2" in cfg and "#define GNC_KIND 0" in cfg
    assert 'GNC_RULE_NAME[2] = {"a", "a"}' in cfg
    assert 'GNC_RULE_TEXT[2] = {"must be \\"more\\" than 1 \\\\ one", "must be less than 5"}' in cfg
    assert 'GNC_NAMES[3] = {"x", "a", "h", "der(x)"}' not in cfg
    assert 'GNC_NAMES[4] = {"x", "a", "h", "der(x)"}' in cfg
    for role in ("rhs", "sample", "out", "rk4", "check", "jac"):
        assert f"{role}_call" in cfg and f" rr_{role}_call" in cfg
    assert "#define GNC_STEP rr_rk4_call" in cfg and "#define GNC_HAS_JAC 1" in cfg
    assert '#include "rr_call.h"' in cfg and '#define GNC_MODEL_NAME "rr"' in cfg
    none = fmu.fmu_sources(system(), "cs")["gnc_model_config.h"]
    assert 'GNC_RULE_NAME[1] = {""}' in none and 'GNC_RULE_TEXT[1] = {""}' in none


def test_fmu_sources_carry_the_templates_and_a_makefile_of_the_flags():
    from pathlib import Path

    src = fmu.fmu_sources(system(), "cs")
    tpl = Path(fmu.__file__).with_name("templates")
    for h in ("fmi2_wrapper.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        assert src[h] == (tpl / h).read_text(), h
    mk = src["Makefile"].splitlines()
    assert ("CFLAGS = -std=c99 -O2 -Wall -Wextra -Werror -pedantic -fPIC -shared "
            "-fvisibility=hidden") in mk
    assert "ctr.so: fmi2_wrapper.c ctr_call.c ctr_casadi.c gnc_model_config.h" in mk
    assert "\t$(CC) $(CFLAGS) -o ctr.so fmi2_wrapper.c ctr_call.c ctr_casadi.c $(LDLIBS)" in mk
    assert "LDLIBS = -lm" in mk
    assert "ctr_rhs" in src["ctr_casadi.c"] and "ctr_jac" in src["ctr_casadi.h"]


# ------------------------------------------------------------------ from_model's options
def test_from_model_takes_outputs_name_step_name_and_params():
    """outputs= replaces the model's outputs (by name, in order), name= the identifier,
    step_name= the step parameter, params= the defaults (checked); the description falls back
    to the model's name; an unknown parameter or a value outside its domain is refused."""
    m = counter()
    x = m.states[0].sym
    s = fmu.FmuSystem.from_model(m, 0.3, outputs={"w": 2.0 * x, "v": x + 1.0}, name="other",
                                 step_name="dt", params={"k": 2.0})
    assert [(k, n) for k, n, _ in s.variables] == [
        ("xc", "x"), ("xd", "z"), ("u", "u"), ("p", "k"), ("p", "c"), ("h", "dt"), ("y", "w"),
        ("y", "v")]
    assert s.name == "other" and s.description == "ctr" and s.h == 0.3
    assert s.param_defaults() == {"k": 2.0, "c": 0.0, "dt": 0.3}
    np.testing.assert_allclose(np.array(s.functions()["out"](1.5, 0.0, 0.0, [2.0, 0.0])).ravel(),
                               [3.0, 2.5])
    assert s.functions()["rhs"].name() == "other_rhs"
    with pytest.raises(ParameterError, match="parameter 'k': must be > 0"):
        fmu.FmuSystem.from_model(m, 0.3, params={"k": 0.0})
    d = Model("dm", description="a described model")
    d.set_dynamics(q=-d.state("q"))
    assert fmu.FmuSystem.from_model(d, 0.1).description == "a described model"


def test_with_params_keeps_everything_else():
    s = system()
    s.stop_time, s.description = 4.0, "kept"
    t = s.with_params({"c": 0.5})
    assert (t.stop_time, t.description, t.name, t.h, t.step_name) == (4.0, "kept", "ctr", 0.2, "h")
    assert [n for _, n, _ in t.variables] == [n for _, n, _ in s.variables]
    F = t.functions()
    assert float(F["sample"](1.5, -0.25, 0.75, [0.4, 0.5])) == pytest.approx(-0.25 - 0.6)
    assert float(F["rhs"](1.5, -0.25, 0.75, [0.4, 0.5])) == pytest.approx(-0.25 + 0.75 - 0.75)
    assert t.with_params(None).param_defaults() == t.param_defaults()


def test_a_broken_rule_reports_its_parameters_value():
    a, b, xs = ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("x")
    s = fmu.FmuSystem("r", [(xs, fmu.Signal("x"))], [], [],
                      [(a, fmu.Parameter("a", 3.0)), (b, fmu.Parameter("b", 2.5))], -a * xs,
                      rules=[fmu.Rule("b", b - a, "must be more than a")])
    with pytest.raises(ParameterError, match=r"^parameter 'b': must be more than a \(got 2.5\)$"):
        s.check_rules()
    ok = s.with_params({"b": 3.5})
    assert ok.param_defaults()["b"] == 3.5


def test_an_unknown_unit_keeps_its_name_and_a_scaled_one_its_factor():
    assert fmu._unit_definition("furlong_blob") == '    <Unit name="furlong_blob"/>\n'
    assert fmu._unit_definition("km") == ('    <Unit name="km">\n      <BaseUnit m="1" '
                                          'factor="1000.0"/>\n    </Unit>\n')
    assert fmu._unit_definition("m/s") == ('    <Unit name="m/s">\n      <BaseUnit m="1" s="-1"/>'
                                           '\n    </Unit>\n')


def test_a_system_without_continuous_states_steps_only_its_sample():
    """No continuous state, one sampled state n+ = n + u and an output y = 3 n: the step's
    xc_next is a 0 x 1 column and its xd_next is the sample; the Jacobian has the output's row
    and the input's column only, dy/du = 0."""
    n, u = ca.SX.sym("n"), ca.SX.sym("u")
    s = fmu.FmuSystem("dz", [], [(n, fmu.Signal("n", start=2.0))], [(u, fmu.Signal("u"))], [],
                      None, sample=n + u, y=[(3.0 * n, fmu.Signal("y"))])
    F = s.functions()
    xc, xd = F["step"](ca.DM(0, 1), 2.0, 0.5, ca.DM(0, 1), 0.1)
    assert xc.shape == (0, 1) and float(xd) == 2.5
    assert F["step"].size_out(0) == (0, 1) and F["rhs"].size_out(0) == (0, 1)
    assert float(F["out"](ca.DM(0, 1), 2.0, 0.5, ca.DM(0, 1))) == 6.0
    assert F["jac"].size_out(0) == (1, 1)
    assert float(F["jac"](ca.DM(0, 1), 2.0, 0.5, ca.DM(0, 1))) == 0.0


def test_a_held_signal_keeps_its_unit_and_starts_at_zero():
    from gnc_sym.model import interconnect

    plant = Model("pl")
    plant.state("x", "m")
    plant.set_dynamics(x=plant.input("u", "m/s"))
    ctrl = Model("ct")
    ctrl.output("u", -2.0 * ctrl.input("x", "m"), unit="m/s")
    loop = interconnect([plant, ctrl], name="lp")
    s = fmu.FmuSystem.from_model(loop, 0.1, x0=[1.0], hold=["u"])
    (_, held), = [(k, o) for k, n, o in s.variables if k == "xd"]
    assert (held.name, held.unit, held.start) == ("u", "m/s", 0.0)
    assert held.doc == "held over the step (sampled)"


def test_xdot_with_fewer_elements_than_states_is_refused():
    x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
    with pytest.raises(ValueError, match="xdot has 1 elements for 2 states"):
        fmu.FmuSystem("d", [(x1, fmu.Signal("x1")), (x2, fmu.Signal("x2"))], [], [], [], -x1)


def test_a_model_whose_only_state_is_sampled_exports_without_continuous_states():
    """n' = 0 with n+ = n + u at every sample (a discrete integrator): no continuous state, n
    the one sampled state; one step from n = 2 with u = 0.5 gives 2.5, the output y = 3 n."""
    m = Model("di")
    n = m.state("n")
    u = m.input("u")
    m.set_dynamics(n=0 * n)
    m.set_update(n=n + u)
    m.output("y", 3.0 * n)
    s = fmu.FmuSystem.from_model(m, 0.1, x0=[2.0], u0=[0.5])
    assert [(k, nm) for k, nm, _ in s.variables] == [("xd", "n"), ("u", "u"), ("h", "h"),
                                                     ("y", "y")]
    F = s.functions()
    assert F["rhs"].size_out(0) == (0, 1)
    xc, xd = F["step"](ca.DM(0, 1), 2.0, 0.5, ca.DM(0, 1), 0.1)
    assert xc.shape == (0, 1) and float(xd) == 2.5
    assert float(F["out"](ca.DM(0, 1), 2.0, 0.5, ca.DM(0, 1))) == 6.0


def test_start_vectors_too_long_or_too_short_are_refused_either_way():
    """x0 with one value more than the states, u0 with one fewer than the inputs (the other
    sides are in test_start_vectors_of_the_wrong_length_are_refused_by_name)."""
    with pytest.raises(ParameterError, match=r"parameter 'x0': must have 2 values \(got 3\)"):
        fmu.FmuSystem.from_model(counter(), 0.2, x0=[1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match=r"parameter 'u0': must have 1 values \(got 0\)"):
        fmu.FmuSystem.from_model(counter(), 0.2, u0=[])
    s = fmu.FmuSystem.from_model(counter(), 0.2, x0=np.array([[5.0], [6.0]]), u0=np.array([[7.0]]))
    assert [o.start for _, _, o in s.variables[:3]] == [5.0, 6.0, 7.0]


def test_signal_and_parameter_defaults():
    """A Signal starts at 0 without unit or doc; a Parameter is real, tunable, without unit."""
    assert fmu.Signal("s") == fmu.Signal("s", "", "", 0.0)
    assert fmu.Parameter("p", 2.0) == fmu.Parameter("p", 2.0, "", "real", "", False)
    u, q = ca.SX.sym("u"), ca.SX.sym("q")
    s = fmu.FmuSystem("df", [], [], [(u, fmu.Signal("u"))], [(q, fmu.Parameter("q", 2.0))], None)
    _, v = _xml("cs", s)
    assert v["u"].find("Real").get("start") == "0.0" and v["q"].get("variability") == "tunable"
    assert "GNC_START[3] = {0.0, 2.0, 0.1}" in fmu.fmu_sources(s, "cs")["gnc_model_config.h"]


@pytest.mark.parametrize("kind", ["CS", "ab", "", "mx"])
def test_fmu_sources_refuse_a_kind_other_than_cs_or_me(kind):
    """The C table's GNC_KIND is 0 for cs and 1 for me: any other string was written as Model
    Exchange (only export_fmu checked the kind)."""
    with pytest.raises(ParameterError, match="parameter 'kind': must be 'cs' or 'me'"):
        fmu.fmu_sources(system(), kind)
