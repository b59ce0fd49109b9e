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
