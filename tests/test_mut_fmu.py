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
