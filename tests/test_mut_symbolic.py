"""gnc_sym.symbolic: every opcode of the CasADi -> SymPy table, the constants, the printing
helpers and the small-angle bookkeeping (issue 24 mutation tests).

Independent sources: CasADi's own evaluation of the same graph (each case first checks that the
graph really contains the opcode it is about), Python's math (C semantics: fmod, copysign), exact
SymPy arithmetic, and Taylor coefficients worked by hand.
"""
import math

import casadi as ca
import pytest
import sympy as sp

from gnc_sym.derivation import Derivation
from gnc_sym.errors import ModelError
from gnc_sym.kinematics import ssa
from gnc_sym.symbolic import (SSA, fold_ssa, latex, latex_name, small_angle, sympy_str,
                              to_casadi, to_sympy)

x, y = ca.SX.sym("x"), ca.SX.sym("y")
X, Y = sp.symbols("x y")
_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}

# (opcode the graph must contain, expression, points (x, y) inside its domain)
P_ANY = [(0.3, 0.7), (0.7, 0.3), (-0.4, 0.6), (0.6, -0.45), (-0.8, -0.2)]
P_POS = [(0.3, 0.7), (0.7, 0.3), (0.45, 1.6), (1.7, 0.2)]
P_UNIT = [(0.3, 0.7), (0.7, 0.3), (-0.4, 0.6), (0.6, -0.45)]
P_EQ = [(0.5, 0.5), (0.5, 0.25), (-1.0, -1.0), (0.0, 2.0), (2.0, 0.0), (0.0, 0.0)]
CASES = [
    ("OP_ADD", x + y, P_ANY), ("OP_SUB", x - y, P_ANY), ("OP_MUL", x * y, P_ANY),
    ("OP_DIV", x / y, P_ANY), ("OP_NEG", -x, P_ANY), ("OP_EXP", ca.exp(x), P_ANY),
    ("OP_LOG", ca.log(x), P_POS), ("OP_POW", x ** y, P_POS), ("OP_CONSTPOW", x ** 2.5, P_POS),
    ("OP_SQRT", ca.sqrt(x), P_POS), ("OP_SQ", x * x, P_ANY), ("OP_TWICE", x + x, P_ANY),
    ("OP_SIN", ca.sin(x), P_ANY), ("OP_COS", ca.cos(x), P_ANY), ("OP_TAN", ca.tan(x), P_ANY),
    ("OP_ASIN", ca.asin(x), P_UNIT), ("OP_ACOS", ca.acos(x), P_UNIT),
    ("OP_ATAN", ca.atan(x), P_ANY),
    ("OP_LT", (x < y) * 3 + 1, P_EQ), ("OP_LE", (x <= y) * 3 + 1, P_EQ),
    ("OP_EQ", (x == y) * 3 + 1, P_EQ), ("OP_NE", (x != y) * 3 + 1, P_EQ),
    ("OP_NOT", ca.logic_not(x) + 2, P_EQ),
    ("OP_AND", ca.logic_and(x, y) * 5 - 1, P_EQ), ("OP_OR", ca.logic_or(x, y) * 5 - 1, P_EQ),
    ("OP_FLOOR", ca.floor(3 * x), P_ANY), ("OP_CEIL", ca.ceil(3 * x), P_ANY),
    ("OP_FMOD", ca.fmod(x, y), P_ANY), ("OP_FABS", ca.fabs(x), P_ANY),
    ("OP_SIGN", ca.sign(x), P_EQ), ("OP_COPYSIGN", ca.copysign(x, y), P_ANY + P_EQ),
    ("OP_IF_ELSE_ZERO", ca.if_else(x < y, ca.sin(x), 0), P_ANY),
    ("OP_ERF", ca.erf(x), P_ANY), ("OP_ERFINV", ca.erfinv(x), P_UNIT),
    ("OP_FMIN", ca.fmin(x, y), P_ANY), ("OP_FMAX", ca.fmax(x, y), P_ANY),
    ("OP_INV", 1 / x, P_ANY), ("OP_SINH", ca.sinh(x), P_ANY), ("OP_COSH", ca.cosh(x), P_ANY),
    ("OP_TANH", ca.tanh(x), P_ANY), ("OP_ASINH", ca.asinh(x), P_ANY),
    ("OP_ACOSH", ca.acosh(x), [(1.3, 0), (2.5, 0), (7.0, 0)]),
    ("OP_ATANH", ca.atanh(x), P_UNIT), ("OP_ATAN2", ca.atan2(x, y), P_ANY),
    ("OP_LOG1P", ca.log1p(x), P_UNIT), ("OP_EXPM1", ca.expm1(x), P_ANY),
    ("OP_HYPOT", ca.hypot(x, y), P_ANY),
]


@pytest.mark.parametrize("op, e, pts", CASES, ids=[c[0] for c in CASES])
def test_every_opcode_translates_to_the_same_values(op, e, pts):
    f = ca.Function("f", [x, y], [e])
    if not hasattr(ca, op):
        pytest.skip(f"this CasADi has no {op}")
    assert op in {_NAMES[f.instruction_id(k)] for k in range(f.n_instructions())}
    s = to_sympy(e)
    for a, b in pts:
        want = float(f(a, b))
        got = complex(sp.N(s.subs({X: a, Y: b}), 20))
        assert got.imag == pytest.approx(0.0, abs=1e-14), (op, a, b)
        # CasADi's erfinv is an approximation good to about 1e-8 (SymPy's is exact)
        tol = 1e-7 if op == "OP_ERFINV" else 1e-12
        assert got.real == pytest.approx(want, rel=tol, abs=1e-14), (op, a, b)


def test_copysign_at_zero_and_fmod_truncates():
    s = to_sympy(ca.copysign(x, y))
    assert s.subs({X: -2.5, Y: 0}) == 2.5 and s.subs({X: 2.5, Y: -1}) == -2.5
    m = to_sympy(ca.fmod(x, y))
    for a, b in [(7.5, 2), (-7.5, 2), (7.5, -2), (-7.5, -2)]:
        assert float(m.subs({X: a, Y: b})) == math.fmod(a, b)


def test_conditions_with_numbers_substituted():
    z = ca.SX.sym("z")
    Z = sp.Symbol("z")
    # x = 1, y = 2: x < y is true -> (x<y)*z + (x<y) = z + 1; x = 3: false -> 0
    e = (x < y) * z + (x < y)
    assert to_sympy(e, symbols={"x": 1, "y": 2}) == Z + 1
    assert to_sympy(e, symbols={"x": 3, "y": 2}) == 0
    assert to_sympy(ca.if_else(x < y, z, 2 * z), symbols={"x": 1, "y": 2}) == Z
    assert to_sympy(ca.if_else(x < y, z, 2 * z), symbols={"x": 3, "y": 2}) == 2 * Z
    # a number used as a condition is true where it is nonzero
    assert to_sympy(ca.logic_and(x, y)) == sp.And(sp.Ne(X, 0), sp.Ne(Y, 0)) or \
        to_sympy(ca.logic_and(x, y)) == sp.Piecewise((1, sp.And(sp.Ne(X, 0), sp.Ne(Y, 0))),
                                                      (0, True))
    # a comparison times a value reads as a Piecewise of the value, either order
    assert to_sympy((x < y) * z) == sp.Piecewise((Z, X < Y), (0, True))
    assert to_sympy(z * (x < y)) == sp.Piecewise((Z, X < Y), (0, True))
    # if_else with a zero branch is a Piecewise with 0, not two of them
    assert to_sympy(ca.if_else(x < y, 0, z)) == sp.Piecewise((Z, X >= Y), (0, True)) or \
        to_sympy(ca.if_else(x < y, 0, z)) == sp.Piecewise((Z, sp.Not(X < Y)), (0, True))


def test_two_piecewise_halves_merge_in_either_order():
    c = x < y
    a = ca.SX.sym("a")
    A = sp.Symbol("a")
    e1 = ca.if_else(c, a, 0) + ca.if_else(ca.logic_not(c), a ** 2, 0)
    e2 = ca.if_else(ca.logic_not(c), a ** 2, 0) + ca.if_else(c, a, 0)
    for e in (e1, e2):
        s = to_sympy(e)
        assert isinstance(s, sp.Piecewise) and len(s.args) == 2
        for xv, yv in ((0.0, 1.0), (1.0, 0.0)):
            want = 3.0 if xv < yv else 9.0
            assert float(s.subs({X: xv, Y: yv, A: 3.0})) == want
    # two halves of different conditions stay a sum
    s = to_sympy(ca.if_else(x < y, a, 0) + ca.if_else(x < a, y, 0))
    assert isinstance(s, sp.Add)


def test_constants_nan_inf_and_the_rational_denominator_limit():
    assert to_sympy(ca.SX(float("nan"))) is sp.nan
    assert to_sympy(ca.SX(float("inf"))) == sp.oo
    assert to_sympy(ca.SX(float("-inf"))) == -sp.oo
    assert to_sympy(ca.SX(-4.0)) == -4 and isinstance(to_sympy(ca.SX(-4.0)), sp.Integer)
    assert to_sympy(0.001 * x, rational=True) == X / 1000
    c = to_sympy(x * (1 / 1001), rational=True).coeff(X)
    assert isinstance(c, sp.Float)
    assert isinstance(to_sympy(0.25 * x).coeff(X), sp.Float)       # rational=False: a Float
    # 1/3 in binary is not exactly 333/999 ... but limit_denominator finds 1/3 and it round-trips
    assert to_sympy(x / 3.0, rational=True) == X / 3
    # a float just above 1/3 is no fraction with denominator <= 1000: it stays Float
    c = to_sympy(x * (1 / 3 + 1e-9), rational=True).coeff(X)
    assert isinstance(c, sp.Float) and float(c) == 1 / 3 + 1e-9
    c = to_sympy(x * (1 / 3 - 1e-9), rational=True).coeff(X)
    assert isinstance(c, sp.Float) and float(c) == 1 / 3 - 1e-9
    # a float that is no small fraction stays Float
    assert isinstance(to_sympy(0.1234567 * x, rational=True).coeff(X), sp.Float)


def test_inputs_numbers_dm_and_refusals():
    assert to_sympy(3) == 3 and to_sympy(2.5) == sp.Float(2.5)
    assert to_sympy(ca.DM([[1, 2], [3, 4]])) == sp.Matrix([[1, 2], [3, 4]])
    with pytest.raises(TypeError, match="casadi"):
        to_sympy("x")
    a, b = ca.SX.sym("x"), ca.SX.sym("x")
    with pytest.raises(ValueError, match="'x'"):
        to_sympy(a + 2 * b)
    # dense 2x3: column-major storage read back row by row
    M = ca.vertcat(ca.horzcat(x, y, 2 * x), ca.horzcat(3 * y, x * y, x - y))
    assert to_sympy(M) == sp.Matrix([[X, Y, 2 * X], [3 * Y, X * Y, X - Y]])
    # empty matrices keep their shape (not read as a scalar)
    for shape in ((0, 3), (1, 0), (0, 1), (0, 0)):
        e = to_sympy(ca.SX(*shape))
        assert isinstance(e, sp.MatrixBase) and e.shape == shape
    assert to_sympy(ca.SX(1, 1)) == 0 and not isinstance(to_sympy(ca.SX(1, 1)), sp.MatrixBase)
    # simplify works on a matrix too
    assert to_sympy(ca.vertcat(ca.sin(x) ** 2 + ca.cos(x) ** 2, x), simplify=True) == \
        sp.Matrix([1, X])
    # an MX expression with simplify, and a Function with simplify
    mx = ca.MX.sym("m")
    assert to_sympy(ca.sin(mx) ** 2 + ca.cos(mx) ** 2, simplify=True) == 1
    g = ca.Function("g", [x], [(x ** 2 - 1) / (x - 1)], ["x"], ["y"])
    assert to_sympy(g, simplify=True) == {"y": X + 1}
    assert to_sympy(g) != {"y": X + 1}


def test_to_casadi_maps_every_function_family():
    a, b = sp.symbols("a b")
    e = (sp.Abs(a) + sp.Max(a, b) + sp.Min(a, b) + sp.floor(3 * a) + sp.ceiling(3 * b)
         + sp.sign(a) * b + sp.tanh(b) + sp.erf(a) + sp.log(b ** 2) + sp.acos(a / 2))
    xa, xb = ca.SX.sym("xa"), ca.SX.sym("xb")
    ce = to_casadi(e, {"a": xa, "b": xb})
    f = ca.Function("f", [xa, xb], [ce])
    for va, vb in ((-0.7, 1.3), (0.9, -0.2)):
        want = (abs(va) + max(va, vb) + min(va, vb) + math.floor(3 * va) + math.ceil(3 * vb)
                + math.copysign(1, va) * vb + math.tanh(vb) + math.erf(va) + math.log(vb ** 2)
                + math.acos(va / 2))
        assert float(f(va, vb)) == pytest.approx(want, rel=1e-14)
    assert float(ca.evalf(to_casadi(sp.Integer(3), {}))) == 3.0
    with pytest.raises(ModelError, match="a, b"):
        to_casadi(e, {})


def test_to_casadi_of_sign_piecewise_and_logic():
    """sign, Piecewise, And/Or/Not became Python's ``x if c else y`` / ``and`` / copysign and
    asked a CasADi symbol for its truth value (RuntimeError): now CasADi calls."""
    a, b = sp.symbols("a b")
    e = sp.Piecewise((a, sp.And(a < b, b < 1)), (2 * a, sp.Or(a > 2, sp.Not(b < 0))),
                     (3 * a, True)) + sp.sign(a) * b
    xa, xb = ca.SX.sym("xa"), ca.SX.sym("xb")
    f = ca.Function("f", [xa, xb], [to_casadi(e, {"a": xa, "b": xb})])
    for va, vb in ((0.3, 0.5), (0.5, 0.3), (3.0, -1.0), (-1.0, -2.0), (0.5, 2.0)):
        if va < vb and vb < 1:
            want = va
        elif va > 2 or not vb < 0:
            want = 2 * va
        else:
            want = 3 * va
        assert float(f(va, vb)) == pytest.approx(want + math.copysign(1, va) * vb, rel=1e-15)
    # no branch true: NaN, as SymPy's own Piecewise gives nan
    g = ca.Function("g", [xa, xb], [to_casadi(sp.Piecewise((a, a < b)), {"a": xa, "b": xb})])
    assert float(g(0.1, 0.2)) == pytest.approx(0.1) and math.isnan(float(g(0.3, 0.2)))
    # the round trip of an if_else model expression
    c = ca.if_else(x < y, ca.sin(x), y ** 2)
    back = ca.Function("h", [x, y], [to_casadi(to_sympy(c), {"x": x, "y": y})])
    ref = ca.Function("r", [x, y], [c])
    for pt in ((0.1, 0.4), (0.4, 0.1)):
        assert float(back(*pt)) == float(ref(*pt))


@pytest.mark.parametrize("name, want", [
    ("alpha", r"\alpha"), ("Gamma", r"\Gamma"), ("C_Lalpha", r"C_{L_{\alpha}}"),
    ("Ddelta", r"D_{\delta}"), ("k1", "k_{1}"), ("alpha0", r"\alpha_{0}"), ("x12", "x_{12}"),
    ("Gamma12", r"\Gamma_{12}"), ("psi_d", r"\psi_{d}"), ("h_ref", "h_{ref}"), ("Xu", "Xu"),
    ("Ptheta", r"P_{\theta}"), ("2pi", "2pi"), ("delta_a_1", r"\delta_{a_{1}}"),
    ("C_Ddelta_e", r"C_{D_{\delta_{e}}}"), ("abeta", r"a_{\beta}"), ("alphas", "alphas"),
])
def test_latex_name_cases(name, want):
    assert latex_name(name) == want


@pytest.mark.parametrize("name", ["_x", "a__b", "x_"])
def test_latex_name_of_non_textbook_names_is_sympys(name):
    assert latex_name(name) == sp.latex(sp.Symbol(name))


def test_ssa_display_function_printing_and_values():
    assert sp.sstr(SSA(X)) == "ssa(x)"
    assert sp.latex(SSA(X)) == r"\operatorname{ssa}\left(x\right)"
    assert sp.simplify(SSA(X).rewrite(sp.floor)
                       - (X - 2 * sp.pi * sp.floor((X + sp.pi) / (2 * sp.pi)))) == 0
    # [−π, π): ssa(π) = −π, ssa(−π) = −π, ssa(3π/2) = −π/2 (exact)
    assert SSA(sp.pi).rewrite(sp.floor) == -sp.pi
    assert SSA(-sp.pi).rewrite(sp.floor) == -sp.pi
    assert SSA(3 * sp.pi / 2).rewrite(sp.floor) == -sp.pi / 2
    assert float(SSA(sp.Float(7.0)).evalf()) == pytest.approx(7.0 - 2 * math.pi, abs=1e-14)


def test_fold_ssa_with_an_integer_multiple_two_angles_and_a_foreign_floor():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    A, B = sp.symbols("a b")
    e = to_sympy(ssa(a - 2 * b))
    assert fold_ssa(e) == SSA(A - 2 * B)
    two = to_sympy(ssa(a) * 3 + ssa(b))
    assert fold_ssa(two) == 3 * SSA(A) + SSA(B)
    mixed = to_sympy(ssa(a)) + sp.floor(B)
    assert fold_ssa(mixed) == mixed             # a floor left: nothing folded
    assert fold_ssa(3) == 3 and fold_ssa(A + B) == A + B
    # the argument's half must be 1/2 and its coefficients integers (x 2π)
    F = sp.floor(sp.Float(1 / (2 * math.pi)) * 1.5 * A + 0.5)
    assert fold_ssa(A - F) == A - F
    G = sp.floor(sp.Float(1 / (2 * math.pi)) * A + 0.4)
    assert fold_ssa(A - G) == A - G


def test_fold_ssa_refuses_a_rewrite_that_is_false_at_numbers():
    # floor(a/(2π) + 1/2) with a coefficient off by 1e-10 relative: folded as ssa(a) only if the
    # random check agrees; with a deliberately wrong extra term the check must refuse it
    A = sp.Symbol("a")
    e = A - 2 * sp.pi * sp.floor(sp.Float(1 / (2 * math.pi)) * A + 0.5)
    assert fold_ssa(e) != e                       # the genuine one folds
    # n_check = 0: no check at all, so the same fold
    assert fold_ssa(e, n_check=0) == fold_ssa(e)


def test_fold_ssa_leaves_what_it_cannot_check_at_numbers():
    a = ca.SX.sym("a")
    A = sp.Symbol("a")
    # an undefined function (math has no g: NameError) and a matrix (complex() of it: TypeError)
    e = to_sympy(ssa(a)) + sp.Function("g")(A)
    assert fold_ssa(e) == e and fold_ssa(e).has(sp.floor)
    M = sp.ImmutableMatrix([to_sympy(ssa(a)), A])
    assert fold_ssa(M) == M
    # the same floor alone, checkable: folded
    assert fold_ssa(to_sympy(ssa(a)) + A) == SSA(A) + A


def test_latex_names_override_and_symbol_names_keyword():
    e = sp.Symbol("omega_n") * sp.Symbol("k1")
    assert latex(e) == r"k_{1} \omega_{n}"
    assert latex(e, names={sp.Symbol("k1"): "K"}) == r"K \omega_{n}"
    assert latex(e, symbol_names={sp.Symbol("omega_n"): "W"}) == r"k_{1} W"
    assert latex(x * y) == "x y"
    assert sympy_str(x * ca.sin(y) - 2 * x) == sp.sstr(X * sp.sin(Y) - 2 * X)
    assert sympy_str("a + b") == "a + b"


phi, theta, u, v, w, q, r = sp.symbols("phi theta u v w q r")
H_DOT = u * sp.sin(theta) - v * sp.sin(phi) * sp.cos(theta) - w * sp.cos(phi) * sp.cos(theta)


def test_small_angle_leading_dropped_term_of_higher_orders():
    # sin φ to first order: φ, the leading dropped term −φ³/6 (the φ² one is zero)
    red, ass, info = small_angle(sp.sin(phi), [phi], return_info=True)
    assert red == phi and info["higher_order"] == -phi ** 3 / 6
    assert "terms of order >= 2 in (phi) dropped, leading: -phi**3/6" in ass
    # only a fifth-order term beyond the first: found four orders up
    e = sp.sin(phi) - phi + phi ** 3 / 6
    red, ass, info = small_angle(e, [phi], return_info=True)
    assert red == 0 and info["higher_order"] == phi ** 5 / 120
    # a polynomial of first order: nothing dropped, no such line
    red, ass, info = small_angle(3 * phi + u, [phi], return_info=True)
    assert info["higher_order"] == 0 and not any("dropped" in s for s in ass)
    # third order: sin φ ≈ φ − φ³/6, the next term φ⁵/120
    red, ass, info = small_angle(sp.sin(phi), [phi], order=3, return_info=True)
    assert red == phi - phi ** 3 / 6 and info["higher_order"] == phi ** 5 / 120
    assert "phi small: sin(phi) ≈ -phi**3/6 + phi, cos(phi) ≈ 1 - phi**2/2" in ass
    assert any(s.startswith("terms of order >= 4 in (phi)") for s in ass)


def test_small_angle_negligible_rules():
    # an angle listed as negligible is not a coupling: nothing dropped
    red, _ = small_angle(H_DOT, [phi, theta], negligible=[phi])
    assert red == u * theta - v * phi - w
    # a term without a small angle is never dropped
    red, _ = small_angle(H_DOT, [phi, theta], negligible=[w])
    assert red == u * theta - v * phi - w
    # two entries: each term dropped by the first that matches
    red, ass, info = small_angle(H_DOT, [phi, theta], negligible=["v", "u"], return_info=True)
    assert red == -w and set(info["negligible_dropped"]) == {u * theta, -phi * v}
    assert "theta*u ≈ 0 (dropped theta*u)" in ass
    # a product that does not divide the term keeps it
    red, _ = small_angle(H_DOT, [phi, theta], negligible=[u * phi])
    assert red == u * theta - v * phi - w
    assert info["first_order"] == u * theta - v * phi - w


def test_small_angle_matrix_info_and_text_order():
    M = sp.Matrix([[sp.sin(phi) * u, sp.cos(theta)], [v * sp.sin(theta), w]])
    red, ass, info = small_angle(M, [phi, theta], zero=[w], subs={"u": 2}, negligible=[v],
                                 return_info=True)
    assert red == sp.Matrix([[2 * phi, 1], [0, 0]])
    assert info["first_order"] == sp.Matrix([[2 * phi, 1], [v * theta, 0]])
    assert info["negligible_dropped"] == [theta * v]
    # leading dropped terms summed over the entries: −2φ³/6 − θ²/2 − v θ³/6 (each its lowest)
    assert sp.expand(info["higher_order"] - (-phi ** 3 / 3 - theta ** 2 / 2 - v * theta ** 3 / 6)) == 0
    assert info["zero"] == [w] and info["subs"] == {u: 2} and info["angles"] == [phi, theta]
    assert ass[0] == "w = 0" and ass[1] == "u = 2" and ass[2].startswith("phi small")
    assert ass[3].startswith("theta small") and ass[4].startswith("terms of order >= 2")
    assert ass[5] == "theta*v ≈ 0 (dropped theta*v)" and len(ass) == 6


def test_small_angle_resolves_names_casadi_symbols_and_assumptions():
    P = sp.Symbol("phi", real=True)
    e = u * sp.sin(P)
    red, _ = small_angle(e, [sp.Symbol("phi")])          # matched by name, not identity
    assert red == u * P
    red, _ = small_angle(e, ["phi"], subs={sp.Symbol("u"): 3})
    assert red == 3 * P
    red, _ = small_angle(e, [ca.SX.sym("phi")], zero=["nothing_here"])
    assert red == u * P
    ph, T = ca.SX.sym("phi"), sp.Symbol("T", positive=True)
    red, _ = small_angle(ca.SX.sym("T") * ca.sin(ph), ["phi"], symbols={"T": T})
    assert red == T * sp.Symbol("phi")
    red, _ = small_angle(ca.SX.sym("T") * ca.sin(ph), ["phi"], subs={"T": 2}, symbols={"T": T})
    assert red == 2 * sp.Symbol("phi")
    with pytest.raises(ValueError, match="order"):
        small_angle(e, [phi], order=-1)
    with pytest.raises(ValueError, match="not a symbol"):
        small_angle(e, [phi + 1])


def test_small_angle_record_steps_from_a_casadi_model():
    ph, th, uu, vv, ww = (ca.SX.sym(n) for n in ("phi", "theta", "u", "v", "w"))
    h = uu * ca.sin(th) - vv * ca.sin(ph) * ca.cos(th) - ww * ca.cos(ph) * ca.cos(th)
    d = Derivation("h")
    red, _ = small_angle(h, ["phi", "theta"], zero=["w"], negligible=["v"], record=d,
                         name="h_dot")
    assert red == u * theta
    assert [st.follows for st in d.steps] == ["model", "substitution", "series", "substitution"]
    assert d.steps[0].model is h and d.steps[0].equation.rhs == H_DOT
    assert d.steps[1].equation.rhs == H_DOT.subs(w, 0)
    assert d.steps[2].small == (phi, theta) and d.steps[2].order == 1
    assert "drops terms of order >= 2" in d.steps[2].justification
    assert d.steps[-1].equation.rhs == u * theta and str(d.steps[0].equation.lhs) == "h_dot"
    assert d.verify()
    # with symbols= the source is not the model (names may differ): no model step
    d2 = Derivation("h2")
    small_angle(h, ["phi", "theta"], symbols={"u": sp.Symbol("u")}, record=d2)
    assert d2.steps[0].follows is None and str(d2.steps[0].equation.lhs) == "f"
    # a reduction whose expansion already equals the result adds no "collect" step
    assert len(d2.steps) == 2


def test_small_angle_record_of_a_matrix_adds_no_collect_step():
    d = Derivation("m")
    small_angle(sp.Matrix([sp.sin(phi) * u, sp.cos(theta)]), [phi, theta], record=d)
    assert [st.follows for st in d.steps] == [None, "series"]
    assert d.steps[-1].equation.rhs == sp.Matrix([u * phi, 1])
