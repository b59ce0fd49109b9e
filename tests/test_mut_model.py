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


def _plant_and_controller():
    """plant r' = delta - r; controller e' = -e with the output delta = 2 e (the pair, unconnected)."""
    plant, ctrl = Model("plant"), Model("ctrl")
    r = plant.state("r")
    d = plant.input("delta")
    plant.set_dynamics(r=d - r)
    e = ctrl.state("e")
    ctrl.set_dynamics(e=-e)
    ctrl.output("delta", 2 * e)
    return plant, ctrl, e


def test_sym_of_a_connected_signal_is_its_symbol_not_its_definition():
    plant, ctrl, e = _plant_and_controller()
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


# ------------------------------------------------------------------------------ by class of bug
# Written from the branch coverage of the session's selection (round of seed 8), before its
# sample's survivors were read: each refusal's condition tried on both sides and its message,
# every default path, and results checked by value (worked by hand), not by shape.
def test_check_value_refuses_booleans_non_numbers_and_non_finite_values_by_name():
    for bad in (True, False, "abc", [1.0], 10 ** 400):
        with pytest.raises(ParameterError, match=r"^parameter 'k': must be a number \(got "):
            check_value("k", bad)
    with pytest.raises(ParameterError, match=r"^parameter 'k': must be a number$"):
        check_value("k", None)
    for bad in (float("inf"), -float("inf"), float("nan")):
        with pytest.raises(ParameterError, match=r"^parameter 'k': must be a finite number"):
            check_value("k", bad)
    # a numeric string and a numpy scalar are numbers; the value comes back as a float
    assert check_value("k", "2.5") == 2.5 and type(check_value("k", np.float32(0.5))) is float
    assert check_value("k", -0.0, "nonnegative") == 0.0
    with pytest.raises(ParameterError, match=r"^parameter 'k': must be > 0 \(got -0.0\)$"):
        check_value("k", -0.0, "positive")
    with pytest.raises(ModelError, match=r"^parameter 'k': domain 'pos' is not one of real, "
                                         r"positive, nonnegative, nonzero$"):
        check_value("k", 1.0, "pos")


def test_a_variable_checks_against_its_own_domain():
    from gnc_sym.model import Var

    v = Var("k", ca.SX.sym("k"), 1.0, "1/s", "positive")
    assert v.check(3) == 3.0
    with pytest.raises(ParameterError, match=r"^parameter 'k': must be > 0 \(got 0\)$"):
        v.check(0)


def test_an_unknown_name_far_from_every_name_gets_no_suggestion():
    m = lag()
    with pytest.raises(ModelError, match=r"^model 'lag' has no variable 'zzzz'$"):
        m.sym("zzzz")
    with pytest.raises(ModelError, match=r"^model 'lag' has no variable 'zzzz'$"):
        m.var("zzzz")


def test_named_vector_names_the_first_unknown_name_and_the_known_ones():
    m = lag()
    with pytest.raises(ModelError, match=r"^model 'lag': 'zz' is not a parameter \(its "
                                         r"parameters: T, K\)$"):
        named_vector(m.params, {"T": 1.0, "zz": 1.0, "TT": 2.0}, "parameter", "lag")
    with pytest.raises(ModelError, match=r"'TT' is not a parameter \(its parameters: T, K\); "
                                         r"did you mean 'T'\?$"):
        named_vector(m.params, {"TT": 2.0}, "parameter", "lag")
    with pytest.raises(ModelError, match=r"'r' is not a state \(its states: none\)"):
        Model("none").state_vector({"r": 1.0})
    with pytest.raises(ModelError, match=r"no value for state 'r'; give every state by name, "
                                         r"or fill=0 to give those left out a value explicitly"):
        m.state_vector({})


def test_fill_gives_every_value_left_out_of_a_dict_and_must_be_finite():
    m = two_states()
    assert m.state_vector({"b": 3.0}, fill=0.0).tolist() == [0.0, 3.0]
    assert m.state_vector({"a": 3.0}, fill=-2.5).tolist() == [3.0, -2.5]
    # fill overrides missing= (a state has no default, so "default" alone would refuse)
    assert m.state_vector({}, missing="default", fill=1.5).tolist() == [1.5, 1.5]
    assert m.input_vector({}) .tolist() == []
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ModelError, match=r"model 'pair': state 'fill' must be finite"):
            m.state_vector({}, fill=bad)
    with pytest.raises(ModelError, match=r"model 'pair': state 'fill' must be a number"):
        m.state_vector({}, fill="x")


def test_sequences_of_values_are_numbers_checked_one_by_one():
    m = two_states()
    assert m.state_vector(ca.DM([1.0, 2.0])).tolist() == [1.0, 2.0]
    assert m.state_vector(np.array([[[1.0, 2.0]]])).tolist() == [1.0, 2.0]
    with pytest.raises(ModelError, match=r"4 state values needed|2 state values needed"):
        m.state_vector(np.ones((1, 2, 2)))
    with pytest.raises(ModelError, match=r"^model 'pair': state values must be numbers, by name "
                                         r"\(a dict\) or a sequence of 2 in the order "
                                         r"\['a', 'b'\]$"):
        m.state_vector(["a", "b"])
    with pytest.raises(ModelError, match=r"^model 'pair': state 'b' must be finite \(got (np\.float64\()?nan\)+$"):
        m.state_vector([1.0, float("nan")])
    with pytest.raises(ModelError, match=r"^model 'pair': state 'a' must be a number "
                                         r"\(got 'abc'\)$"):
        m.state_vector({"a": "abc", "b": 1.0})
    with pytest.raises(ModelError, match=r"^model 'pair': state 'b' must be finite"):
        m.state_vector({"a": 1.0, "b": float("inf")})
    # a parameter sequence is checked against each parameter's domain, in declared order
    lg = lag()
    assert lg.param_values([3.0, -1.0]).tolist() == [3.0, -1.0]
    with pytest.raises(ParameterError, match=r"^parameter 'K': must be != 0 \(got (np\.float64\()?0\.0\)+$"):
        lg.param_values([3.0, 0.0])
    with pytest.raises(ParameterError, match=r"^parameter 'T': must be > 0 \(got (np\.float64\()?-3\.0\)+$"):
        lg.param_values((-3.0, 1.0))
    with pytest.raises(ModelError, match=r"2 parameter values needed in the order \[T, K\]"):
        lg.param_values([3.0])


def test_a_model_name_must_be_a_non_empty_string():
    for bad in ("", "   ", 3, None):
        with pytest.raises(ModelError, match=r"^Model: the name must be a non-empty string"):
            Model(bad)
    assert Model(" m ").name == " m "


def test_a_variable_name_must_be_a_new_identifier_across_states_inputs_and_parameters():
    m = Model("names")
    for bad in ("a b", "1x", "", 3):
        with pytest.raises(ModelError, match=r"^model 'names': variable name .* must be an "
                                             r"identifier \(letters, digits, _\)$"):
            m.state(bad)
    m.state("a")
    m.input("b")
    m.param("c", 1.0)
    for kind, name in (("state", "b"), ("input", "c"), ("param", "a"), ("input", "a"),
                       ("state", "c"), ("param", "b")):
        args = (name, 1.0) if kind == "param" else (name,)
        with pytest.raises(ModelError, match=rf"^model 'names': variable '{name}' defined twice$"):
            getattr(m, kind)(*args)
    assert (m.state_names, m.input_names, m.param_names) == (["a"], ["b"], ["c"])


def test_a_parameter_without_default_must_be_given_and_a_bad_default_declares_nothing():
    m = Model("nodef")
    x = m.state("x")
    k = m.param("k", None, domain="positive")
    m.set_dynamics(x=-k * x)
    assert m.defaults() == {"k": None}
    with pytest.raises(ParameterError, match=r"^parameter 'k': has no default; give a value$"):
        m.param_values()
    assert m.param_values({"k": 2.0}).tolist() == [2.0]
    assert m.xdot([3.0], params={"k": 2.0}).tolist() == [-6.0]
    with pytest.raises(ParameterError, match=r"^parameter 'T': must be > 0 \(got -1\)$"):
        m.param("T", -1, domain="positive")
    with pytest.raises(ModelError, match=r"domain 'bogus' of 'T' is not one of real, positive, "
                                         r"nonnegative, nonzero$"):
        m.param("T", 1.0, domain="bogus")
    assert m.param_names == ["k"]
    assert lag().defaults() == {"T": 20.0, "K": 0.5}


def test_an_expression_with_a_constant_that_is_not_finite_is_refused():
    m = Model("c")
    x = m.state("x")
    for bad in (x + float("inf"), x * float("nan"), float("inf")):
        with pytest.raises(ModelError, match=r"^model 'c': the dynamics of 'x' has a constant "
                                             r"that is not finite \((inf|nan)\)"):
            m.set_dynamics(x=bad)
    m.set_dynamics(x=1e308 - x)                # large but finite
    assert m.xdot([1.0]).tolist() == [1e308]
    m.set_dynamics(x=2.5)                      # a number is an expression
    assert m.xdot([1.0]).tolist() == [2.5]
    with pytest.raises(ModelError, match=r"must be a scalar expression, got shape \(2, 1\)"):
        m.output("y", ca.vertcat(x, x))


def test_dynamics_and_updates_from_a_mapping_and_keywords_together():
    m = Model("mix")
    a, b = m.state("a"), m.state("b")
    m.set_dynamics({"a": a, "b": 3 * b}, a=-a)          # the keyword wins over the mapping
    assert m.xdot([1.0, 2.0]).tolist() == [-1.0, 6.0]
    m.set_update({"a": a + 1}, b=2 * b)
    g = ca.Function("g", [m.x], [ca.vertcat(m.updates["a"], m.updates["b"])])
    assert np.array(g([1.0, 2.0])).ravel().tolist() == [2.0, 4.0]
    with pytest.raises(ModelError, match=r"^model 'mix': 'c' is not a state \(states: a, b\)$"):
        m.set_update(c=a)
    with pytest.raises(ModelError, match=r"'aa' is not a state \(states: a, b\); did you mean"):
        m.set_update(aa=a)
    with pytest.raises(ModelError, match=r"^model 'none': 'w' is not a state \(states: none\)$"):
        Model("none").set_dynamics(w=1.0)


def test_missing_dynamics_and_outputs_are_named():
    m = Model("half")
    a, b = m.state("a"), m.state("b")
    m.set_dynamics(a=-a)
    with pytest.raises(ModelError, match=r"no dynamics for states \['b'\]"):
        m.f_expl_expr
    m.output("y", a)
    with pytest.raises(ModelError, match=r"^model 'half': output 'y' defined twice$"):
        m.output("y", b)
    assert m.y.shape == (1, 1) and two_states().y.shape == (0, 1)
    assert m.output_units == {}
    m.output("z", b, unit="m")
    assert m.output_units == {"z": "m"}


def test_functions_carry_their_names_and_the_model_prints_by_name():
    m = lag()
    m.output("r_deg", 180 / np.pi * m.sym("r"), unit="deg/s")
    f, h = m.f, m.h
    assert (f.name(), f.name_in(), f.name_out()) == ("lag", ["x", "u", "p"], ["xdot"])
    assert (h.name(), h.name_in(), h.name_out()) == ("lag_h", ["x", "u", "p"], ["y"])
    # h at r = pi/180 rad/s: 1 deg/s
    assert float(h(np.pi / 180, 0.0, [20.0, 0.5])) == pytest.approx(1.0, rel=1e-15)
    assert repr(m) == "Model('lag', x=['r'], u=['delta'], p=['T', 'K'])"
    assert (m.u.shape, m.p.shape, Model("e").u.shape, Model("e").p.shape) == \
        ((1, 1), (2, 1), (0, 1), (0, 1))


def test_xdot_inputs_default_to_zero_only_when_not_given_and_params_or_p():
    m = lag()
    # (K delta - r) / T at r = 1, delta = 0: -1/20
    assert m.xdot([1.0]).tolist() == [-0.05]
    with pytest.raises(ModelError, match=r"no value for input 'delta'"):
        m.xdot([1.0], {})
    assert m.xdot([1.0], [0.2], p={"T": 10.0}).tolist() == pytest.approx([(0.1 - 1.0) / 10])
    assert m.xdot([1.0], [0.2], p=[10.0, 1.0]).tolist() == pytest.approx([(0.2 - 1.0) / 10])
    with pytest.raises(ModelError, match=r"^model 'lag': give params=, not both params= and p=$"):
        m.xdot([1.0], [0.2], params={"T": 10.0}, p={"T": 10.0})


def test_dot_and_signal_by_name():
    plant, ctrl, e = _plant_and_controller()
    ctrl.output("e2", e * e)
    loop = interconnect([plant, ctrl])
    x = ca.DM([0.5, 1.5])                       # r, e
    ev = ca.Function("ev", [loop.x], [ca.vertcat(loop.dot("r"), loop.signal("delta"),
                                                 loop.signal("e2"), loop.signal("r"),
                                                 loop.dot("e"))])
    # r' = delta - r = 2 e - r = 2.5; delta = 3; e2 = 2.25; r = 0.5; e' = -1.5
    assert np.array(ev(x)).ravel().tolist() == [2.5, 3.0, 2.25, 0.5, -1.5]
    with pytest.raises(ModelError, match=r"^model 'loop': 'rr' is not a state; did you mean 'r'"):
        loop.dot("rr")
    with pytest.raises(ModelError, match=r"^model 'loop': 'delta' is not a state$"):
        loop.dot("delta")
    with pytest.raises(ModelError, match=r"has no variable 'delta'"):
        loop.var("delta")              # a signal is not a Var
    with pytest.raises(ModelError, match=r"has no variable 'q'"):
        loop.signal("q")


def _chain():
    """plant r' = u - r; sensor y_m = 3 r (no state); controller u = -2 y_m + ref (ref external)."""
    plant, sensor, ctrl = Model("plant"), Model("sensor"), Model("ctrl")
    r = plant.state("r")
    u = plant.input("u")
    plant.set_dynamics(r=u - r)
    sensor.output("y_m", 3 * sensor.input("r"))
    ctrl.output("u", -2 * ctrl.input("y_m") + ctrl.input("ref"))
    return interconnect([plant, sensor, ctrl], name="chain")


def test_a_chain_of_signals_is_resolved_to_the_states_and_a_kept_signal_stays():
    loop = _chain()
    assert loop.input_names == ["ref"] and set(loop.signals) == {"r", "y_m", "u"}
    assert loop.output_names == ["y_m", "u"]
    # r' = -6 r + ref - r = -7 r + ref
    assert loop.xdot([1.0], [0.5]).tolist() == [-6.5]
    assert loop.linearise().A.tolist() == [[-7.0]]
    kept = loop.resolve(loop._f["r"], keep=["u"])
    assert ca.depends_on(kept, loop.sym("u")) and not ca.depends_on(kept, loop.sym("y_m"))
    fk = ca.Function("fk", [loop.x, loop.sym("u")], [kept])
    assert float(fk(1.0, 4.0)) == 3.0


def test_signals_are_ordered_after_the_signals_they_depend_on():
    loop = _chain()
    assert list(loop.signals) == ["r", "y_m", "u"]          # u needs y_m, y_m needs r


def test_an_algebraic_loop_names_its_cycle():
    a, b = Model("a"), Model("b")
    a.output("y1", 2 * a.input("y2"))
    b.output("y2", 3 * b.input("y1"))
    s = a.state("s")
    a.set_dynamics(s=-s)
    with pytest.raises(ModelError, match=r"algebraic loop through the signals "
                                         r"(y2 -> y1 -> y2|y1 -> y2 -> y1); break it"):
        interconnect([a, b], name="al")


def test_substitute_unknown_name_and_what_it_carries():
    loop = _chain()
    m = lag()
    with pytest.raises(ParameterError, match=r"^parameter 'TT': unknown parameter of model 'lag'; "
                                             r"did you mean 'T'\?$"):
        m.substitute(TT=1.0)
    m.output("y", 2 * m.sym("K") * m.sym("r"), unit="rad/s")
    m.set_update(r=m.sym("K") + m.sym("r"))
    m.description = "a lag"
    s = m.substitute({"T": 10.0}, K=2.0)
    assert s.param_names == [] and s.description == "a lag" and s.output_units == {"y": "rad/s"}
    # (2 * 0.5 - 1) / 10 ... r = 1, delta = 0.5: (K delta - r)/T = (1 - 1)/10 = 0; y = 2 K r = 4
    assert s.xdot([1.0], [0.5]).tolist() == [0.0]
    assert s.linearise([1.0], [0.5]).C.tolist() == [[4.0]]
    g = ca.Function("g", [s.x], [s.updates["r"]])
    assert float(g(1.0)) == 3.0
    sl = loop.substitute()
    assert list(sl.signals) == list(loop.signals) and sl.xdot([1.0], [0.5]).tolist() == [-6.5]


def test_linearise_without_outputs_is_the_full_state_with_names_and_units():
    m = Model("osc")
    x, v = m.state("x", "m"), m.state("v", "m/s")
    F = m.input("F", "N")
    w = m.param("w", 2.0, "rad/s")
    m.set_dynamics(x=v, v=-w * w * x + F)
    ss = m.linearise()                            # the origin
    assert ss.A.tolist() == [[0.0, 1.0], [-4.0, 0.0]] and ss.B.tolist() == [[0.0], [1.0]]
    assert ss.C.tolist() == [[1.0, 0.0], [0.0, 1.0]] and ss.D.tolist() == [[0.0], [0.0]]
    assert ss.output_names == ["x", "v"] and ss.input_names == ["F"]
    assert ss.units == {"x": "m", "v": "m/s", "F": "N"}
    # a dict that leaves a name out is refused unless fill= gives it
    with pytest.raises(ModelError, match=r"no value for state 'v'"):
        m.linearise({"x": 1.0})
    assert m.linearise({"x": 1.0}, fill=0.0, params={"w": 3.0}).A.tolist() == \
        [[0.0, 1.0], [-9.0, 0.0]]
    m.output("e", x * x, unit="m^2")
    m.output("g", v)                              # no unit: not in units
    ss = m.linearise({"x": 1.5, "v": 0.0}, [0.0])
    assert ss.C.tolist() == [[3.0, 0.0], [0.0, 1.0]] and ss.D.tolist() == [[0.0], [0.0]]
    assert ss.output_names == ["e", "g"]
    assert ss.units == {"x": "m", "v": "m/s", "F": "N", "e": "m^2"}


def test_linearise_record_writes_c_and_d_only_when_the_model_has_outputs():
    from gnc_sym.derivation import Derivation

    m = lag()
    d = Derivation("no outputs")
    m.linearise({"r": 0.0}, {"delta": 0.0}, record=d)
    assert [st.statement for st in d.steps if st.statement.startswith("The matrix")] == \
        ["The matrix A", "The matrix B"]
    m.output("y", 3 * m.sym("r"))
    d = Derivation("outputs")
    m.linearise({"r": 0.0}, {"delta": 0.0}, record=d)
    assert [st.statement for st in d.steps if st.statement.startswith("The matrix")] == \
        ["The matrix A", "The matrix B", "The matrix C", "The matrix D"]   # D = 0: no entry
    vals = {st.statement: st.value for st in d.steps if st.value is not None}
    assert vals["C[y, r] at the operating point"] == 3.0
    assert vals["B[r, delta] at the operating point"] == pytest.approx(0.5 / 20.0)


def _first_order(name, state, inp, a=1.0, unit=""):
    m = Model(name)
    x = m.state(state, unit)
    u = m.input(inp, unit)
    m.set_dynamics(**{state: a * (u - x)})
    return m


def test_interconnect_refuses_no_parts_a_non_model_and_a_state_in_two_parts():
    for bad in ([], [lag(), "ship"], [None]):
        with pytest.raises(ModelError, match=r"^interconnect 'loop': parts must be a non-empty "
                                             r"list of Model$"):
            interconnect(bad)
    with pytest.raises(ModelError, match=r"^interconnect 'twice': state 'x' is in two parts; "):
        interconnect([_first_order("a", "x", "u"), _first_order("b", "x", "v")], name="twice")


def test_parameters_of_one_name_must_agree_in_unit_and_default():
    def part(name, state, default, unit):
        m = Model(name)
        x = m.state(state)
        m.set_dynamics(**{state: -m.param("k", default, unit) * x})
        return m
    loop = interconnect([part("a", "x", 2.0, "1/s"), part("b", "z", 2.0, "1/s")])
    assert loop.param_names == ["k"] and loop.xdot([1.0, 2.0]).tolist() == [-2.0, -4.0]
    with pytest.raises(ModelError, match=r"^interconnect 'loop': parameter 'k' is 2.0 1/s in one "
                                         r"part and 2.0 Hz in 'b'; one name is one parameter"):
        interconnect([part("a", "x", 2.0, "1/s"), part("b", "z", 2.0, "Hz")])
    with pytest.raises(ModelError, match=r"parameter 'k' is 2.0 1/s in one part and 3.0 1/s in 'b'"):
        interconnect([part("a", "x", 2.0, "1/s"), part("b", "z", 3.0, "1/s")])


def test_one_output_feeds_every_input_of_its_name():
    ctrl = Model("ctrl")
    e = ctrl.state("e")
    ctrl.set_dynamics(e=-e)
    ctrl.output("u", 2 * e)
    loop = interconnect([_first_order("p1", "x1", "u"), _first_order("p2", "x2", "u", a=3.0),
                         ctrl])
    assert loop.input_names == [] and list(loop.signals) == ["u"]
    # x1' = 2 e - x1, x2' = 3 (2 e - x2), e' = -e at x1 = 1, x2 = 2, e = 0.5
    assert loop.xdot([1.0, 2.0, 0.5]).tolist() == [0.0, -3.0, -0.5]


def test_an_input_of_two_parts_fed_by_nothing_is_one_input_of_the_loop():
    loop = interconnect([_first_order("p1", "x1", "w"), _first_order("p2", "x2", "w", a=3.0)])
    assert loop.input_names == ["w"]
    # x1' = w - x1, x2' = 3 (w - x2) at x = (1, 2), w = 4
    assert loop.xdot([1.0, 2.0], [4.0]).tolist() == [3.0, 6.0]
    with pytest.raises(ModelError, match=r"signal 'w' is in 'rad' as the input of 'p1' and in "
                                         r"'deg' as the input of 'p2'"):
        interconnect([_first_order("p1", "x1", "w", unit="rad"),
                      _first_order("p2", "x2", "w", unit="deg")])


def test_an_input_is_fed_by_an_output_before_a_state_of_the_same_name():
    def parts():
        plant = _first_order("plant", "r", "u")
        sensor = Model("sensor")
        b = sensor.state("b")
        sensor.set_dynamics(b=0 * b)
        ctrl = Model("ctrl")
        ctrl.output("u", -ctrl.input("r") + ctrl.input("b"))
        return plant, sensor, ctrl
    loop = interconnect(parts())
    # u = -r + b: r' = u - r = -2 r + b at r = 1, b = 3
    assert loop.xdot([1.0, 3.0]).tolist() == [1.0, 0.0]
    # a part with an output named like the sensor's state b: the output feeds the controller
    other = Model("other")
    z = other.state("z")
    other.set_dynamics(z=0 * z)
    other.output("b", 5 * z)
    loop2 = interconnect([*parts(), other])
    # u = -r + 5 z: r' = -2 r + 5 z at r = 1, b = 3, z = 2
    assert loop2.state_names == ["r", "b", "z"]
    assert loop2.xdot([1.0, 3.0, 2.0]).tolist() == [8.0, 0.0, 0.0]


def test_a_state_that_feeds_an_input_checks_the_units_of_both_ends():
    plant = _first_order("plant", "r", "u", unit="rad/s")
    ctrl = Model("ctrl")
    ctrl.output("u", -ctrl.input("r", unit="deg/s"), unit="rad/s")
    with pytest.raises(ModelError, match=r"signal 'r' is in 'rad/s' as the state of 'plant' and "
                                         r"in 'deg/s' as the input of 'ctrl'"):
        interconnect([plant, ctrl])


def test_external_and_inputs_name_only_unconnected_inputs():
    plant = _first_order("plant", "r", "u")
    ctrl = Model("ctrl")
    ctrl.output("u", ctrl.input("ref") - 2 * ctrl.input("r") + ctrl.input("d"))
    with pytest.raises(ModelError, match=r"^interconnect 'loop': external= 'u' is not an "
                                         r"unconnected input of any part \(unconnected: ref, d\)$"):
        interconnect([plant, ctrl], external=["u"])
    with pytest.raises(ModelError, match=r"external= 'refs' is not an unconnected input of any "
                                         r"part \(unconnected: ref, d\); did you mean 'ref'"):
        interconnect([plant, ctrl], external=["refs"])
    with pytest.raises(ModelError, match=r"\(unconnected: none\)"):
        interconnect([_first_order("a", "x", "y"), _first_order("b", "y", "x")], external=["q"])
    loop = interconnect([plant, ctrl], inputs=["d", "ref"])
    assert loop.input_names == ["d", "ref"]
    # u = ref - 2 r + d; r' = u - r = ref + d - 3 r at r = 1, d = 0.5, ref = 4
    assert loop.xdot([1.0], {"d": 0.5, "ref": 4.0}).tolist() == [1.5]
    with pytest.raises(ModelError, match=r"^interconnect 'loop': 'u' is connected inside the loop "
                                         r"and cannot also be an external input$"):
        interconnect([plant, ctrl], inputs=["u", "ref", "d"])
    with pytest.raises(ModelError, match=r"^interconnect 'loop': 'reff' is not an input of any "
                                         r"part; did you mean 'ref'"):
        interconnect([plant, ctrl], inputs=["reff", "d"])
    with pytest.raises(ModelError, match=r"^interconnect 'loop': input 'd' of a part is fed by "
                                         r"nothing and not listed in inputs=$"):
        interconnect([plant, ctrl], inputs=["ref"])


def test_outputs_of_the_loop_by_name_and_their_units():
    plant = _first_order("plant", "r", "u")
    plant.output("r_deg", 180 / np.pi * plant.sym("r"), unit="deg/s")
    ctrl = Model("ctrl")
    ctrl.output("u", -2 * ctrl.input("r"), unit="rad")
    ctrl.output("spare", ctrl.sym("r") * 0 + 7.0)
    loop = interconnect([plant, ctrl], description="a loop")
    assert loop.description == "a loop" and loop.output_names == ["r_deg", "u", "spare"]
    assert loop.output_units == {"r_deg": "deg/s", "u": "rad"}
    sel = interconnect([plant, ctrl], outputs=["u", "r", "r_deg"])
    assert sel.output_names == ["u", "r", "r_deg"]
    h = ca.Function("h", [sel.x], [sel.y])
    # at r = pi/180: u = -2 r, r, and 1 deg/s
    assert np.array(h(np.pi / 180)).ravel() == pytest.approx([-np.pi / 90, np.pi / 180, 1.0],
                                                             rel=1e-15)
    plant2 = _first_order("plant2", "x", "u")
    sensor = Model("sensor")
    sensor.output("x_m", 3 * sensor.input("x"))
    ctrl2 = Model("ctrl2")
    ctrl2.output("u", -ctrl2.input("x_m"))
    sel2 = interconnect([plant2, sensor, ctrl2], outputs=["x", "x_m"])
    h2 = ca.Function("h2", [sel2.x], [sel2.y])
    assert np.array(h2(2.0)).ravel().tolist() == [2.0, 6.0]
    with pytest.raises(ModelError, match=r"^interconnect 'loop': no output, signal or state named "
                                         r"'x_mm'; did you mean 'x_m'"):
        interconnect([plant2, sensor, ctrl2], outputs=["x_mm"])
    # a state that feeds nothing, and a signal that is no part's output (selected away)
    extra = Model("extra")
    w = extra.state("w")
    extra.set_dynamics(w=-w)
    sel3 = interconnect([plant2, sensor, ctrl2, extra], outputs=["w", "x", "x_m"])
    h3 = ca.Function("h3", [sel3.x], [sel3.y])
    assert np.array(h3([2.0, 5.0])).ravel().tolist() == [5.0, 2.0, 6.0]
    assert sel3.output_names == ["w", "x", "x_m"]
    sel4 = interconnect([plant2, sensor, ctrl2], outputs=["x"])
    f4 = ca.Function("f4", [sel4.x], [sel4.signal("x_m"), sel4.signal("u")])
    assert [float(v) for v in f4(2.0)] == [6.0, -6.0]
    with pytest.raises(ModelError, match=r"^interconnect 'loop': no output, signal or state named "
                                         r"'q'$"):
        interconnect([plant2, sensor, ctrl2], outputs=["q"])


def test_a_loop_of_loops_keeps_the_inner_signals_and_updates():
    inner = _chain()                       # r' = -7 r + ref; signals r, y_m, u
    inner.set_update(r=0.5 * inner.sym("r"))
    ref = Model("refgen")
    s = ref.state("s")
    ref.set_dynamics(s=-s)
    ref.output("ref", 2 * s)
    outer = interconnect([inner, ref], name="outer")
    assert outer.input_names == [] and set(outer.signals) == {"r", "y_m", "u", "ref"}
    # r' = -7 r + 2 s at r = 1, s = 3; s' = -3
    assert outer.xdot([1.0, 3.0]).tolist() == [-1.0, -3.0]
    g = ca.Function("g", [outer.x], [outer.updates["r"]])
    assert float(g([4.0, 0.0])) == 2.0
    assert list(outer.signals).index("ref") < list(outer.signals).index("u")


def test_ident_makes_a_name_of_a_unit():
    from gnc_sym.model import _ident

    assert [_ident(t) for t in ("deg/s", "/s/", "//", "", "m s^-1", "rad")] == \
        ["deg_s", "s", "u", "u", "m_s__1", "rad"]


# ------------------------------------------------------------------------------ seed-8 survivors
def test_a_value_that_is_no_number_at_all_is_refused_by_name():
    m = two_states()
    for bad, shown in ((None, "None"), ([1.0], r"\[1.0\]"), ({"x": 1}, r"\{'x': 1\}")):
        with pytest.raises(ModelError, match=rf"^model 'pair': state 'a' must be a number "
                                             rf"\(got {shown}\)$"):
            m.state_vector({"a": bad, "b": 1.0})


def test_only_missing_default_says_it_has_no_default():
    m = two_states()
    for how in ("error", "zero ", "abc", "a"):
        with pytest.raises(ModelError) as err:
            m.state_vector({"a": 1.0}, missing=how)
        assert "it has no default" not in str(err.value)
    # a rule that is none of the three is refused by name (it used to act as "error")
    for how in ("zero ", "abc", "defualt", None):
        with pytest.raises(ModelError, match=rf"^model 'pair': missing={how!r} is not one of "
                                             r"error, zero, default$"):
            m.state_vector({"a": 1.0, "b": 2.0}, missing=how)


def test_steady_state_that_newton_cannot_find_is_refused_by_name():
    m = Model("noroot")
    x = m.state("x")
    m.set_dynamics(x=x * x + 1)
    with pytest.raises(ModelError, match=r"^model 'noroot': no steady state found for \['x'\] at "
                                         r"these inputs and parameters"):
        m.steady_state({})
    m2 = Model("noroot2")
    y = m2.state("y")
    m2.set_dynamics(y=ca.atan(y) + 2)      # |atan| < pi/2 < 2: no root, Newton diverges
    with pytest.raises(ModelError, match=r"no steady state found for \['y'\]"):
        m2.steady_state({}, x_guess=[1.0])
