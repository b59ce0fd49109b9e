"""The derivation record (gnc_sym.derivation): verify() accepts what follows and refuses what does
not, the engine operations write steps whose values are right (closed forms worked by hand), and
the renderers give Markdown with $$ math, balanced LaTeX and the JSON contract."""
import json
import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from gnc_sym.backstepping import integrator_backstepping_step, time_derivative
from gnc_sym.derivation import Derivation, DerivationError, Step
from gnc_sym.design import bryson, lqr, match_coefficients
from gnc_sym.linear import StateSpace, c2d
from gnc_sym.lyapunov import lyapunov_certificate
from gnc_sym.model import Model
from gnc_sym.symbolic import small_angle

x, y, a, b, k, z, v = sp.symbols("x y a b k z v")


# ------------------------------------------------------------------ verify: each mode can fail
@pytest.mark.parametrize("how, prev, new, subs, ok", [
    ("simplify", sp.sin(x) ** 2 + sp.cos(x) ** 2, 1, None, True),
    ("simplify", sp.sin(x) ** 2 + sp.cos(x) ** 2, 2, None, False),
    ("substitution", a * x + b, 2 * x + b, {"a": 2}, True),
    ("substitution", a * x + b, 3 * x + b, {"a": 2}, False),
    ("points", sp.exp(sp.log(x ** 2 + 1)), x ** 2 + 1, None, True),
    ("points", sp.exp(sp.log(x ** 2 + 1)), x ** 2 + 2, None, False),
])
def test_verify_each_mode_accepts_and_refuses(how, prev, new, subs, ok):
    d = Derivation("t")
    d.add("previous", sp.Eq(y, prev))
    d.add("new", sp.Eq(y, new), follows=how, subs=subs)
    if ok:
        assert d.verify() == 1
    else:
        with pytest.raises(DerivationError, match="step 2"):
            d.verify()


def test_solve_series_derivative_identity_modes():
    d = Derivation("t")
    d.add("equation", sp.Eq(a * x - b, 0))
    d.add("solution", sp.Eq(x, b / a), follows="solve")
    d.add("expression", sp.Eq(y, sp.sin(x) * sp.cos(z)))
    d.add("small x, z", sp.Eq(y, x), follows="series", small=[x, z])
    d.add("a function", sp.Eq(y, x ** 2 * z))
    d.add("its derivative along x_dot = z, z_dot = -x", sp.Eq(y, 2 * x * z ** 2 - x ** 3),
          follows="derivative", subs={x: z, z: -x})
    d.add("an identity", sp.Eq(sp.cosh(x) ** 2 - sp.sinh(x) ** 2, 1), follows="identity")
    assert d.verify() == 4
    for bad in [Step("wrong solution", sp.Eq(x, a / b), follows="solve"),
                Step("wrong order", sp.Eq(y, x + 1), follows="series", small=[x, z]),
                Step("wrong derivative", sp.Eq(y, 2 * x * z), follows="derivative", subs={x: z})]:
        e = Derivation("t")
        e.add("equation", sp.Eq(a * x - b, 0) if bad.follows == "solve" else
              sp.Eq(y, sp.sin(x) * sp.cos(z)) if bad.follows == "series" else sp.Eq(y, x ** 2 * z))
        e.steps.append(bad)
        with pytest.raises(DerivationError, match=bad.statement):
            e.verify()


def test_broken_step_in_a_real_record_is_caught():
    """A record written by the engine verifies; the same record with one equation altered fails
    naming that step."""
    d = Derivation("bs")
    integrator_backstepping_step(x * y + v, v, z, k, record=d)
    assert d.verify() >= 2
    i = next(i for i, st in enumerate(d.steps) if st.statement.startswith("Substitute"))
    d.steps[i].equation = sp.Eq(d.steps[i].equation.lhs, -2 * k * z)
    with pytest.raises(DerivationError, match=f"step {i + 1}"):
        d.verify()


def test_a_wrong_value_is_caught():
    d = Derivation("v").set_values({"a": 2.0, "b": 3.0})
    d.add("sum", sp.Eq(y, a + b), value=5.0)
    assert d.verify() == 1
    d.add("product", sp.Eq(y, a * b), value=5.0)
    with pytest.raises(DerivationError, match="step 2"):
        d.verify()


# ------------------------------------------------------------------ the engine writes its steps
def test_small_angle_record():
    phi, theta, u, w = sp.symbols("phi theta u w")
    d = Derivation("2a")
    red, _ = small_angle(u * sp.sin(theta) - w * sp.cos(phi) * sp.cos(theta), ["phi", "theta"],
                         record=d, name="h_dot")
    assert red == u * theta - w
    assert d.steps[-1].equation.rhs == u * theta - w
    assert "order >= 2" in d.steps[-1].justification
    assert d.verify() >= 1


def test_small_angle_record_zero_and_negligible():
    phi, theta, u, v, w = sp.symbols("phi theta u v w")
    e = u * sp.sin(theta) - v * sp.sin(phi) * sp.cos(theta) - w * sp.cos(phi) * sp.cos(theta)
    d = Derivation("2a")
    small_angle(e, ["phi", "theta"], negligible=["v"], record=d, name="h_dot")
    assert d.steps[-1].equation.rhs == u * theta - w      # the v phi term dropped, as a step
    assert any("phi*v" in st.statement for st in d.steps)
    d2 = Derivation("1b")
    small_angle(e, ["phi", "theta"], zero=["v"], subs={"u": sp.Symbol("U")}, record=d2)
    assert [st.follows for st in d2.steps] == [None, "substitution", "substitution", "series"]
    assert d.verify() and d2.verify()


def test_linearise_record_pendulum():
    """θ̈ = −(g/l) sin θ + u: A = [[0, 1], [−g/l cos θ0, 0]], B = [0; 1], by hand."""
    m = Model("pendulum")
    th, om = m.state("theta"), m.state("omega")
    u = m.input("u")
    g, L = m.param("g", 9.81), m.param("l", 2.0)
    m.set_dynamics(theta=om, omega=-g / L * ca.sin(th) + u)
    d = Derivation("lin")
    m.linearise({"theta": math.pi / 3, "omega": 0.0}, record=d)
    vals = {st.statement: st.value for st in d.steps if st.value is not None and
            "operating point" in st.statement}
    assert vals["A[omega, theta] at the operating point"] == pytest.approx(-9.81 / 2 * 0.5)
    assert vals["A[theta, omega] at the operating point"] == 1.0
    assert vals["B[omega, u] at the operating point"] == 1.0
    # zero entries are not written
    assert not any(st.statement.startswith("A[theta, theta]") for st in d.steps)
    assert d.verify() >= 3


def test_lqr_record_double_integrator():
    """ẍ = u, Q = I, R = 1: K = [1, √3] (the ARE solved by hand: S = [[√3, 1], [1, √3]])."""
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    d = Derivation("lqr")
    lqr(A, B, np.eye(2), [[1.0]], record=d)
    K = next(st.value for st in d.steps if st.statement.startswith("The optimal gain"))
    np.testing.assert_allclose(K, [[1.0, math.sqrt(3)]], atol=1e-9)
    S = next(st.value for st in d.steps if st.statement == "The Riccati solution")
    np.testing.assert_allclose(S, [[math.sqrt(3), 1], [1, math.sqrt(3)]], atol=1e-9)
    assert d.verify() >= 3   # residual, K = R^-1 B^T S and A_cl checked at the numbers


def test_bryson_and_match_coefficients_records():
    d = Derivation("w")
    Q = bryson({"y_e": 10.0, "delta": 0.5}, record=d)
    np.testing.assert_allclose(np.diag(Q), [0.01, 4.0])
    s, Kp, Kd, T, K, zeta, wn = sp.symbols("s Kp Kd T K zeta omega_n")
    sol = match_coefficients(T * s ** 2 + (1 + K * Kd) * s + K * Kp, s ** 2 + 2 * zeta * wn * s
                             + wn ** 2, [Kp, Kd], s, record=d)
    assert sp.simplify(sol[Kp] - T * wn ** 2 / K) == 0
    assert sp.simplify(sol[Kd] - (2 * zeta * wn * T - 1) / K) == 0
    assert d.verify() >= 3


def test_time_derivative_record_checks_jtimes():
    h, th, uu, ww, q, k1, hd = (ca.SX.sym(n) for n in ("h", "theta", "u", "w", "q", "k1", "h_d"))
    X = ca.vertcat(h, th, uu, ww)
    f = ca.vertcat(uu * th - ww, q, 0, ca.SX.sym("w_dot"))
    d = Derivation("2c")
    _, ds = time_derivative(-k1 * (h - hd) - uu * th, X, f, record=d, name="alpha1")
    S = {n: sp.Symbol(n) for n in ("k1", "u", "theta", "w", "q")}
    assert sp.expand(ds - (-S["k1"] * (S["u"] * S["theta"] - S["w"]) - S["u"] * S["q"])) == 0
    assert d.verify() == 3 and d.unchecked() == []   # alpha, f against CasADi; the derivative


def test_c2d_record_first_order():
    """ẋ = −a x + u: Φ = e^{−ah}, Γ = (1 − e^{−ah})/a; Q_d = q (1 − e^{−2ah})/(2a)."""
    aa, h, q = 0.7, 0.3, 2.0
    d = Derivation("c2d")
    c2d(StateSpace([[-aa]], [[1.0]]), h, Qc=[[q]], record=d)
    phi = next(st for st in d.steps if "block exponential" in st.statement)
    gam = next(st for st in d.steps if st.statement.startswith("Gamma"))
    assert np.asarray(phi.value)[0][0] == pytest.approx(math.exp(-aa * h))
    assert np.asarray(gam.value)[0][0] == pytest.approx((1 - math.exp(-aa * h)) / aa)
    Qd = next(st for st in d.steps if st.statement.startswith("Van Loan")).value
    assert np.asarray(Qd)[0][0] == pytest.approx(q * (1 - math.exp(-2 * aa * h)) / (2 * aa))
    assert d.verify() >= 4 and d.unchecked() == []   # series and Lyapunov identity checks
    phi.value = np.array([[math.exp(-aa * h) * 1.001]])   # a wrong Phi: the series refuses it
    with pytest.raises(DerivationError, match="step 1"):
        d.verify()


def test_certificate_record():
    d = Derivation("lyap")
    A = np.array([[-1.0, 1.0], [-1.0, -2.0]])
    cert = lyapunov_certificate(A, rate=0.5, record=d)
    worst = next(st.value for st in d.steps if st.statement.startswith("Its largest eigenvalue"))
    assert worst <= 1e-9
    # P normalised: its smallest eigenvalue (the Rayleigh quotient the last step checks) is 1
    assert d.steps[-1].value == pytest.approx(1.0)
    assert np.linalg.eigvalsh(cert.P).min() == pytest.approx(1.0)
    assert d.verify() >= 3 and d.unchecked() == []


# ------------------------------------------------------------------ renderers
def _record():
    d = Derivation("x1", "a test", {"a": 2.0})
    d.add("start", sp.Eq(y, sp.sin(x) ** 2 + sp.cos(x) ** 2), "definition")
    d.add("simplify", sp.Eq(y, 1), "Pythagoras", follows="simplify", value=1.0)
    d.add("a matrix", sp.Eq(sp.MatrixSymbol("M", 2, 2), sp.Matrix([[1, a], [0, 1]]),
                            evaluate=False), "text with _ and % and {braces}")
    d.answer = {"y": 1.0}
    return d


def _balanced(tex):
    depth = 0
    for i, c in enumerate(tex):
        if c == "{" and (i == 0 or tex[i - 1] != "\\"):
            depth += 1
        elif c == "}" and (i == 0 or tex[i - 1] != "\\"):
            depth -= 1
        if depth < 0:
            return False
    return depth == 0 and tex.count(r"\begin{") == tex.count(r"\end{") \
        and tex.count(r"\left") == tex.count(r"\right")


def test_renderers():
    d = _record()
    md = d.to_markdown()
    assert md.count("$$") == 2 * 3 and "Pythagoras" in md
    tex = d.to_latex()
    assert _balanced(tex) and r"\begin{enumerate}" in tex and r"\_" in tex
    assert d._repr_latex_().startswith("$$") and _balanced(d._repr_latex_())
    assert d._repr_markdown_() == md
    j = json.loads(json.dumps(d.to_json()))
    assert list(j) == ["question", "title", "params", "steps", "answer"]
    assert all(list(s) == ["statement", "latex", "justification", "value"] for s in j["steps"])
    assert j["steps"][1]["latex"] == "y = 1"


def test_latex_parses_back():
    """Each step's LaTeX parses back with SymPy's LaTeX parser (lark) to the same expression."""
    from sympy.parsing.latex import parse_latex

    d = Derivation("p")
    T, K, wn, zeta, delta = sp.symbols("T K omega_n zeta delta")
    for e in (T * wn ** 2 / K, (2 * T * wn * zeta - 1) / K, K * delta, sp.sqrt(T + K) / 2):
        d.add("e", sp.Eq(y, e))
    for st in d.steps:
        back = parse_latex(st.latex.split(" = ", 1)[1], backend="lark")
        names = {s.name.replace("{", "").replace("}", ""): s for s in back.free_symbols}
        back = back.subs({s: sp.Symbol(n) for n, s in names.items()})
        assert sp.simplify(back - st.equation.rhs) == 0, st.latex


def test_checking_linearisation_record_cross_track():
    """ẏ_e = U sin(ψ − χ_p), ψ̇ = r, ṙ = (Kδ − r)/T at 0: A = [[0, U, 0], [0, 0, 1], [0, 0, −1/T]],
    B = [0, 0, K/T] (the exam's 1c, by hand)."""
    from gnc_sym.checking import linearisation
    from gnc_sym.models import ship

    m = ship.cross_track()
    d = Derivation("1c")
    linearisation(m, [0, 0, 0], [0], p={"T": 20.0, "K": 0.2, "U": 4.0}, record=d)
    at = {st.statement.split(" at ")[0]: st.value for st in d.steps
          if st.statement.endswith("at the operating point")}
    assert at == pytest.approx({"A[y_e, psi]": 4.0, "A[psi, r]": 1.0, "A[r, r]": -1 / 20,
                                "B[r, delta]": 0.2 / 20})
    assert d.verify() >= 4


def test_model_step_is_checked_against_the_casadi_expression():
    import casadi as ca
    import sympy as sp

    from gnc_sym.derivation import Derivation, DerivationError

    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    X, Y = sp.symbols("x y")
    d = Derivation("t")
    d.add("read off", sp.Eq(sp.Symbol("f"), sp.sin(X) * Y + X ** 2), follows="model",
          model=ca.sin(x) * y + x ** 2)
    assert d.verify() == 1 and d.unchecked() == []
    d.steps[0].equation = sp.Eq(sp.Symbol("f"), sp.cos(X) * Y + X ** 2)   # misread
    with pytest.raises(DerivationError, match="step 1"):
        d.verify()
    d = Derivation("t")   # a vector expression
    d.add("v", sp.Eq(sp.MatrixSymbol("v", 2, 1), sp.Matrix([X * Y, X - Y]), evaluate=False),
          follows="model", model=ca.vertcat(x * y, x - y))
    assert d.verify() == 1


def test_free_symbols_step_and_the_unchecked_and_prose_lists():
    import sympy as sp

    from gnc_sym.derivation import Derivation, DerivationError

    a, b, k, h = sp.symbols("a b k h")
    d = Derivation("t")
    d.add("a law", sp.Eq(sp.Symbol("u"), -k * (a - h) + b))
    d.add("the signals it reads", sp.Eq(sp.Symbol("s"), sp.FiniteSet(a, h), evaluate=False),
          follows="free_symbols", among=["a", "h", "c"])
    d.add("a sensor list", None, value=["GNSS"], prose=True)
    assert d.verify() == 1
    assert [st.statement for st in d.unchecked()] == ["a law"]
    assert [st.statement for st in d.prose()] == ["a sensor list"]
    d.steps[1].equation = sp.Eq(sp.Symbol("s"), sp.FiniteSet(a), evaluate=False)  # h forgotten
    with pytest.raises(DerivationError, match="step 2"):
        d.verify()


def test_coefficient_matching_check():
    """follows="coefficients": the equations must be the coefficients of equal powers of s of the
    referenced polynomial and the one just before; a wrong coefficient is refused."""
    s, a1, a0, w = sp.symbols("s a1 a0 w")
    d = Derivation("coef")
    p = sp.Function("p")(s)
    cl = d.add("closed", sp.Eq(p, s ** 2 + a1 * s + a0))
    d.add("desired", sp.Eq(p, s ** 2 + 2 * w * s + w ** 2))
    d.add("equate", (sp.Eq(a1, 2 * w), sp.Eq(a0, w ** 2)), follows="coefficients", ref=cl,
          among=(s,))
    assert d.verify() == 1
    d.steps[-1].equation = (sp.Eq(a1, w ** 2), sp.Eq(a0, 2 * w))   # powers swapped
    with pytest.raises(DerivationError, match="step 3"):
        d.verify()


def test_a_value_that_cannot_be_evaluated_is_reported_not_passed():
    """A step whose right-hand side fails to evaluate (numpy's printer has no trace of a
    MatrixSymbol) is a DerivationError naming the step, never a silent pass; a MatrixSymbol
    whose name is no Python name ('O^T O') evaluates; a step whose symbols have no value counts
    as unchecked."""
    d = Derivation("t")
    M = sp.MatrixSymbol("O^T O", 2, 2)
    d.set_values({M: sp.Matrix([[2.0, 0.0], [0.0, 3.0]])})
    d.add("the Gram trace", sp.Eq(sp.Symbol("t"), sp.Trace(M), evaluate=False), value=5.0)
    with pytest.raises(DerivationError, match=r"step 1 \('the Gram trace'\).*cannot be evaluated"):
        d.verify()
    u = sp.MatrixSymbol("u", 2, 1)   # u^T G u at u = (1, 1): 2 + 3 = 5, by hand
    for name in ("G", "O^T O"):
        G = sp.MatrixSymbol(name, 2, 2)
        d.steps[0].equation = sp.Eq(sp.Symbol("t"), (u.T * G * u)[0, 0])
        d.steps[0].values = {G: sp.Matrix([[2.0, 0.0], [0.0, 3.0]]), u: sp.Matrix([1.0, 1.0])}
        assert d.verify() == 1 and d.unchecked() == []
        d.steps[0].value = 6.0
        with pytest.raises(DerivationError, match="step 1"):
            d.verify()
        d.steps[0].value = 5.0
    d.steps[0].values = {}           # no value for G: nothing checked, so the step is unchecked
    d.verify()
    assert [st.statement for st in d.unchecked()] == ["the Gram trace"]


def test_matrix_symbol_steps_simplify_and_substitute():
    """Steps of MatrixSymbols: A (B + C) - A B = A C holds (simplify and points); A B = B A
    does not (non-commuting), and a substitution of a MatrixSymbol is applied."""
    A, B, C = (sp.MatrixSymbol(k, 2, 2) for k in "ABC")
    x, y = sp.MatrixSymbol("x_k+1", 2, 1), sp.MatrixSymbol("y", 2, 1)
    for how in ("simplify", "points"):
        d = Derivation("m")
        d.add("start", sp.Eq(y, A * (B + C) * x - A * B * x, evaluate=False))
        d.add("collected", sp.Eq(y, A * C * x, evaluate=False), follows=how)
        assert d.verify() == 1
        d.steps[1].equation = sp.Eq(y, C * A * x, evaluate=False)
        with pytest.raises(DerivationError, match="step 2"):
            d.verify()
    d = Derivation("s")
    d.add("start", sp.Eq(y, A * x, evaluate=False))
    d.add("x = B y", sp.Eq(y, A * B * y, evaluate=False), follows="substitution", subs={x: B * y})
    assert d.verify() == 1
    d.steps[1].subs = {x: C * y}
    with pytest.raises(DerivationError, match="step 2"):
        d.verify()
