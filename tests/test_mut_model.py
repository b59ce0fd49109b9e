"""gnc_sym.model: the survivors of its mutation session (docs/testing.md) turned into tests.

Each value is worked by hand here (a domain rule, a name the user typed, a number of a first-order
lag), never read back from the code under test.
"""
import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import ModelError, ParameterError
from gnc_sym.model import Model, check_value, interconnect, named_vector


def lag():
    m = Model("lag")
    r = m.state("r", "rad/s")
    d = m.input("delta", "rad")
    T = m.param("T", 20.0, "s", domain="positive")
    K = m.param("K", 0.5, "1/s", domain="nonzero")
    m.set_dynamics(r=(K * d - r) / T)
    return m


# ------------------------------------------------------------------------------ domains
@pytest.mark.parametrize("domain, good, bad", [
    ("positive", [1e-300, 1.0, 2.5], [0.0, -1.0]),
    ("nonnegative", [0.0, 1.0, 1e-300], [-1e-300, -1.0]),
    ("nonzero", [1.0, -1.0, 0.5, 2.0], [0.0]),
    ("real", [0.0, -3.0, 1.0], []),
])
def test_each_domain_accepts_and_refuses_at_its_boundary(domain, good, bad):
    for v in good:
        assert check_value("a", v, domain) == v
    for v in bad:
        with pytest.raises(ParameterError, match="parameter 'a'"):
            check_value("a", v, domain)


def test_a_nonzero_parameter_of_one_is_accepted():
    m = lag()
    assert m.param_values({"K": 1.0}).tolist() == [20.0, 1.0]
    with pytest.raises(ParameterError, match="parameter 'K': must be != 0"):
        m.param_values({"K": 0.0})


# ------------------------------------------------------------------------------ named vectors
def test_missing_values_error_zero_or_default_as_asked():
    m = lag()
    with pytest.raises(ModelError, match="no value for parameter 'T'"):
        named_vector(m.params, {}, "parameter", "lag")            # missing="error"
    with pytest.raises(ModelError, match="no value for parameter 'K'"):
        named_vector(m.params, {"T": 3.0}, "parameter", "lag", missing="error")
    assert named_vector(m.params, {}, "parameter", "lag", missing="zero").tolist() == [0.0, 0.0]
    assert named_vector(m.params, {"K": 2.0}, "parameter", "lag",
                        missing="default").tolist() == [20.0, 2.0]
    with pytest.raises(ModelError, match="no value for state 'r' \\(it has no default\\)"):
        named_vector(m.states, {}, "state", "lag", missing="default")


# ------------------------------------------------------------------------------ names
def test_unknown_name_suggests_a_parameter_input_or_state():
    m = lag()
    with pytest.raises(ModelError, match="did you mean 'T'"):
        m.sym("TT")
    with pytest.raises(ModelError, match="did you mean 'delta'"):
        m.sym("delt")
    with pytest.raises(ModelError, match="did you mean 'K'"):
        m.var("KK")


def test_dynamics_that_are_not_an_sx_expression_are_refused_by_state_name():
    m = lag()
    for bad in ("abc", None, ca.MX.sym("r")):
        with pytest.raises(ModelError, match="the dynamics of 'r' must be a CasADi SX expression"):
            m.set_dynamics(r=bad)


def test_substitute_nothing_is_the_same_model():
    m = lag().substitute()
    assert m.param_names == ["T", "K"]
    # (K delta - r) / T at r = 0.1, delta = 0.3, defaults T = 20, K = 0.5: (0.15 - 0.1) / 20
    assert m.xdot({"r": 0.1}, {"delta": 0.3})[0] == pytest.approx(0.0025, rel=1e-14)
    m1 = lag().substitute(T=10.0)
    assert m1.param_names == ["K"]
    assert m1.xdot({"r": 0.1}, {"delta": 0.3})[0] == pytest.approx(0.005, rel=1e-14)


def test_an_output_produced_by_two_parts_names_both():
    a, b = Model("a"), Model("b")
    xa, xb = a.state("xa"), b.state("xb")
    a.set_dynamics(xa=-xa)
    b.set_dynamics(xb=-xb)
    a.output("y", xa)
    b.output("y", xb)
    with pytest.raises(ModelError, match=r"output 'y' is produced by two parts \('a' and 'b'\)"):
        interconnect([a, b])


def test_var_returns_the_variable_of_that_exact_name():
    m = Model("ab")
    a = m.state("a", "m")
    m.input("c", "N")
    m.param("b", 2.0, "1/s", domain="positive")
    m.set_dynamics(a=-m.sym("b") * a)
    v = m.var("b")
    assert (v.name, v.default, v.unit, v.domain) == ("b", 2.0, "1/s", "positive")
    assert m.var("c").unit == "N" and m.var("a").unit == "m"
    # substitute checks the value against b's own domain (a state has none)
    with pytest.raises(ParameterError, match="parameter 'b': must be > 0"):
        m.substitute(b=-1.0)


# ------------------------------------------------------------------------------ seed-5 survivors
def two_states():
    m = Model("pair")
    a, b = m.state("a"), m.state("b")
    m.set_dynamics(a=-a, b=-2 * b)
    return m


def test_a_column_or_row_array_is_a_full_length_sequence_but_a_block_is_refused():
    m = Model("four")
    xs = [m.state(n) for n in "abcd"]
    m.set_dynamics(**{n: -s for n, s in zip("abcd", xs)})
    col = np.array([[1.0], [2.0], [3.0], [4.0]])
    assert m.state_vector(col).tolist() == [1.0, 2.0, 3.0, 4.0]
    assert m.state_vector(col.T).tolist() == [1.0, 2.0, 3.0, 4.0]
    # four values as a 2x2 block are not a sequence in state order: refused, nothing reshaped
    with pytest.raises(ModelError, match=r"4 state values needed in the order \[a, b, c, d\]"):
        m.state_vector(np.array([[1.0, 2.0], [3.0, 4.0]]))
    # xdot of the column: -x (the dynamics are -a, -b, -c, -d)
    assert m.xdot(col).tolist() == [-1.0, -2.0, -3.0, -4.0]


def test_an_output_name_that_is_a_string_but_not_an_identifier_is_refused():
    m = two_states()
    for bad in ("a b", "y-1", "1y", ""):
        with pytest.raises(ModelError, match="output name .* must be an identifier"):
            m.output(bad, m.sym("a"))
    with pytest.raises(ModelError, match="output name 3 must be an identifier"):
        m.output(3, m.sym("a"))
    assert m.output("y_1", m.sym("a")).output_names == ["y_1"]


def test_steady_state_of_some_states_holds_the_others_at_the_guess():
    """a' = -a + b + 1, b' = -2 b + 4: both free, b = 2 and a = 3; with b held at 1, a = 2
    (one equation, a' = 0, for one unknown)."""
    m = Model("two")
    a, b = m.state("a"), m.state("b")
    m.set_dynamics(a=-a + b + 1, b=-2 * b + 4)
    assert m.steady_state({}).tolist() == pytest.approx([3.0, 2.0], abs=1e-12)
    assert m.steady_state({}, x_guess={"b": 1.0}, free=["a"]).tolist() == \
        pytest.approx([2.0, 1.0], abs=1e-12)
    assert m.steady_state({}, x_guess={"a": 5.0}, free=["b"]).tolist() == \
        pytest.approx([5.0, 2.0], abs=1e-12)


def test_a_unit_mismatch_names_the_converter_to_write():
    plant, ctrl = Model("plant"), Model("ctrl")
    r = plant.state("r", "rad/s")
    d = plant.input("delta", "rad")
    plant.set_dynamics(r=d - r)
    e = ctrl.state("e")
    ctrl.set_dynamics(e=-e)
    ctrl.output("delta", e, unit="deg")
    with pytest.raises(ModelError, match=r"converter\('delta_deg', 'deg', 'delta', 'rad'\)"):
        interconnect([plant, ctrl])
    ctrl2 = Model("ctrl2")
    e2 = ctrl2.state("e2")
    ctrl2.set_dynamics(e2=-e2)
    ctrl2.output("delta", e2, unit="deg/s")       # '/' is not a name character: deg_s
    with pytest.raises(ModelError, match=r"converter\('delta_deg_s', 'deg/s', 'delta', 'rad'\)"):
        interconnect([plant, ctrl2])


# ------------------------------------------------------------------------------ seed-6 survivors
def test_a_scalar_for_a_vector_is_named_a_scalar():
    m = lag()
    with pytest.raises(ModelError, match=r"1 state values needed in the order \[r\] \(or a dict "
                                         r"by name\), got a scalar; nothing is broadcast"):
        m.state_vector(0.5)
    with pytest.raises(ModelError, match=r"got 2 values"):
        m.state_vector([0.5, 1.0])


def test_an_undeclared_symbol_is_named_in_the_message_and_the_hint():
    m = Model("free")
    xs = m.state("x")
    q, w = ca.SX.sym("q"), ca.SX.sym("w")
    with pytest.raises(ModelError) as err:
        m.set_dynamics(x=q * xs + w)
    msg = str(err.value)
    named = msg.split("uses symbol '")[1].split("'")[0]
    assert named in ("q", "w")
    assert f"declare it with m.param('{named}', default)" in msg


def test_sym_of_a_connected_signal_is_its_symbol_not_its_definition():
    plant, ctrl = Model("plant"), Model("ctrl")
    r = plant.state("r")
    d = plant.input("delta")
    plant.set_dynamics(r=d - r)
    e = ctrl.state("e")
    ctrl.set_dynamics(e=-e)
    ctrl.output("delta", 2 * e)
    loop = interconnect([plant, ctrl])
    s = loop.sym("delta")
    assert s.is_symbolic() and s.name() == "delta"
    # its definition is the controller's output 2 e (signal() resolves it)
    f = ca.Function("f", [loop.x], [loop.signal("delta")])
    assert float(f(ca.DM([0.0, 1.5]))) == 3.0


def test_param_dict_refuses_an_unknown_name_unless_told_not_to():
    m = lag()
    with pytest.raises(ParameterError, match="parameter 'TT': unknown parameter of model 'lag'"):
        m.param_dict({"TT": 3.0})
    assert m.param_dict({"TT": 3.0}, strict=False) == {"T": 20.0, "K": 0.5}
    assert m.param_dict({"T": 3.0}) == {"T": 3.0, "K": 0.5}


def test_a_model_without_states_has_an_empty_state_column():
    m = Model("gain")
    u = m.input("u")
    k = m.param("k", 2.0)
    m.output("y", k * u)
    assert m.x.shape == (0, 1) and m.h.size_in(0) == (0, 1)
    assert float(m.h(ca.DM(0, 1), 1.5, 2.0)) == 3.0


def test_steady_state_refuses_a_free_name_that_is_not_a_state():
    m = two_states()
    with pytest.raises(ModelError, match="free state 'c' is not a state"):
        m.steady_state({}, free=["c"])
    with pytest.raises(ModelError, match="free state 'aa' is not a state; did you mean 'a'"):
        m.steady_state({}, free=["aa"])


def test_a_part_that_feeds_its_own_input_is_refused():
    m = Model("selfish")
    xs = m.state("x")
    u = m.input("u")
    m.outputs["u"] = 2 * xs        # past the builder's refusal (a model assembled by hand)
    m.set_dynamics(x=u - xs)
    other = Model("other")
    z = other.state("z")
    other.set_dynamics(z=-z)
    with pytest.raises(ModelError, match="part 'selfish' feeds its own input 'u'"):
        interconnect([m, other])


@pytest.mark.parametrize("kind", ["state", "input", "param"])
def test_a_variable_named_as_an_existing_output_is_refused_either_order(kind):
    m = Model("clash")
    x = m.state("x")
    m.output("y", 2 * x)
    declare = getattr(m, kind)
    args = ("y", 1.0) if kind == "param" else ("y",)
    with pytest.raises(ModelError, match="model 'clash': variable 'y' has the name of an output"):
        declare(*args)
    m2 = Model("clash2")
    m2.input("u")
    with pytest.raises(ModelError, match="output 'u' has the name of an input;"):
        m2.output("u", m2.state("z"))
    m2.param("k", 1.0)
    with pytest.raises(ModelError, match="output 'k' has the name of a parameter;"):
        m2.output("k", 1.0)
