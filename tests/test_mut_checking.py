"""gnc_sym.checking, the decisions of ``gnc-sym check`` (issue 24, mutation score).

Every test asserts a value worked by hand: the tolerance boundary |g − m| <= atol + rtol |m| at
exactly representable numbers, the cross-track Jacobian of ẏ_e = U sin ψ, ψ̇ = r,
ṙ = (K δ − r)/T written out by hand, parsed arithmetic evaluated by hand, and the bounds of
:data:`gnc_sym.checking.LIMITS` at and one past the limit. A wrong answer called right (or a
right one called wrong) is the failure each test guards.
"""
from __future__ import annotations

import math
import random

import casadi as ca
import numpy as np
import pytest
import sympy

from gnc_sym import checking
from gnc_sym.errors import ParameterError
from gnc_sym.models import ship

U, T, K = sympy.symbols("U T K", positive=True)
x = sympy.Symbol("x", real=True)


def _num(g, m, rtol, atol):
    res = checking.compare({"A": sympy.Matrix([[g]])}, None, {"A": np.array([[m]])},
                           rtol=rtol, atol=atol)
    return res, res["entries"][0]


# ------------------------------------------------------------------------------------------------
# numeric entries: |g - m| <= atol + rtol |m|, at the boundary (dyadic numbers: exact)
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("m", [1.0, -1.0])
def test_numeric_entry_exactly_at_the_tolerance_is_equal_and_just_past_it_is_not(m):
    # atol + rtol |m| = 0.25 + 0.5 * 1 = 0.75: g = m +- 0.75 is on the boundary
    for g in (m + 0.75, m - 0.75):
        res, e = _num(sympy.Rational(repr(g)), m, 0.5, 0.25)
        assert e["equal"] is True and res["equal"] is True
        assert e["verdict"] == "within_tolerance" and res["verdict"] == "within_tolerance"
        assert e["max_rel_gap"] == 0.75 and res["max_rel_gap"] == 0.75     # 0.75 / max(|m|, atol)
        assert e["given"] == g and e["model"] == m and e["points"] == 1
    res, e = _num(sympy.Rational(m + 0.8125), m, 0.5, 0.25)
    assert e["equal"] is False and res["equal"] is False and e["verdict"] == "different"
    assert res["verdict"] == "different" and res["counterexample"] is None


def test_numeric_entry_tolerance_relative_to_the_model_not_to_the_answer():
    # m = 4, g = 6: |g - m| = 2; rtol |m| = 0.5 * 4 = 2 -> equal; rtol |g| would be 3
    _res, e = _num(sympy.Integer(6), 4.0, 0.5, 0.0)
    assert e["equal"] is True
    # m = 6, g = 4: rtol |m| = 3 >= 2 -> equal; m = 4, g = 6.5 -> 2.5 > 2 -> different
    assert _num(sympy.Integer(4), 6.0, 0.5, 0.0)[1]["equal"] is True
    assert _num(sympy.Rational(13, 2), 4.0, 0.5, 0.0)[1]["equal"] is False
    # near zero the gap is absolute: m = 0, g = 0.5, atol = 0.25: gap 0.5 / 0.25 = 2
    _res, e = _num(sympy.Rational(1, 2), 0.0, 0.0, 0.25)
    assert e["equal"] is False and e["max_rel_gap"] == 2.0


def test_the_same_number_is_identical_and_the_weakest_entry_decides():
    G = sympy.Matrix([[1, sympy.Rational(3, 2)]])
    res = checking.compare({"A": G}, None, {"A": np.array([[1.0, 1.5]])})
    assert res["equal"] is True and res["verdict"] == "identical" and res["max_rel_gap"] == 0
    assert [e["verdict"] for e in res["entries"]] == ["identical", "identical"]
    G = sympy.Matrix([[1, sympy.Rational(3, 2)], [2, 5]])
    Mn = np.array([[1.0, 1.5 * (1 + 1e-9)], [3.0, 5.0]])
    res = checking.compare({"A": G}, None, {"A": Mn})
    assert [e["verdict"] for e in res["entries"]] == ["identical", "within_tolerance",
                                                      "different", "identical"]
    assert res["verdict"] == "different" and res["equal"] is False
    assert [(e["row"], e["col"]) for e in res["entries"]] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    # the largest gap of the entries that are equal: |1.5 - 1.5(1 + 1e-9)| / 1.5(1 + 1e-9)
    assert res["max_rel_gap"] == pytest.approx(1e-9 / (1 + 1e-9), rel=1e-6)
    res = checking.compare({"A": G[:1, :]}, None, {"A": Mn[:1, :]})
    assert res["verdict"] == "within_tolerance" and res["equal"] is True


def test_a_complex_or_infinite_numeric_entry_is_refused():
    for g in (sympy.sqrt(-1), sympy.I + 1):
        with pytest.raises(ParameterError, match="not a finite real number"):
            _num(g, 0.0, 1e-6, 1e-9)


# ------------------------------------------------------------------------------------------------
# symbolic entries: SymPy equivalence, then points
# ------------------------------------------------------------------------------------------------

def _sym(g, m, rtol=1e-6, atol=1e-9):
    res = checking.compare({"A": sympy.Matrix([[g]])}, lambda *_: m, {"A": np.zeros((1, 1))},
                           rtol=rtol, atol=atol)
    return res, res["entries"][0]


def test_symbolic_entries_identical_within_tolerance_and_different():
    res, e = _sym(U * (sympy.sin(x) ** 2 + sympy.cos(x) ** 2), U)
    assert e["equal"] is True and e["verdict"] == "identical" and e["points"] == 0
    # U (1 + 1e-8) against U: relative gap 1e-8 everywhere, within rtol 1e-6
    res, e = _sym(U * sympy.Rational(100000001, 100000000), U)
    assert e["equal"] is True and e["verdict"] == "within_tolerance" and e["points"] > 5
    assert e["max_rel_gap"] == pytest.approx(1e-8, rel=1e-6)
    assert res["max_rel_gap"] == pytest.approx(1e-8, rel=1e-6) and res["counterexample"] is None
    # the same with rtol 1e-9: different (the relative gap is 1e-8 > 1e-9 + atol / U)
    res, e = _sym(U * sympy.Rational(100000001, 100000000), U, rtol=1e-9, atol=0.0)
    assert e["equal"] is False and e["verdict"] == "different" and res["equal"] is False
    # -1/T against -T: different, and the first nice point T = 2 disagrees: -2 vs -1/2
    res, e = _sym(-T, -1 / T)
    assert e["equal"] is False and e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce["point"] == {"T": 2.0}
    assert ce["entries"] == [{"matrix": "A", "row": 0, "col": 0, "given": -2.0, "model": -0.5}]


def test_counterexample_where_every_differing_entry_disagrees():
    # U against 2 agrees at U = 2 (the first nice point), U against U^2 differs there; both
    # differ at U = 3, the second nice point
    G = sympy.Matrix([[U, U]])
    ms = {(0, 0): sympy.Integer(2), (0, 1): U ** 2}
    res = checking.compare({"A": G}, lambda _n, i, j: ms[(i, j)], {"A": np.zeros((1, 2))})
    assert res["equal"] is False
    ce = res["counterexample"]
    assert ce["point"] == {"U": 3.0}
    assert [(e["given"], e["model"]) for e in ce["entries"]] == [(3.0, 2.0), (3.0, 9.0)]


def test_counterexample_falls_back_to_the_first_entrys_point():
    # x + |x| differs from 0 only for x > 0, x - |x| only for x < 0: never both; the point is
    # the first nice real value where the first one differs, x = 1 (then x + |x| = 2)
    G = sympy.Matrix([[x + sympy.Abs(x), x - sympy.Abs(x)]])
    res = checking.compare({"A": G}, lambda *_: sympy.Integer(0), {"A": np.zeros((1, 2))})
    assert [e["equal"] for e in res["entries"]] == [False, False]
    ce = res["counterexample"]
    assert ce["point"] == {"x": 1.0}
    assert [(e["given"], e["model"]) for e in ce["entries"]] == [(2.0, 0.0), (0.0, 0.0)]


def test_points_respect_the_domains():
    a = sympy.Symbol("a", positive=True)
    b = sympy.Symbol("b", nonnegative=True)
    c = sympy.Symbol("c", nonzero=True, real=True)
    d = sympy.Symbol("d", real=True)
    pts = list(checking._points([d, c, b, a], n_random=300, seed=3))
    assert len(pts) == 7 + 300
    assert all(p[a] > 0 and p[b] >= 0 and p[c] != 0 for p in pts)
    assert any(p[d] < 0 for p in pts[7:]) and any(p[c] < 0 for p in pts[7:])
    assert any(p[c] < 0 for p in pts[:7]) and any(p[b] == 0 for p in pts[:7])
    # random magnitudes log-uniform in [0.1, 10]
    mags = [abs(float(p[a])) for p in pts[7:]]
    assert 0.1 <= min(mags) < 0.2 and 5 < max(mags) <= 10.0
    # symbols sorted by name, each on its own stride of the nice values: the first point
    first = pts[0]
    # (sorted a, b, c, d = i 0..3; the k-th point takes the nice value (k + 2 i) mod len)
    assert pts[0] == {a: 2, b: sympy.Rational(1, 2), c: -7, d: 0}
    assert pts[1] == {a: 3, b: 5, c: sympy.Rational(-3, 2), d: 1}


def test_an_entry_finite_nowhere_is_not_equal():
    # a model entry that is infinite at every point tried (complex infinity) proves nothing
    a = sympy.Symbol("a", positive=True)
    verdict, _gap, n = checking._sym_verdict(a, sympy.zoo * a, 1e-6, 1e-9)
    assert verdict == "different" and n == 0


# ------------------------------------------------------------------------------------------------
# parsing: arithmetic by hand, and the LIMITS at and past the bound
# ------------------------------------------------------------------------------------------------

S = {"a": sympy.Symbol("a", real=True), "b": sympy.Symbol("b", real=True)}
A_, B_ = S["a"], S["b"]


@pytest.mark.parametrize("text,want", [
    ("a - b - 1", A_ - B_ - 1), ("a / b / 2", A_ / (2 * B_)), ("a*b/4", A_ * B_ / 4),
    ("-a + +b", B_ - A_), ("2^3 - 3**2", -1), ("a^2 * b", A_ ** 2 * B_), ("1 - 2 - 3", -4),
    ("12 / 4 / 3", 1), ("0.25 * 8", 2), ("pi/2", sympy.pi / 2), ("sin(a)^2 + cos(a)^2", 1),
    ("atan2(b, a)", sympy.atan2(B_, A_)), ("abs(-3)", 3), ("0/5", 0),
])
def test_parse_expression_arithmetic(text, want):
    assert sympy.simplify(checking.parse_expression(text, S) - want) == 0


def test_parse_matrix_forms():
    col = checking.parse_matrix("[a, 0, b]", S)
    assert col.shape == (3, 1) and list(col) == [A_, 0, B_]
    m = checking.parse_matrix("[a, b; 1, 2]", S)
    assert m == sympy.Matrix([[A_, B_], [1, 2]])
    assert checking.parse_matrix("[[a, b], [1, -2]]", S) == sympy.Matrix([[A_, B_], [1, -2]])
    assert checking.parse_matrix("a-b", S) == sympy.Matrix([[A_ - B_]])
    for bad, needle in [("[[a, b], [1]]", "rows of different lengths"), ("[[a], 1]", "mixes"),
                        ("[]", "empty matrix"), ("[[], []]", "rows of different lengths"),
                        ("[a, b,]", "trailing comma"), ("a/0", "divides by zero"),
                        ("a/(b-b)", "divides by zero"), ("c", "unknown symbol 'c'"),
                        ("foo(a)", "unknown function 'foo'"), ("sin(a, b)", "wrong number"),
                        ("   ", "is empty"), ("1e999", "not a finite number")]:
        with pytest.raises(ParameterError, match=needle):
            checking.parse_matrix(bad, S, "A")


def test_parse_limits_at_and_past_each_bound():
    L = checking.LIMITS
    assert checking.parse_expression("9" * L["digits"], S) == int("9" * L["digits"])
    with pytest.raises(ParameterError, match="integer literal"):
        checking.parse_expression("9" * (L["digits"] + 1), S)
    assert checking.parse_expression(f"a^{L['exponent']}", S) == A_ ** 64
    assert checking.parse_expression(f"a^-{L['exponent']}", S) == A_ ** -64
    with pytest.raises(ParameterError, match="exponent of magnitude > 64"):
        checking.parse_expression(f"a^{L['exponent'] + 1}", S)
    with pytest.raises(ParameterError, match="exponent of magnitude > 64"):
        checking.parse_expression(f"a^-{L['exponent'] + 1}", S)
    # a number's power: bounded by the float range (log10 |x^e| <= 760 / ln 10 = 330)
    assert checking.parse_expression("10^300", S) == sympy.Integer(10) ** 300
    assert checking.parse_expression("10^-300", S) == sympy.Rational(1, 10 ** 300)
    assert checking.parse_expression("2^1000", S) == sympy.Integer(2) ** 1000
    assert checking.parse_expression("(1/2)^1000", S) == sympy.Rational(1, 2 ** 1000)
    for bad in ("10^331", "10^-331", "0.5^2000", "2^4097", "(-10)^331"):
        with pytest.raises(ParameterError, match="beyond the floating-point|magnitude > 4096"):
            checking.parse_expression(bad, S)
    with pytest.raises(ParameterError, match="not a plain number"):
        checking.parse_expression("a^sqrt(2)", S)
    with pytest.raises(ParameterError, match="large number raised"):
        checking.parse_expression("2000000^a", S)
    assert checking.parse_expression("1000000^a", S) == sympy.Integer(10 ** 6) ** A_
    # depth: 40 nested calls are accepted, 41 refused
    deep = lambda k: "sin(" * k + "a" + ")" * k   # noqa: E731
    checking.parse_expression(deep(L["depth"] - 1), S)
    with pytest.raises(ParameterError, match="nested too deeply"):
        checking.parse_expression(deep(L["depth"] + 1), S)
    # a chain a + a + ... counts as one level and its terms as nodes
    assert checking.parse_expression("+".join(["a"] * 200), S) == 200 * A_
    with pytest.raises(ParameterError, match="too large"):
        checking.parse_expression("+".join(["a"] * 1000), S)
    with pytest.raises(ParameterError, match="too long"):
        checking.parse_expression("a" + " " * L["length"] + "+a", S)
    assert checking.parse_expression("a" + " " * (L["length"] - 10) + "+a", S) == 2 * A_


def test_parse_depth_boundary_exactly():
    # ast depth of sin^k(a): the Call nodes at depths 0..k-1, their Name func and the argument
    # at depth k; accepted while the deepest node is at depth <= 40
    checking.parse_expression("sin(" * 39 + "a" + ")" * 39, S)
    with pytest.raises(ParameterError, match="nested too deeply"):
        checking.parse_expression("sin(" * 41 + "a" + ")" * 41, S)


def test_parse_big_numbers_are_bounded_by_bits():
    # a product of literals beyond ~1e330 is refused before SymPy builds it further
    with pytest.raises(ParameterError, match="beyond the floating-point range"):
        checking.parse_expression("*".join(["1" + "0" * 39] * 9), S)      # 1e351
    v = checking.parse_expression("*".join(["1" + "0" * 39] * 8), S)       # 1e312, 1037 bits
    assert v == sympy.Integer(10) ** 312


# ------------------------------------------------------------------------------------------------
# operating point, subsystems, linearisation of the cross-track model (by hand)
# ------------------------------------------------------------------------------------------------

def test_operating_point_by_name_and_full_vectors():
    m = ship.cross_track()
    x, u = checking.operating_point(m, at={"r": 0.5, "delta": -0.1})
    assert x.tolist() == [0.0, 0.0, 0.5] and u.tolist() == [-0.1]
    x, u = checking.operating_point(m, at={"psi": 2.0}, x0=[1, 1, 1], u0=[3])
    assert x.tolist() == [1.0, 2.0, 1.0] and u.tolist() == [3.0]
    for kw, needle in [({"at": {"U": 1}}, "'U'"), ({"x0": [1, 2]}, "3 entries"),
                       ({"x0": [1, 2, float("nan")]}, "finite"), ({"u0": ["a"]}, "numbers")]:
        with pytest.raises(ParameterError, match=needle):
            checking.operating_point(m, **kw)


def test_select_subsystem_order_and_refusals():
    m = ship.cross_track()
    assert checking.select(m, ["r", "y_e"], []) == [[2, 0], []]
    assert checking.select(m) == [[0, 1, 2], [0]]
    assert checking.subsystem(m, ["r", "psi"], outputs=["psi"]) == (["r", "psi"], ["delta"],
                                                                     ["psi"])
    assert checking.subsystem(m, ["r", "psi"]) == (["r", "psi"], ["delta"], ["r", "psi"])
    for kw, needle in [({"states": ["r", "r"]}, "twice"), ({"inputs": ["rudder"]}, "an input"),
                       ({"states": ["q"]}, "a state"), ({"outputs": ["q"]}, "'q'"),
                       ({"outputs": ["r", "r"]}, "twice")]:
        with pytest.raises(ParameterError, match=needle):
            checking.subsystem(m, **kw)


def test_linearisation_subsystem_by_hand():
    """ẏ_e = U sin ψ, ψ̇ = r, ṙ = (K δ − r)/T at ψ = 0.3: ∂ẏ_e/∂ψ = U cos 0.3."""
    m = ship.cross_track()
    p = {"U": 4.0, "T": 8.0, "K": 0.5}
    lin = checking.linearisation(m, [0, 0.3, 0], [0], p=p, states=["r", "psi", "y_e"],
                                 outputs=["y_e", "r"])
    assert lin["states"] == ["r", "psi", "y_e"] and lin["outputs"] == ["y_e", "r"]
    A = np.array([[-1 / 8, 0, 0], [1, 0, 0], [0, 4 * math.cos(0.3), 0]])
    np.testing.assert_allclose(lin["A"], A, rtol=1e-14, atol=0)
    np.testing.assert_allclose(lin["B"], [[0.5 / 8], [0], [0]], rtol=1e-14, atol=0)
    np.testing.assert_array_equal(lin["C"], [[0, 0, 1], [1, 0, 0]])
    np.testing.assert_array_equal(lin["D"], [[0], [0]])
    assert sorted(np.round(lin["poles"].real, 12)) == [-0.125, 0, 0]
    assert lin["x0"] == {"y_e": 0.0, "psi": 0.3, "r": 0.0} and lin["u0"] == {"delta": 0.0}
    assert lin["params"]["U"] == 4.0 and lin["params"]["T"] == 8.0
    s = checking.linearisation(m, [0, 0, 0], [0], states=["r", "psi", "y_e"], symbolic=True,
                               numeric_params={"K": 0.5, "chi_p": 0.0})
    syms = checking.param_symbols(m)
    Us, Ts = syms["U"], syms["T"]
    assert sympy.simplify(s["A"] - sympy.Matrix([[-1 / Ts, 0, 0], [1, 0, 0], [0, Us, 0]])) == \
        sympy.zeros(3, 3)
    assert sympy.simplify(s["B"] - sympy.Matrix([sympy.Rational(1, 2) / Ts, 0, 0])) == \
        sympy.zeros(3, 1)
    assert s["C"] == sympy.eye(3) and s["D"] == sympy.zeros(3, 1)


def test_check_linearisation_of_a_reordered_subsystem():
    """The symbolic model entry is taken at the subsystem's row and column (states r, psi, y_e:
    A = [[-1/T, 0, 0], [1, 0, 0], [0, U, 0]], B = [K/T, 0, 0], C of outputs y_e: [0, 0, 1])."""
    m = ship.cross_track()
    kw = dict(states=["r", "psi", "y_e"], outputs=["y_e"], symbolic_fixed={"chi_p": 0.0})
    good = {"A": "[[-1/T, 0, 0], [1, 0, 0], [0, U, 0]]", "B": "[K/T, 0, 0]", "C": "[[0, 0, 1]]",
            "D": "[[0]]"}
    c = checking.check_linearisation(m, good, [0, 0, 0], [0], **kw)["check"]
    assert c["equal"] is True and c["verdict"] == "identical" and len(c["entries"]) == 9 + 3 + 3 + 1
    for k, wrong in [("A", "[[-1/T, 0, 0], [1, 0, 0], [U, 0, 0]]"), ("A", "[[0, 0, 0], [1, 0, 0], [0, U, -1/T]]"),
                     ("B", "[0, 0, K/T]"), ("C", "[[1, 0, 0]]"), ("B", "[K*T, 0, 0]")]:
        c = checking.check_linearisation(m, {**good, k: wrong}, [0, 0, 0], [0], **kw)["check"]
        assert c["equal"] is False, (k, wrong)
    # states at the operating point are numbers in the answer: U cos(psi) at psi = 0.5
    c = checking.check_linearisation(m, {"A": "[[0, U*cos(psi), 0], [0, 0, 1], [0, 0, -1/T]]"},
                                     [0, 0.5, 0], [0], symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is True
    c = checking.check_linearisation(m, {"A": "[[0, U*cos(0.5), 0], [0, 0, 1], [0, 0, -1/T]]"},
                                     [0, 0.5, 0], [0], symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is True
    c = checking.check_linearisation(m, {"A": "[[0, U*cos(0.4), 0], [0, 0, 1], [0, 0, -1/T]]"},
                                     [0, 0.5, 0], [0], symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is False
    # symbolic_fixed holds chi_p at a number unless p gives another: U cos(psi - chi_p)
    c = checking.check_linearisation(m, {"A": "[[0, U*cos(0.5 - 0.2), 0], [0, 0, 1], [0, 0, -1/T]]"},
                                     [0, 0.5, 0], [0], p={"chi_p": 0.2},
                                     symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is True
    c = checking.check_linearisation(m, {"A": "[[0, U*cos(0.5), 0], [0, 0, 1], [0, 0, -1/T]]"},
                                     [0, 0.5, 0], [0], p={"chi_p": 0.2},
                                     symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is False
    # a parameter given a number is a number on both sides: -1/T with T = 4 is -0.25
    c = checking.check_linearisation(m, {"A": "[[0, U, 0], [0, 0, 1], [0, 0, -0.25]]"},
                                     [0, 0, 0], [0], p={"T": 4.0, "chi_p": 0.0})["check"]
    assert c["equal"] is True
    c = checking.check_linearisation(m, {"A": "[[0, U, 0], [0, 0, 1], [0, 0, -0.25]]"},
                                     [0, 0, 0], [0], p={"T": 5.0, "chi_p": 0.0})["check"]
    assert c["equal"] is False
    # the numeric tolerance is passed on
    c = checking.check_linearisation(m, {"A": "[[0, U, 0], [0, 0, 1], [0, 0, -0.2501]]"},
                                     [0, 0, 0], [0], p={"T": 4.0, "chi_p": 0.0}, rtol=1e-3)["check"]
    assert c["equal"] is True and c["rtol"] == 1e-3
    c = checking.check_linearisation(m, {"A": "[[0, U, 0], [0, 0, 1], [0, 0, -0.2501]]"},
                                     [0, 0, 0], [0], p={"T": 4.0, "chi_p": 0.0}, atol=2e-4, rtol=0)["check"]
    assert c["equal"] is True and c["atol"] == 2e-4


def test_parse_given_refusals_and_shapes():
    m = ship.cross_track()
    with pytest.raises(ParameterError, match="'E'"):
        checking.parse_given(m, {"E": "[1]"})
    with pytest.raises(ParameterError, match="at least one"):
        checking.parse_given(m, {})
    with pytest.raises(ParameterError, match=r"must be 3x1"):
        checking.parse_given(m, {"B": "[[1, 2]]"})
    # a column for a one-row matrix is transposed (c = [1, 0, 0] for C of one output)
    g = checking.parse_given(m, {"C": "[1, 0, 0]"}, outputs=["y_e"])
    assert g["C"].shape == (1, 3)
    G = checking.fit_shape("C", sympy.Matrix([1, 2]), (1, 2), ["y"], ["a", "b"])
    assert G == sympy.Matrix([[1, 2]])
    with pytest.raises(ParameterError, match="must be 2x1"):
        checking.fit_shape("B", sympy.Matrix([[1, 2]]), (2, 1), ["a", "b"], ["u"])


def test_linearisation_refuses_a_point_where_the_model_is_not_finite():
    from gnc_sym.model import Model
    import casadi as ca

    m = Model("inv")
    xs = m.state("x")
    m.input("u")
    m.set_dynamics(x=ca.sqrt(xs))
    with pytest.raises(ParameterError, match=r"no finite linearisation there: A\[x, x\]"):
        checking.linearisation(m, [0.0], [0.0])
    lin = checking.linearisation(m, [4.0], [0.0])
    assert lin["A"][0, 0] == 0.25 and lin["B"][0, 0] == 0.0   # d sqrt(x)/dx = 1/(2 sqrt 4)


def test_param_symbols_carry_the_domains():
    m = ship.cross_track()
    s = checking.param_symbols(m)
    assert s["U"].is_positive and s["T"].is_positive is not None
    assert s["psi"].is_real and s["psi"].is_positive is None
    assert s["chi_p"].is_real and s["chi_p"].is_positive is None


def test_symbolic_linearisation_rows_of_a_reordered_subsystem_with_outputs():
    """The symbolic A, B take the chosen states' rows and C, D the output rows: states
    (psi, y_e), outputs (r) of the cross-track model (no declared outputs: y = x)."""
    m = ship.cross_track()
    s = checking.linearisation(m, [0, 0, 0], [0], states=["psi", "y_e"], outputs=["r"],
                               symbolic=True, numeric_params={"chi_p": 0.0})
    U_ = checking.param_symbols(m)["U"]
    assert s["A"] == sympy.Matrix([[0, 0], [U_, 0]])          # psi_dot = r; y_e_dot = U psi
    assert s["B"] == sympy.zeros(2, 1)
    assert s["C"] == sympy.zeros(1, 2) and s["D"] == sympy.zeros(1, 1)   # r is not chosen
    s = checking.linearisation(m, [0, 0, 0], [0], states=["r", "y_e"], outputs=["y_e"],
                               symbolic=True, numeric_params={"chi_p": 0.0, "K": 0.5,
                                                              "T": 2.0})
    assert s["A"] == sympy.Matrix([[-sympy.Rational(1, 2), 0], [0, 0]])
    assert s["B"] == sympy.Matrix([sympy.Rational(1, 4), 0])
    assert s["C"] == sympy.Matrix([[0, 1]]) and s["D"] == sympy.zeros(1, 1)


def test_a_numbers_power_bound_is_4096_whatever_the_magnitude():
    assert checking.parse_expression("1^4096", S) == 1
    assert checking.parse_expression("(-1)^-4096", S) == 1
    for bad in ("1^4097", "1^-4097"):
        with pytest.raises(ParameterError, match="exponent of magnitude > 4096"):
            checking.parse_expression(bad, S)


def test_node_count_bound_exactly():
    # a chain of n names has 4 n - 2 nodes (Name, Load, BinOp, Add); a unary minus adds 2:
    # -a + a + ... (500 names) is exactly 2000 nodes, one more name is 2004
    assert checking.parse_expression("-a+" + "+".join(["a"] * 499), S) == 498 * A_
    with pytest.raises(ParameterError, match="too large"):
        checking.parse_expression("-a+" + "+".join(["a"] * 500), S)


def test_fit_shape_refuses_a_larger_matrix():
    m = ship.cross_track()
    with pytest.raises(ParameterError, match=r"'B'.*must be 3x1.*4x1"):
        checking.parse_given(m, {"B": "[0, 0, K/T, 0]"})
    with pytest.raises(ParameterError, match=r"'A'.*must be 3x3.*3x4"):
        checking.parse_given(m, {"A": "[[0, U, 0, 0], [0, 0, 1, 0], [0, 0, -1/T, 0]]"})


def test_the_first_points_tried_are_the_simple_values_of_each_domain():
    """The counterexample a student sees is the first simple point where the two differ:
    2, 3, 1/2, 5, 7, 3/2, 11 for a positive parameter; 2, 3, 1/2, 5, 0, 7 when it may be zero;
    2, -3, 1/2, 5, -7, -3/2 when nonzero; 1, -2, 1/2, 3, -3/2, 5, 0 for a real one (the tables
    of the counterexample search, docs/reliability.md)."""
    h = sympy.Rational(1, 2)
    want = {"positive": [2, 3, h, 5, 7, 3 * h, 11], "nonnegative": [2, 3, h, 5, 0, 7],
            "nonzero": [2, -3, h, 5, -7, -3 * h], "real": [1, -2, h, 3, -3 * h, 5, 0]}
    for dom, vals in want.items():
        sym = sympy.Symbol("q", **{"nonzero": {"nonzero": True, "real": True}}.get(
            dom, {dom: True}))
        got = [p[sym] for p in checking._points([sym], n_random=0)]
        assert got == [vals[k % len(vals)] for k in range(7)], dom
    # so the counterexample of U against U + (U - 2)(U - 3) (a positive U) is U = 1/2:
    # given 1/2 + (-3/2)(-5/2) = 17/4
    res, _e = _sym(U + (U - 2) * (U - 3), U)
    assert res["counterexample"]["point"] == {"U": 0.5}
    assert res["counterexample"]["entries"][0]["given"] == 4.25


def test_an_entry_defined_at_one_point_only_is_not_shown_equal():
    """U psi / (|sign psi| - 1) divides by zero wherever psi != 0, and is 0 = U psi at psi = 0:
    one point where both are finite against 26 where only the model is (7 simple points and 20
    random ones) shows nothing; it was called within_tolerance from that single point (a wrong
    hand-worked entry or exam answer passed). A removable singularity at one simple point
    (|sign(psi - 1)| / sign(psi - 1)^2 is 1 but at psi = 1) still compares at the 26 others."""
    psi = sympy.Symbol("psi", real=True)
    undefined = U * psi / (sympy.Abs(sympy.sign(psi)) - 1)
    for g, m in ((undefined, U * psi), (U * psi, undefined)):
        verdict, _gap, n = checking._sym_verdict(g, m, 1e-6, 1e-9)
        assert (verdict, n) == ("different", 1)
    res, e = _sym(undefined, U * psi)
    assert e["equal"] is False and res["equal"] is False and e["verdict"] == "different"
    hole = U * psi * sympy.Abs(sympy.sign(psi - 1)) / sympy.sign(psi - 1) ** 2
    verdict, _gap, n = checking._sym_verdict(hole, U * psi, 1e-6, 1e-9)
    assert (verdict, n) == ("within_tolerance", 26)
    # and through the check of a hand-worked matrix: the cross-track A[y_e, psi] entry
    m = ship.cross_track()
    bad = "[[0, U*psi/(abs(sign(psi)) - 1) + U, 0], [0, 0, 1], [0, 0, -1/T]]"
    c = checking.check_linearisation(m, {"A": bad}, [0, 0, 0], [0],
                                     symbolic_fixed={"chi_p": 0.0})["check"]
    # psi is the operating point's 0 here: the entry is the number U + 0, equal
    assert c["equal"] is True


def test_a_point_where_the_two_agree_to_rounding_is_no_counterexample():
    """U (1 - 2e-9) + (U - 2)^2 against U: at U = 2 (the first simple point) they agree within
    the check's tolerance, |a - b| = 4e-9 <= atol + rtol |b| = 1e-9 + 2e-6, so U = 2 is no
    counterexample; the point shown is U = 3, where the given entry is 3 (1 - 2e-9) + 1 and the
    model's 3."""
    g = U * (1 - sympy.Rational(2, 10 ** 9)) + (U - 2) ** 2
    res, e = _sym(g, U)
    assert e["equal"] is False and e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce["point"] == {"U": 3.0}
    assert ce["entries"][0]["given"] == pytest.approx(4.0 - 6e-9, rel=1e-15)
    assert ce["entries"][0]["model"] == 3.0


def test_no_entry_equal_gives_a_largest_gap_of_zero():
    """max_rel_gap is the largest gap of the entries that are equal: none here, so 0."""
    res, e = _num(sympy.Integer(3), 1.0, 1e-6, 1e-9)
    assert e["equal"] is False and e["max_rel_gap"] == 2.0     # |3 - 1| / 1
    assert res["max_rel_gap"] == 0.0
    res = checking.compare({"A": sympy.Matrix([[3, 5]])}, None, {"A": np.array([[1.0, 1.0]])})
    assert res["equal"] is False and res["max_rel_gap"] == 0.0


def test_a_wrong_constant_is_shown_at_the_first_simple_point():
    """5 U against 5 U + 1 differs by 1 everywhere: the counterexample is the first simple
    point of a positive U, U = 2 (given 10, model 11)."""
    res, e = _sym(5 * U, 5 * U + 1)
    assert e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce["point"] == {"U": 2.0}
    assert [(c["given"], c["model"]) for c in ce["entries"]] == [(10.0, 11.0)]


def test_a_nonnegative_parameter_is_a_nonnegative_symbol():
    """ẋ = −c x with c >= 0: a hand-worked A = −|c| is the model's −c (|c| = c for c >= 0),
    identical by SymPy; −c² is not (c = 2, the first simple point: −4 against −2)."""
    from gnc_sym.model import Model

    m = Model("decay")
    xs = m.state("x")
    c = m.param("c", 0.5, domain="nonnegative")
    m.set_dynamics(x=-c * xs)
    syms = checking.param_symbols(m)
    assert syms["c"].is_nonnegative is True and syms["x"].is_real is True
    res = checking.check_linearisation(m, {"A": "[[-abs(c)]]"}, [0.0], [])["check"]
    assert res["equal"] is True and res["verdict"] == "identical"
    res = checking.check_linearisation(m, {"A": "[[-c^2]]"}, [0.0], [])["check"]
    assert res["equal"] is False and res["counterexample"]["point"] == {"c": 2.0}
    assert res["counterexample"]["entries"][0]["given"] == -4.0


def test_a_built_number_of_exactly_1100_bits_is_kept_and_one_bit_more_is_refused():
    """2^1099 has 1100 bits, the largest a number built while parsing may have (its numerator
    or its denominator); 2^1100 has 1101 and is refused, by name. Each factor 2^300 is within
    the float range on its own."""
    assert checking.parse_expression("2^300*2^300*2^300*2^199", {}) == sympy.Integer(2) ** 1099
    assert checking.parse_expression("1/(2^300*2^300*2^300*2^199)", {}) == \
        sympy.Rational(1, 2 ** 1099)
    for text in ("2^300*2^300*2^300*2^200", "1/(2^300*2^300*2^300*2^200)"):
        with pytest.raises(ParameterError, match="'n': has a number beyond the floating-point"):
            checking.parse_expression(text, {}, "n")


def test_a_refusal_names_the_entry_of_a_matrix_and_nothing_for_one_expression():
    with pytest.raises(ParameterError) as err:
        checking.parse_matrix("[[1, foo], [2, 3]]", {}, "A")
    assert str(err.value).startswith("parameter 'A': entry (0, 1): unknown symbol 'foo'")
    with pytest.raises(ParameterError) as err:
        checking.parse_expression("foo", {}, "e")
    assert str(err.value).startswith("parameter 'e': unknown symbol 'foo'")


def test_a_float_number_raised_to_a_power_is_bounded_by_its_logarithm():
    """A symbol bound to a float (9.81): g^300 is 10^297.5 (300 ln 9.81 = 685 < 760), kept;
    g^400 would be 10^396.7 (400 ln 9.81 = 913 > 760), refused before it is computed."""
    syms = {"g": sympy.Float(9.81)}
    v = checking.parse_expression("g^300", syms)
    assert math.log10(float(v)) == pytest.approx(300 * math.log10(9.81), rel=1e-12)
    with pytest.raises(ParameterError, match="has a power beyond the floating-point range"):
        checking.parse_expression("g^400", syms, "e")
    with pytest.raises(ParameterError, match="has a power beyond the floating-point range"):
        checking.parse_expression("g^(-400)", syms, "e")


def test_matlab_rows_only_without_inner_brackets():
    """[a, b; c, d] is MATLAB's rows; a ';' inside nested brackets is a syntax error, named as
    such (not rewritten into rows of lists)."""
    assert checking.parse_matrix("[1, 2; 3, 4]", {}, "A") == sympy.Matrix([[1, 2], [3, 4]])
    with pytest.raises(ParameterError, match=r"'A': cannot be parsed \(invalid syntax\)"):
        checking.parse_matrix("[[1; 2]]", {}, "A")


def test_a_counterexample_value_is_real_when_its_imaginary_part_is_rounding():
    """|im| <= 1e-12 (1 + |re|) is rounding: 1e-13 j is 0.0, 2 + 1e-12 j is 2.0; 1e-11 j is
    kept as the pair [0, 1e-11]."""
    assert checking._jsonable_number(1e-13j) == 0.0
    assert checking._jsonable_number(2 + 1e-12j) == 2.0
    assert checking._jsonable_number(1e-11j) == [0.0, 1e-11]


def test_entries_of_up_to_60_operations_are_simplified():
    """x (y_0 + 1) − x y_0 + y_1 + … + y_k: SymPy simplifies it (to x + y_1 + …) when it has
    at most 60 operations (counted by sympy.count_ops) and leaves a larger entry as it is."""
    import casadi as ca
    from gnc_sym.symbolic import to_sympy

    X = ca.SX.sym("x")
    syms = {"x": sympy.Symbol("x", real=True)}
    seen = {}
    for k in range(2, 80):
        ys = [ca.SX.sym(f"y{i}") for i in range(k)]
        for i in range(k):
            syms[f"y{i}"] = sympy.Symbol(f"y{i}", real=True)
        e = X * (ys[0] + 1) - X * ys[0] + sum(ys[2:], ys[1])
        n = sympy.count_ops(to_sympy(e, symbols=syms, rational=True))
        if n in (60, 61):
            seen[n] = sympy.count_ops(checking._to_sym(e, syms, True))
        if n > 61:
            break
    assert seen[61] == 61          # left as it is
    assert seen[60] < 60           # simplified: x (y_0 + 1) - x y_0 is x


def test_the_counterexample_search_tries_the_simple_points_then_200_random_ones():
    """7 simple values of a positive parameter, then 200 random points of its domain."""
    pts = list(checking._points([U]))
    assert len(pts) == 7 + 200
    assert [p[U] for p in pts[:3]] == [2, 3, sympy.Rational(1, 2)]
    assert all(0.1 <= float(p[U]) <= 10.0 for p in pts[7:])


def test_the_counterexample_uses_the_callers_tolerance_not_a_fixed_one():
    """U (1 + 1e-10) against U with rtol = 1e-12, atol = 0: the verdict is "different"
    (1e-10 U > 1e-12 U at every point), and the first simple point U = 2 shows it: 2 + 2e-10
    against 2. A fixed 1e-9 (1 + |a| + |b|) = 5e-9 would call them equal there and at every
    simple point, and show no counterexample at all."""
    g = U * (1 + sympy.Rational(1, 10 ** 10))
    res, e = _sym(g, U, rtol=1e-12, atol=0.0)
    assert e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce is not None and ce["point"] == {"U": 2.0}
    assert ce["entries"][0]["given"] == pytest.approx(2.0 + 2e-10, rel=1e-15, abs=0)
    # with the defaults (rtol 1e-6) the same entry is equal: no counterexample is looked for
    res, e = _sym(g, U)
    assert e["verdict"] == "within_tolerance" and res["counterexample"] is None


# ------------------------------------------------------------------------------------------------
# round 3 (issue 24): the lines and branches the selection did not run, and boundaries tried on
# one side only (found with --cov-branch over the session's selection, before the seed-8 sample)
# ------------------------------------------------------------------------------------------------

def test_a_vector_of_too_many_entries_is_refused_as_one_of_too_few():
    """x0 of 4 entries for 3 states is refused as 2 entries is; the message names the count
    wanted and the state names, and the count given."""
    m = ship.cross_track()
    for x0, got in (([1, 2], "2 entries"), ([1, 2, 3, 4], "4 entries")):
        with pytest.raises(ParameterError) as err:
            checking.operating_point(m, x0=x0)
        assert str(err.value) == (f"parameter 'x0': must have 3 entries (y_e, psi, r) "
                                  f"(got '{got}')")
    with pytest.raises(ParameterError, match=r"'u0': must have 1 entries \(delta\)"):
        checking.operating_point(m, u0=[0.0, 1.0])
    with pytest.raises(ParameterError, match="'x0': must have 3 entries"):
        checking.linearisation(m, [0, 0, 0, 0], [0])


def test_an_unknown_name_at_the_operating_point_lists_the_states_and_inputs():
    from gnc_sym.model import Model

    m = ship.cross_track()
    with pytest.raises(ParameterError) as err:
        checking.operating_point(m, at={"q": 1.0})
    assert str(err.value) == ("parameter 'q': is not a state or input of model "
                              "'ship_cross_track' (states: y_e, psi, r; inputs: delta)")
    n = Model("drift")
    n.state("x")
    n.set_dynamics(x=ca.DM(1.0))
    with pytest.raises(ParameterError, match=r"\(states: x; inputs: none\)$"):
        checking.operating_point(n, at={"u": 1.0})
    xn, un = checking.operating_point(n, at={"x": 2.5})
    assert xn.tolist() == [2.5] and un.tolist() == []
    with pytest.raises(ParameterError, match="'inputs': names a variable twice"):
        checking.select(m, inputs=["delta", "delta"])
    with pytest.raises(ParameterError, match=r"'inputs': 'x' is not an input of model 'drift' "
                                             r"\(known: none\)"):
        checking.select(n, inputs=["x"])


def _with_outputs():
    """x1' = x2, x2' = -a sin x1 + b u; y1 = x1 + 2 x2, y2 = x2 u."""
    from gnc_sym.model import Model

    m = Model("two")
    x1, x2 = m.state("x1"), m.state("x2")
    u = m.input("u")
    a, b = m.param("a", 3.0, domain="positive"), m.param("b", 0.5)
    m.set_dynamics(x1=x2, x2=-a * ca.sin(x1) + b * u)
    m.output("y1", x1 + 2 * x2)
    m.output("y2", x2 * u)
    return m


def test_a_model_with_declared_outputs_linearised_by_hand():
    """At x = (1, 3), u = 2, a = 3, b = 1/2: A = [[0, 1], [-3 cos 1, 0]], B = [0, 1/2],
    C = [[1, 2], [0, u]] = [[1, 2], [0, 2]], D = [0, x2] = [0, 3]; outputs=["y2"] keeps the
    second rows, ["y2", "y1"] swaps them."""
    m = _with_outputs()
    lin = checking.linearisation(m, [1.0, 3.0], [2.0])
    np.testing.assert_allclose(lin["A"], [[0, 1], [-3 * math.cos(1.0), 0]], rtol=1e-15, atol=0)
    np.testing.assert_array_equal(lin["B"], [[0], [0.5]])
    np.testing.assert_array_equal(lin["C"], [[1, 2], [0, 2]])
    np.testing.assert_array_equal(lin["D"], [[0], [3]])
    assert lin["outputs"] == ["y1", "y2"]
    lin = checking.linearisation(m, [1.0, 3.0], [2.0], outputs=["y2", "y1"], states=["x2"])
    np.testing.assert_array_equal(lin["C"], [[2], [2]])       # dy2/dx2 = u, dy1/dx2 = 2
    np.testing.assert_array_equal(lin["D"], [[3], [0]])
    assert checking.subsystem(m) == (["x1", "x2"], ["u"], ["y1", "y2"])
    assert checking.subsystem(m, outputs=["y2"]) == (["x1", "x2"], ["u"], ["y2"])
    with pytest.raises(ParameterError) as err:
        checking.subsystem(m, outputs=["x1"])
    assert str(err.value) == ("parameter 'outputs': 'x1' is not an output of model 'two' "
                              "(known: y1, y2)")
    with pytest.raises(ParameterError, match=r"is not an output \(a state: the model declares "
                                             r"none\) of model 'ship_cross_track'"):
        checking.subsystem(ship.cross_track(), outputs=["y1"])
    # a symbolic C, D of the declared outputs: y2 = x2 u is u = 2 and x2 = 3 there
    s = checking.linearisation(m, [1.0, 3.0], [2.0], symbolic=True, outputs=["y2"])
    assert s["C"] == sympy.Matrix([[0, 2]]) and s["D"] == sympy.Matrix([[3]])
    a = checking.param_symbols(m)["a"]
    assert float(s["A"][1, 0] / a) == pytest.approx(-math.cos(1.0), rel=1e-14)
    # and a check of hand-worked C, D against them
    c = checking.check_linearisation(m, {"C": "[[1, 2], [0, u]]", "D": "[0, x2]"},
                                     [1.0, 3.0], [2.0])["check"]
    assert c["equal"] is True and c["verdict"] == "identical"
    c = checking.check_linearisation(m, {"D": "[x2, 0]"}, [1.0, 3.0], [2.0])["check"]
    assert c["equal"] is False


def test_the_linearisation_is_recorded_whole_with_outputs_and_without():
    """record= writes every non-zero Jacobian entry of the whole model (not the subsystem's),
    its value at the operating point, and the matrices C, D only for declared outputs."""
    from gnc_sym.derivation import Derivation

    m = _with_outputs()
    d = Derivation("lin")
    lin = checking.linearisation(m, [1.0, 3.0], [2.0], states=["x2"], outputs=["y2"], record=d)
    vals = {st.statement: st.value for st in d.steps if st.statement.endswith("operating point")}
    assert vals["A[x2, x1] at the operating point"] == pytest.approx(-3 * math.cos(1.0),
                                                                     rel=1e-15)
    assert vals["A[x1, x2] at the operating point"] == 1.0
    assert vals["B[x2, u] at the operating point"] == 0.5
    assert vals["C[y1, x2] at the operating point"] == 2.0
    assert vals["C[y2, x2] at the operating point"] == 2.0
    assert vals["D[y2, u] at the operating point"] == 3.0
    assert lin["A"].shape == (1, 1)                  # the subsystem, while the record is whole
    d = Derivation("lin")
    checking.linearisation(ship.cross_track(), [0, 0, 0], [0], record=d)
    statements = [st.statement for st in d.steps]
    assert "The matrix A" in statements and "The matrix B" in statements
    assert not any(s.startswith(("C[", "D[", "The matrix C", "The matrix D")) for s in statements)


def test_symbolic_entries_are_simplified_unless_asked_not_to():
    """x' = x (a + a b) / (1 + b): A = (a + a b)/(1 + b), which SymPy simplifies to a; with
    simplify=False the entry is left as CasADi wrote it (the same value)."""
    from gnc_sym.model import Model

    m = Model("ratio")
    xs = m.state("x")
    a, b = m.param("a", 2.0, domain="positive"), m.param("b", 1.0, domain="positive")
    m.set_dynamics(x=xs * (a + a * b) / (1 + b))
    sa = checking.param_symbols(m)["a"]
    s = checking.linearisation(m, [0.0], [], symbolic=True)
    assert s["A"][0, 0] == sa
    s = checking.linearisation(m, [0.0], [], symbolic=True, simplify=False)
    assert s["A"][0, 0] != sa and sympy.simplify(s["A"][0, 0] - sa) == 0


def test_a_number_that_is_not_finite_is_refused_where_it_is_built():
    """0^-1 is complex infinity (not a SymPy Number), atan2(0, 0) is nan (a Number): each is
    refused by name, with its own rule."""
    for text in ("0^-1", "log(0)", "tan(pi/2)", "(a - a)^-2"):
        with pytest.raises(ParameterError, match=r"'e': is not finite \(a division by zero"):
            checking.parse_expression(text, S, "e")
    for text in ("atan2(0, 0)", "atan2(a - a, 0)"):
        with pytest.raises(ParameterError, match=r"'e': is not a finite number$"):
            checking.parse_expression(text, S, "e")


def test_a_rational_power_is_bounded_by_the_logarithm_of_its_value_on_both_sides():
    """|p/q|^e is within the float range when |e (ln p − ln q)| <= 760: (3/2)^600 is
    600 ln 1.5 = 243 (kept; 3^600 has 951 bits), its inverse too; 10^330 is 759.85 (kept),
    2^1096 is 759.69 (kept) and 2^1097 is 760.38 (refused, although it has only 1098 bits)."""
    assert checking.parse_expression("(3/2)^600", S) == sympy.Rational(3, 2) ** 600
    assert checking.parse_expression("(2/3)^600", S) == sympy.Rational(2, 3) ** 600
    assert checking.parse_expression("(3/2)^-600", S) == sympy.Rational(2, 3) ** 600
    assert checking.parse_expression("10^330", S) == sympy.Integer(10) ** 330
    assert checking.parse_expression("2^1096", S) == sympy.Integer(2) ** 1096
    for text in ("2^1097", "2^-1097", "(-2)^1097", "(1/2)^1097"):
        with pytest.raises(ParameterError, match="'e': has a power beyond the floating-point"):
            checking.parse_expression(text, S, "e")


def test_alternating_sums_and_products_count_one_level_each():
    """((a + 1) * 2 + 1) * 2 ...: a sum inside a product (and a product inside a sum) is a new
    level, unlike a chain of one kind: 40 alternations are accepted, 41 refused."""
    def alt(k):
        s = "a"
        for i in range(k):
            s = f"({s})*2" if i % 2 else f"({s})+1"
        return s

    assert checking.parse_expression(alt(40), S) == 2 ** 20 * A_ + 2 ** 21 - 2
    with pytest.raises(ParameterError, match="nested too deeply"):
        checking.parse_expression(alt(41), S)
    # 41 levels of one kind are a single chain: accepted
    assert checking.parse_expression("(" * 41 + "a" + "+1)" * 41, S) == A_ + 41


def test_the_length_bound_exactly():
    """20000 characters (after stripping) are accepted, 20001 refused."""
    L = checking.LIMITS["length"]
    text = "a" + " " * (L - 3) + "+a"
    assert len(text) == L and checking.parse_expression(text, S) == 2 * A_
    with pytest.raises(ParameterError, match="too long"):
        checking.parse_expression("a" + " " * (L - 2) + "+a", S)


def _random_points(names_domains, n, seed):
    """The random points re-implemented: names sorted, each value exp(U(ln 0.1, ln 10)) drawn by
    random.Random(seed), then a fair coin (negative when >= 1/2) for a real or nonzero one."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        pt = {}
        for name, dom in sorted(names_domains.items()):
            mag = math.exp(rng.uniform(math.log(0.1), math.log(10.0)))
            if dom in ("real", "nonzero"):
                mag = mag if rng.random() < 0.5 else -mag
            pt[name] = mag
        out.append(pt)
    return out


def test_the_random_points_are_log_uniform_in_each_domain_from_the_seed():
    a = sympy.Symbol("a", positive=True)
    b = sympy.Symbol("b", nonnegative=True)
    c = sympy.Symbol("c", nonzero=True, real=True)
    d = sympy.Symbol("d", real=True)
    for seed in (0, 1, 5):
        got = [{s.name: float(v) for s, v in p.items()}
               for p in list(checking._points([d, c, b, a], n_random=30, seed=seed))[7:]]
        want = _random_points({"a": "positive", "b": "nonnegative", "c": "nonzero",
                               "d": "real"}, 30, seed)
        assert got == want


def test_the_counterexample_search_draws_its_random_points_from_seed_0():
    """U + P(U), P = (U − 2)(U − 3)(2U − 1)(U − 5)(U − 7)(2U − 3)(U − 11), equals U at the
    seven simple points of a positive U and nowhere else: the counterexample is the first
    random point of the search (seed 0), the verdict's first random point (seed 1) shows it."""
    P = (U - 2) * (U - 3) * (2 * U - 1) * (U - 5) * (U - 7) * (2 * U - 3) * (U - 11)
    res, e = _sym(U + P, U)
    assert e["verdict"] == "different" and e["points"] == 8     # 7 simple points, 1 random
    u0 = _random_points({"U": "positive"}, 1, 0)[0]["U"]
    ce = res["counterexample"]
    assert ce["point"] == {"U": pytest.approx(u0, rel=1e-15)}
    p0 = (u0 - 2) * (u0 - 3) * (2 * u0 - 1) * (u0 - 5) * (u0 - 7) * (2 * u0 - 3) * (u0 - 11)
    assert ce["entries"][0]["given"] == pytest.approx(u0 + p0, rel=1e-12)
    assert ce["entries"][0]["model"] == pytest.approx(u0, rel=1e-15)


def test_the_verdicts_points_are_the_simple_ones_and_20_random_from_seed_1():
    """U + 1e-9 against U is within tolerance everywhere (1e-9 <= atol + rtol U); its relative
    gap 1e-9 / U is largest at the smallest U tried: of the simple points 1/2, of the 20 random
    points of seed 1 their minimum (0.101); 27 points in all."""
    res, e = _sym(U + sympy.Rational(1, 10 ** 9), U)
    assert e["verdict"] == "within_tolerance" and e["points"] == 27
    umin = min(min(p["U"] for p in _random_points({"U": "positive"}, 20, 1)), 0.5)
    assert umin < 0.5
    assert e["max_rel_gap"] == pytest.approx(1e-9 / umin, rel=1e-9)
    assert res["max_rel_gap"] == e["max_rel_gap"]


def test_a_point_where_only_one_side_is_defined_is_skipped_by_the_counterexample_search():
    """U + 1/(U − 2) against U: undefined at U = 2 (the first simple point), so the
    counterexample is U = 3 (given 4, model 3)."""
    res, e = _sym(U + 1 / (U - 2), U)
    assert e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce["point"] == {"U": 3.0}
    assert [(c["given"], c["model"]) for c in ce["entries"]] == [(4.0, 3.0)]


def test_as_many_one_sided_points_as_compared_ones_is_not_equal():
    """psi / (|sign psi| + |sign(psi − 1)| − 2) is defined at psi = 0 and 1 only (0 and −1),
    −psi / (|sign psi| − 1) at psi = 0 only (0): one point compared, one where only one side is
    defined, the rest undefined on both sides; one is not more than one: different."""
    psi = sympy.Symbol("psi", real=True)
    g = -psi / (sympy.Abs(sympy.sign(psi)) - 1)
    m = psi / (sympy.Abs(sympy.sign(psi)) + sympy.Abs(sympy.sign(psi - 1)) - 2)
    verdict, _gap, n = checking._sym_verdict(g, m, 1e-6, 1e-9)
    assert (verdict, n) == ("different", 1)


def test_an_entry_defined_at_one_point_has_no_counterexample():
    """U psi / (|sign psi| − 1) against U psi: they agree at psi = 0, the only point where both
    are defined, so no point shows them different."""
    psi = sympy.Symbol("psi", real=True)
    res, e = _sym(U * psi / (sympy.Abs(sympy.sign(psi)) - 1), U * psi)
    assert e["verdict"] == "different" and res["counterexample"] is None


def test_the_fallback_point_is_the_first_where_the_first_differing_entry_differs():
    """x − |x| differs from 0 only for x < 0, x + |x| only for x > 0: never both. The first
    simple real point x = 1 shows only the second, so the point shown is x = −2, the first where
    the first entry differs (given −4 and 0)."""
    G = sympy.Matrix([[x - sympy.Abs(x), x + sympy.Abs(x)]])
    res = checking.compare({"A": G}, lambda *_: sympy.Integer(0), {"A": np.zeros((1, 2))})
    ce = res["counterexample"]
    assert ce["point"] == {"x": -2.0}
    assert [(e["given"], e["model"]) for e in ce["entries"]] == [(-4.0, 0.0), (0.0, 0.0)]


def test_a_gap_from_zero_with_no_absolute_tolerance_is_relative_to_1e300():
    """m = 0, g = 3, atol = 0: the gap |g − m| / max(|m|, atol) would divide by zero; it is
    3 / 1e-300 = 3e300."""
    _res, e = _num(sympy.Integer(3), 0.0, 1e-6, 0.0)
    assert e["equal"] is False and e["max_rel_gap"] == pytest.approx(3e300, rel=1e-12)
    _res, e = _num(sympy.Integer(0), 0.0, 1e-6, 0.0)
    assert e["verdict"] == "identical" and e["max_rel_gap"] == 0.0


def test_an_infinite_or_undefined_numeric_entry_is_refused():
    for g in (sympy.oo, -sympy.oo, sympy.zoo, sympy.nan):
        with pytest.raises(ParameterError) as err:
            _num(g, 0.0, 1e-6, 1e-9)
        assert str(err.value).startswith("parameter 'A': entry (0, 0) is not a finite real number")


def test_a_matrix_with_no_entries_is_equal_with_no_points():
    """B of a subsystem without inputs is 3x0: nothing to compare, equal and identical, no
    points, gap 0, no counterexample."""
    res = checking.compare({"B": sympy.zeros(3, 0)}, None, {"B": np.zeros((3, 0))})
    assert res == {"equal": True, "entries": [], "counterexample": None, "verdict": "identical",
                   "max_rel_gap": 0.0, "points": 0, "rtol": 1e-6, "atol": 1e-9}


def test_matrices_given_as_sympy_are_checked_as_text_is():
    """parse_given takes a sympy.Matrix as it is (no parsing), shape-checked the same way."""
    m = ship.cross_track()
    syms = checking.param_symbols(m)
    A = sympy.Matrix([[0, syms["U"], 0], [0, 0, 1], [0, 0, -1 / syms["T"]]])
    g = checking.parse_given(m, {"A": A, "B": "[0, 0, K/T]"})
    assert g["A"] is A
    c = checking.check_linearisation(m, {"A": A}, [0, 0, 0], [0],
                                     symbolic_fixed={"chi_p": 0.0})["check"]
    assert c["equal"] is True and c["verdict"] == "identical"
    with pytest.raises(ParameterError, match=r"'B': must be 3x1"):
        checking.parse_given(m, {"B": sympy.Matrix([[0, 0, 1]])})


def test_text_too_deep_for_the_parser_is_refused_by_name():
    """Python's parser gives up on 6000 chained subscripts (RecursionError) and 19000 unary
    minus signs (MemoryError), both within the length bound: each is refused as nested too
    deeply, not raised as the parser's error."""
    for text in ("a" + "[0]" * 6000, "-" * 19000 + "a"):
        assert len(text) <= checking.LIMITS["length"]
        with pytest.raises(ParameterError, match=r"'A': cannot be parsed \(nested too deeply\)"):
            checking.parse_matrix(text, S, "A")


def test_a_vector_that_is_not_a_list_of_numbers_is_refused():
    """A dict (TypeError in numpy) and ragged rows (ValueError) are refused alike."""
    m = ship.cross_track()
    for x0 in ({"y_e": 1.0}, [[1.0], [2.0, 3.0]], "abc"):
        with pytest.raises(ParameterError, match="'x0': must be a list of numbers"):
            checking.operating_point(m, x0=x0)


def test_an_expression_that_does_not_evaluate_to_a_number_has_no_value():
    """A symbol left free, an undefined function, complex infinity: no value (None), so the
    point is skipped rather than the comparison failing."""
    assert checking._value(U + 1, {}) is None
    assert checking._value(sympy.Function("f")(2), {}) is None
    assert checking._value(1 / (U - 2), {U: 2}) is None
    assert checking._value(1 / (U - 2), {U: 3}) == 1.0
    assert checking._value(sympy.sqrt(-U), {U: 4}) == 2j


@pytest.mark.parametrize("text,node", [
    ("True", "Constant"), ("None", "Constant"), ("'abc'", "Constant"), ("math.sin(a)", "Call"),
    ("sin(x=a)", "Call"), ("a if a else b", "IfExp"), ("a[0]", "Subscript"), ("a.b", "Attribute"),
    ("a < b", "Compare"), ("lambda: a", "Lambda"), ("{a}", "Set"),
])
def test_anything_outside_the_whitelist_is_refused_by_its_node(text, node):
    """A boolean, None or a string is no number; a method, a keyword argument, a conditional,
    a subscript, an attribute, a comparison, a lambda, a set: each refused by its ast node."""
    with pytest.raises(ParameterError) as err:
        checking.parse_expression(text, S, "e")
    assert str(err.value).startswith(f"parameter 'e': cannot be parsed: '{node}' is not allowed")


def test_the_depth_bound_at_40_calls_exactly():
    """sin^40(a): the deepest node (a) at depth 40 is accepted."""
    checking.parse_expression("sin(" * 40 + "a" + ")" * 40, S)


def test_a_symbolic_identical_entry_has_no_gap():
    res, e = _sym(U * (sympy.sin(x) ** 2 + sympy.cos(x) ** 2), U)
    assert (e["verdict"], e["max_rel_gap"], e["points"]) == ("identical", 0.0, 0)
    assert res["max_rel_gap"] == 0.0 and res["points"] == 0


def test_one_one_sided_point_against_two_compared_ones_is_within_tolerance():
    """psi / (s0 + s1 − 2) (s_k = |sign(psi − k)|, s_{−2} for psi + 2) is defined at psi = 0, 1
    (0 and −1); psi / (s0 + s1 + s_{−2} − 3) at psi = 0, 1, −2 (0, −1, 2): they agree at the two
    points where both are defined, one point has only one side: 2 > 1, within tolerance."""
    psi = sympy.Symbol("psi", real=True)
    s = lambda e: sympy.Abs(sympy.sign(e))   # noqa: E731
    g = psi / (s(psi) + s(psi - 1) - 2)
    m = psi / (s(psi) + s(psi - 1) + s(psi + 2) - 3)
    verdict, gap, n = checking._sym_verdict(g, m, 1e-6, 1e-9)
    assert (verdict, gap, n) == ("within_tolerance", 0.0, 2)


def test_the_imaginary_rounding_bound_is_relative_to_one_plus_the_real_part():
    """|im| <= 1e-12 (1 + |re|): 1e-12 j is real (0.0), 1.5e-12 j is not; 3 + 3.5e-12 j is 3
    (bound 4e-12), 3 + 4.5e-12 j is not."""
    assert checking._jsonable_number(1e-12j) == 0.0
    assert checking._jsonable_number(1.5e-12j) == [0.0, 1.5e-12]
    assert checking._jsonable_number(3 + 3.5e-12j) == 3.0
    assert checking._jsonable_number(3 + 4.5e-12j) == [3.0, 4.5e-12]


def test_each_parameter_domain_gives_its_symbol_assumptions():
    """positive, nonnegative, nonzero (and real), real: the SymPy symbols of a model's
    parameters carry the domain (a nonzero parameter is real too: sqrt(k^2) is |k|)."""
    from gnc_sym.model import Model

    m = Model("domains")
    xs = m.state("x")
    ks = {d: m.param(f"k_{d}", 1.0, domain=d) for d in ("positive", "nonnegative", "nonzero",
                                                        "real")}
    m.set_dynamics(x=xs * sum(ks.values()))
    s = checking.param_symbols(m)
    assert s["k_positive"].is_positive is True
    assert s["k_nonnegative"].is_nonnegative is True and s["k_nonnegative"].is_positive is None
    assert s["k_nonzero"].is_nonzero is True and s["k_nonzero"].is_real is True
    assert s["k_nonzero"].is_positive is None
    assert s["k_real"].is_real is True and s["k_real"].is_nonzero is None
    assert sympy.sqrt(s["k_nonzero"] ** 2) == sympy.Abs(s["k_nonzero"])


def test_a_checked_entry_shows_the_models_simplified_entry():
    """x' = x (a + a b)/(1 + b): the model's entry in the check is shown simplified, "a"."""
    from gnc_sym.model import Model

    m = Model("ratio")
    xs = m.state("x")
    a, b = m.param("a", 2.0, domain="positive"), m.param("b", 1.0, domain="positive")
    m.set_dynamics(x=xs * (a + a * b) / (1 + b))
    c = checking.check_linearisation(m, {"A": "[[a]]"}, [0.0], [])["check"]
    assert c["verdict"] == "identical" and c["entries"][0]["model"] == "a"


def test_numbers_substituted_in_a_symbolic_linearisation_are_exact_rationals():
    """K = 0.5, T = 2: B = K/T = 1/4 as a SymPy Rational (not the Float 0.25)."""
    s = checking.linearisation(ship.cross_track(), [0, 0, 0], [0], symbolic=True,
                               numeric_params={"chi_p": 0.0, "K": 0.5, "T": 2.0})
    assert s["B"][2, 0] == sympy.Rational(1, 4) and isinstance(s["B"][2, 0], sympy.Rational)


def test_the_node_bound_one_past_it():
    """-a + a + ... (500 names) is 2000 nodes; three of its names written as the constant 1
    (a Constant has no Load child: one node less each) after one more name is 2001: refused."""
    text = "-a+" + "+".join(["a"] * 497 + ["1"] * 3)
    with pytest.raises(ParameterError, match="too large"):
        checking.parse_expression(text, S)
    assert checking.parse_expression("-a+" + "+".join(["a"] * 496 + ["1"] * 3), S) == 495 * A_ + 3


def test_a_symbolic_gap_exactly_at_the_tolerance_is_within_it():
    """U + 1/4 against U with rtol 0, atol 1/4: the gap is exactly 1/4 at the simple points
    (binary fractions): within the tolerance (<=), at the verdict and at the counterexample
    search alike; 5/16 is past it."""
    g = U + sympy.Rational(1, 4)
    assert checking._sym_verdict(g, U, 0.0, 0.25, n_check=0)[0] == "within_tolerance"
    assert checking._differs(g, U, {U: 2}, 0.0, 0.25) is False
    assert checking._differs(U + sympy.Rational(5, 16), U, {U: 2}, 0.0, 0.25) is True
    assert checking._sym_verdict(U + sympy.Rational(5, 16), U, 0.0, 0.25, n_check=0)[0] == \
        "different"


def test_the_counterexample_tolerance_grows_with_the_models_magnitude():
    """U (1 + 5e-7) + (U − 2)^2 against U: at U = 2 the gap 1e-6 is within atol + rtol |m| =
    1e-9 + 2e-6 (a tolerance rtol / |m| = 5e-7 would not hold it), so the point shown is U = 3,
    where the (U − 2)^2 term makes them differ by 1 + 1.5e-6."""
    res, e = _sym(U * (1 + sympy.Rational(5, 10 ** 7)) + (U - 2) ** 2, U)
    assert e["verdict"] == "different"
    ce = res["counterexample"]
    assert ce["point"] == {"U": 3.0}
    assert ce["entries"][0]["given"] == pytest.approx(4 + 1.5e-6, rel=1e-14)
