"""Tests of gnc_sym.symbolic: the graph translation against CasADi's own evaluation, printing round
trips, and the small-angle reductions of the exam (P1 1b, P2 2a, ERRATA 15) derived by hand."""
import casadi as ca
import numpy as np
import pytest
import sympy

from gnc_sym.symbolic import latex, small_angle, sympy_str, to_sympy

RNG_SEED = 20240611
N_POINTS = 50


def _points(n_vars, lo, hi):
    rng = np.random.default_rng(RNG_SEED)
    return rng.uniform(lo, hi, size=(N_POINTS, n_vars))


def _sympy_eval(e, syms, pt):
    return complex(e.subs(dict(zip(syms, pt))).evalf())


# ------------------------------------------------------------------ translation vs CasADi numbers

def test_scalar_expression_matches_casadi_at_random_points():
    x, y, z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
    e = (ca.sin(x) * ca.atan2(y, z)
         + ca.sqrt(x) * x ** 3          # constant power
         + x ** y                        # variable power
         + x ** 2.5
         + ca.if_else(y < z, ca.tanh(y), ca.fabs(z) * y)
         + ca.if_else(x >= 1, ca.cos(z), 0)
         - ca.exp(-x) / (1 + z ** 2)
         + ca.fmax(y, z) * ca.sign(z))
    f = ca.Function("f", [x, y, z], [e])
    s = to_sympy(e)
    X, Y, Z = sympy.symbols("x y z")
    assert s.free_symbols == {X, Y, Z}
    assert s.has(sympy.Piecewise, sympy.atan2, sympy.Abs, sympy.tanh, sympy.sign)
    fn = sympy.lambdify((X, Y, Z), s, modules="numpy")
    # x > 0 so that sqrt(x) and x**y are real; y, z both signs so that every branch is taken
    pts = _points(3, -2.0, 2.0)
    pts[:, 0] = np.abs(pts[:, 0]) + 0.05
    branches = set()
    for pt in pts:
        expected = float(f(*pt))
        assert fn(*pt) == pytest.approx(expected, rel=1e-12, abs=1e-12)
        branches.add((pt[1] < pt[2], pt[0] >= 1))
    assert len(branches) == 4  # all if_else branches were exercised


def test_matrix_expression_keeps_shape_and_structural_zeros():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    M = ca.SX(3, 2)  # all structural zeros
    M[0, 0] = ca.cos(x) * y
    M[2, 0] = x ** 2
    M[1, 1] = ca.atan2(x, y) - 1
    assert M.nnz() == 3
    s = to_sympy(M)
    X, Y = sympy.symbols("x y")
    assert isinstance(s, sympy.MatrixBase) and s.shape == (3, 2)
    assert s[1, 0] == 0 and s[0, 1] == 0 and s[2, 1] == 0
    assert s[0, 0] == Y * sympy.cos(X)
    assert s[2, 0] == X ** 2
    f = ca.Function("f", [x, y], [M])
    for pt in _points(2, -3.0, 3.0):
        expected = np.array(f(*pt).full())
        got = np.array(s.subs({X: pt[0], Y: pt[1]}).evalf(), dtype=float)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_vector_input_elements_are_named_like_casadi():
    x = ca.SX.sym("x", 3)
    s = to_sympy(x[0] * x[2] + ca.sin(x[1]))
    x0, x1, x2 = sympy.symbols("x_0 x_1 x_2")
    assert s == x0 * x2 + sympy.sin(x1)


def test_function_gives_dict_of_named_outputs_sx_and_mx():
    u, theta, w = ca.SX.sym("u"), ca.SX.sym("theta"), ca.SX.sym("w")
    f = ca.Function("kin", [ca.vertcat(u, w), theta], [u * ca.sin(theta) - w, ca.cos(theta)],
                    ["nu", "theta"], ["h_dot", "c"])
    out = to_sympy(f)
    U, TH, W = sympy.symbols("u theta w")
    assert set(out) == {"h_dot", "c"}
    assert out["h_dot"] == U * sympy.sin(TH) - W
    assert out["c"] == sympy.cos(TH)

    X = ca.MX.sym("X", 2)
    g = ca.Function("g", [X], [X[0] * ca.sin(X[1])], ["X"], ["y"])
    X0, X1 = sympy.symbols("X_0 X_1")
    assert to_sympy(g) == {"y": X0 * sympy.sin(X1)}
    assert to_sympy(X * ca.sin(X[1])) == sympy.Matrix([X0, X1]) * sympy.sin(X1)


def test_symbols_with_assumptions_and_default_assumptions():
    T, K = ca.SX.sym("T"), ca.SX.sym("K")
    Ts = sympy.Symbol("T", positive=True)
    s = to_sympy(ca.sqrt(T ** 2) * K, symbols={"T": Ts})
    assert s == Ts * sympy.Symbol("K")  # sqrt(T**2) = T only because T > 0
    s2 = to_sympy(K, assumptions={"real": True})
    assert s2 == sympy.Symbol("K", real=True)


def test_constants_integer_float_rational():
    x = ca.SX.sym("x")
    X = sympy.Symbol("x")
    s = to_sympy(3.0 * x + 0.1)
    assert s == 3 * X + sympy.Float(0.1)
    assert isinstance(s.coeff(X), sympy.Integer)
    assert to_sympy(0.5 * x + 0.25, rational=True) == X / 2 + sympy.Rational(1, 4)
    assert to_sympy(ca.SX(7)) == 7
    assert to_sympy(x ** 2.5, rational=True) == X ** sympy.Rational(5, 2)


def test_if_else_reads_as_one_piecewise():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    X, Y = sympy.symbols("x y")
    s = to_sympy(ca.if_else(x < y, x, y ** 2))
    assert s == sympy.Piecewise((X, X < Y), (Y ** 2, True))
    assert to_sympy(ca.fabs(x) * ca.sign(y)) == sympy.Abs(X) * sympy.sign(Y)


def test_fmod_is_c_fmod():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [ca.fmod(x, y)])
    s = to_sympy(ca.fmod(x, y))
    X, Y = sympy.symbols("x y")
    for a, b in [(5.5, 3), (-5.5, 3), (5.5, -3), (-5.5, -3)]:
        assert float(s.subs({X: a, Y: b})) == pytest.approx(float(f(a, b)))


def test_unsupported_operation_is_reported():
    x = ca.SX.sym("x")
    g = ca.Function("g", [x], [x ** 2], {"never_inline": True})
    e = g(ca.sin(x))
    if not any(ca.Function("t", [x], [e]).instruction_id(k) == ca.OP_CALL
               for k in range(ca.Function("t", [x], [e]).n_instructions())):
        pytest.skip("this CasADi inlines the call")
    with pytest.raises(NotImplementedError, match="OP_CALL"):
        to_sympy(e)


def test_simplify_option():
    x = ca.SX.sym("x")
    s = to_sympy(ca.sin(x) ** 2 + ca.cos(x) ** 2, simplify=True)
    assert s == 1


# ------------------------------------------------------------------ printing

@pytest.mark.parametrize("text", [
    "u*theta - w",
    "-k1*(theta*u - w) - q*u",
    "Piecewise((x, x < y), (y**2, True)) + atan2(y, x)",
    "sqrt(x)*Abs(y)*sign(x) + x**(5/2) + 0.1*tanh(x)",
    "Matrix([[x, 0], [0, x*y]])",
])
def test_sympy_str_round_trip(text):
    e = sympy.sympify(text)
    assert sympy.sympify(sympy_str(e)) == e


def test_sympy_str_of_translated_casadi_round_trips():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    e = to_sympy(ca.if_else(x < y, ca.sin(x) * 0.1, ca.atan2(y, x)) + ca.sqrt(ca.fabs(y)))
    assert sympy.sympify(sympy_str(e)) == e


def test_latex():
    theta, u = sympy.symbols("theta u")
    assert latex(u * theta) == r"\theta u"
    assert latex(ca.sin(ca.SX.sym("phi"))) == r"\sin{\left(\phi \right)}"
    # model names as the textbooks write them (SymPy alone prints C_{Ddelta e})
    e = sympy.Symbol("C_Ddelta_e") * sympy.Symbol("w") + sympy.Symbol("omega_n")
    assert latex(e) == r"C_{D_{\delta_{e}}} w + \omega_{n}"
    assert sympy.latex(sympy.Symbol("C_Ddelta_e")) == r"C_{Ddelta e}"   # what it replaces


# ------------------------------------------------------------------ small-angle reductions

phi, theta, psi, u, v, w, q, r, U = sympy.symbols("phi theta psi u v w q r U")
sin, cos = sympy.sin, sympy.cos
# [F21] Ch. 2, Rzyx row 2 (ERRATA 1 corrected), P1
E_DOT = (u * sin(psi) * cos(theta)
         + v * (cos(psi) * cos(phi) + sin(phi) * sin(theta) * sin(psi))
         + w * (sin(theta) * sin(psi) * cos(phi) - cos(psi) * sin(phi)))
PSI_DOT = q * sin(phi) / cos(theta) + r * cos(phi) / cos(theta)
H_DOT = u * sin(theta) - v * sin(phi) * cos(theta) - w * cos(phi) * cos(theta)
THETA_DOT = q * cos(phi) - r * sin(phi)


def test_small_angle_E_dot_gives_U_psi():
    red, ass = small_angle(E_DOT, ["phi", "theta", "psi"], zero=["v", "w"], subs={"u": U})
    assert red == U * psi
    assert "v = 0" in ass and "w = 0" in ass and "u = U" in ass
    for a in ("phi", "theta", "psi"):
        assert f"{a} small: sin({a}) ≈ {a}, cos({a}) ≈ 1" in ass


def test_small_angle_psi_dot_gives_r():
    red, ass = small_angle(PSI_DOT, [phi, theta, psi], zero=[q])
    assert red == r
    assert "q = 0" in ass
    assert not any(s in ("v = 0", "w = 0", "r = 0") for s in ass)


def test_small_angle_h_dot_first_order():
    # hand derivation: sin θ ≈ θ, sin φ cos θ ≈ φ, cos φ cos θ ≈ 1 (all to first order)
    red, ass, info = small_angle(H_DOT, [phi, theta], return_info=True)
    assert red == u * theta - v * phi - w
    assert not any(s.endswith("= 0") for s in ass)  # nothing was zeroed
    # the dropped second-order terms: w (φ² + θ²)/2
    assert sympy.expand(info["higher_order"] - w * (phi ** 2 + theta ** 2) / 2) == 0
    assert any(s.startswith("terms of order >= 2 in (phi, theta) dropped") for s in ass)

    red_v0, ass_v0 = small_angle(H_DOT, [phi, theta], zero=[v])
    assert red_v0 == u * theta - w
    assert ass_v0[0] == "v = 0"


def test_small_angle_minimal_conditions_errata_15():
    # ḣ ≈ uθ − vφ − w and θ̇ ≈ q − rφ: the minimal conditions are vφ ≈ 0 and rφ ≈ 0
    red, ass, info = small_angle(H_DOT, [phi, theta], negligible=[v], return_info=True)
    assert red == u * theta - w
    assert info["negligible_dropped"] == [-phi * v]
    assert "phi*v ≈ 0 (dropped -phi*v)" in ass

    red, ass = small_angle(THETA_DOT, [phi], negligible=[r * phi])
    assert red == q
    assert "phi*r ≈ 0 (dropped -phi*r)" in ass
    red, ass = small_angle(THETA_DOT, [phi])
    assert red == q - r * phi


def test_small_angle_accepts_casadi_and_matrices():
    ph, th, uu, ww, vv = (ca.SX.sym(n) for n in ("phi", "theta", "u", "w", "v"))
    h_dot = uu * ca.sin(th) - vv * ca.sin(ph) * ca.cos(th) - ww * ca.cos(ph) * ca.cos(th)
    red, ass = small_angle(h_dot, [ph, th], zero=[vv])
    assert red == u * theta - w and "v = 0" in ass
    red, _ = small_angle(sympy.Matrix([H_DOT, PSI_DOT]), [phi, theta], zero=[v, q])
    assert red == sympy.Matrix([u * theta - w, r])


def test_small_angle_second_order():
    red, ass = small_angle(cos(phi) * cos(theta), [phi, theta], order=2)
    assert red == 1 - phi ** 2 / 2 - theta ** 2 / 2
    assert "phi small: sin(phi) ≈ phi, cos(phi) ≈ 1 - phi**2/2" in ass


def test_small_angle_rejects_bad_arguments():
    with pytest.raises(ValueError):
        small_angle(H_DOT, [phi], order=0)
    with pytest.raises(ValueError):
        small_angle(H_DOT, [phi * 2])


def test_to_casadi_is_the_inverse_of_to_sympy_on_a_model_expression():
    """SymPy -> CasADi -> SymPy round trip, values checked against math by hand."""
    import casadi as ca
    import math
    import sympy as sp
    from gnc_sym.errors import ModelError
    from gnc_sym.symbolic import to_casadi, to_sympy

    a, b = sp.symbols("a b")
    e = sp.atan2(a, b) * sp.exp(-a) + sp.sqrt(b)
    xa, xb = ca.SX.sym("xa"), ca.SX.sym("xb")
    ce = to_casadi(e, {"a": xa, "b": xb})
    val = float(ca.Function("f", [xa, xb], [ce])(0.3, 2.0))
    assert val == pytest.approx(math.atan2(0.3, 2.0) * math.exp(-0.3) + math.sqrt(2.0), rel=1e-15)
    with pytest.raises(ModelError, match="symbol.*b"):
        to_casadi(e, {"a": xa})


def test_fold_ssa_shows_the_smallest_signed_angle_not_its_floor():
    """The SymPy view of ψ − ψ_d wrapped by kinematics.ssa is shown as ssa(ψ − ψ_d) (Fossen eq.
    2.236: ssa(x) = mod(x + π, 2π) − π, evaluated here with numpy); a floor of another shape is
    left alone."""
    import casadi as ca
    import numpy as np
    import sympy as sp

    from gnc_sym.kinematics import ssa
    from gnc_sym.symbolic import SSA, fold_ssa, latex, to_sympy

    psi, psi_d, Kp = ca.SX.sym("psi"), ca.SX.sym("psi_d"), ca.SX.sym("Kp")
    e = to_sympy(-Kp * ssa(psi - psi_d))
    P, Pd, K = sp.symbols("psi psi_d Kp")
    assert fold_ssa(e) == -K * SSA(P - Pd)
    assert r"\operatorname{ssa}\left(\psi - \psi_{d}\right)" in latex(e)
    for x in (-7.0, -3.0, 0.3, 3.1, 12.5):   # the display function is the same function
        assert float(SSA(sp.Float(x)).evalf()) == pytest.approx(np.mod(x + np.pi, 2 * np.pi) - np.pi,
                                                                abs=1e-12)
    x = sp.Symbol("x")
    for other in (sp.floor(0.159154943091895 * x + 0.7), sp.floor(x), x - 3 * sp.floor(x / 3)):
        assert fold_ssa(other) == other
