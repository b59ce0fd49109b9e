"""gnc_sym.derivation, the record's verification (issue 24, mutation score).

A wrong step that ``verify`` lets through is the failure each test guards: every ``follows``
mode gets a right step (it verifies) and a near miss (it is refused, naming the step), the
tolerances are probed at their boundary, and the Kalman error record is checked against the
scalar Riccati equation solved by hand.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from gnc_sym.derivation import (Derivation, DerivationError, Step, eq, lhs, matrix_eq,
                                record_kalman_error, record_step, rhs)
from gnc_sym import derivation as dv

x, y, z, a, b, c, s = sp.symbols("x y z a b c s")


def Eq(left, right):
    """An unevaluated equation (a Matrix or a set on the right stays as it is)."""
    return sp.Eq(left, right, evaluate=False)


def two(prev, new, **kw):
    d = Derivation("t")
    d.add("previous", prev)
    d.add("new", new, **kw)
    return d


def refused(d, step):
    with pytest.raises(DerivationError, match=f"step {step} "):
        d.verify()


# ------------------------------------------------------------------------------------------------
# each mode: right and a near miss
# ------------------------------------------------------------------------------------------------

def test_simplify_and_substitution_of_systems_pair_the_equations_in_order():
    prev = (Eq(y, 2 * a + a), Eq(z, b * b))
    d = two(prev, (Eq(y, 3 * a), Eq(z, b ** 2)), follows="simplify")
    assert d.verify() == 1 and d.steps[1].checks == 1
    refused(two(prev, (Eq(y, b ** 2), Eq(z, 3 * a)), follows="simplify"), 2)
    refused(two(prev, (Eq(y, 3 * a), Eq(z, b ** 2 + 1)), follows="simplify"), 2)
    refused(two(prev, (Eq(y, 3 * a),), follows="simplify"), 2)                 # 1 follows 2
    d = two(prev, (Eq(y, 6), Eq(z, b ** 2)), follows="substitution", subs={"a": 2})
    assert d.verify() == 1
    refused(two(prev, (Eq(y, 6), Eq(z, 4)), follows="substitution", subs={"a": 2}), 2)
    # a substitution given by the Symbol itself, and one by a name not in the expression
    assert two(Eq(y, a * x), Eq(y, 5 * x), follows="substitution", subs={a: 5}).verify()
    refused(two(Eq(y, a * x), Eq(y, 5 * x), follows="substitution", subs={"q": 5}), 2)


def test_a_step_that_follows_needs_an_equation_and_a_previous_one():
    for how in ("simplify", "substitution", "points", "numeric", "derivative", "series", "solve",
                "free_symbols"):
        d = Derivation("t")
        d.add("first", Eq(y, x), follows=how, subs={x: 1} if how == "derivative" else None)
        with pytest.raises(DerivationError, match="step 1 .*no previous equation"):
            d.verify()
        d = Derivation("t")
        d.add("definition", None, value=1.0)
        d.add("second", Eq(y, x), follows=how, subs={x: 1} if how == "derivative" else None)
        with pytest.raises(DerivationError, match="step 2 .*no previous equation"):
            d.verify()
        d = two(Eq(y, x), None, follows=how)
        with pytest.raises(DerivationError, match="step 2 .*has no equation"):
            d.verify()
    with pytest.raises(ValueError, match="follows must be one of"):
        Step("x", Eq(y, x), follows="guess")
    with pytest.raises(ValueError, match="needs model="):
        Step("x", Eq(y, x), follows="model")


def test_ref_checks_against_the_referenced_step_and_then_goes_on_from_this_one():
    d = Derivation("t")
    first = d.add("first", Eq(y, (x + 1) ** 2))
    d.add("unrelated", Eq(z, a))
    d.add("expanded", Eq(y, x ** 2 + 2 * x + 1), follows="simplify", ref=first)
    d.add("again", Eq(y, (x + 1) * (x + 1)), follows="simplify")   # after "expanded"
    assert d.verify() == 2
    d = Derivation("t")
    first = d.add("first", Eq(y, (x + 1) ** 2))
    d.add("unrelated", Eq(z, a))
    d.add("expanded", Eq(y, a), follows="simplify", ref=first)
    refused(d, 3)


def test_numeric_mode_tolerance_is_relative_1e_6_to_the_larger_side():
    def d_num(new, prev=Eq(y, a * b), vals={"a": 1000.0, "b": 2.0}, subs=None):
        d = Derivation("t").set_values(vals)
        d.add("symbolic", prev)
        d.add("numbers", Eq(y, new), follows="numeric", subs=subs)
        return d

    assert d_num(2000.0).verify() == 1
    assert d_num(2000.0 + 1.9e-3).verify() == 1        # within 1e-6 * 2000.0019 + 1e-12
    refused(d_num(2000.0 + 2.1e-3), 2)
    refused(d_num(2000.0 - 2.1e-3), 2)
    small = {"a": 1e-3, "b": 1e-3}                       # value 1e-6: relative to 1e-6 itself
    assert d_num(1e-6 * (1 + 5e-7), vals=small).verify() == 1
    refused(d_num(1e-6 * (1 + 5e-6), vals=small), 2)
    refused(d_num(1.9e-6, vals=small), 2)                # was passed by an absolute 1e-6
    tiny = {"a": 1e-5, "b": 1e-3}                        # 1e-8 written as 2e-8: refused
    refused(d_num(2e-8, vals=tiny), 2)
    assert d_num(4.0, subs={"b": 2.0}, vals={"a": 2.0}).verify() == 1   # subs then the values
    refused(d_num(4.0, subs={"b": 3.0}, vals={"a": 2.0}), 2)
    with pytest.raises(DerivationError, match="step 2 .*not numeric at the parameters"):
        d_num(4.0, vals={"a": 2.0}).verify()              # b has no value


def test_close_by_hand():
    assert dv._close([1.0, 2.0], [1.0, 2.0 + 2e-6])           # scale max(|a|, |b|) = 2.000002
    assert not dv._close([1.0, 2.0], [1.0, 2.0 + 2.1e-6 * 2])
    assert dv._close([0.0, 0.0], [9e-7, 0.0])                 # a residual: zero to 1e-6 absolute
    assert not dv._close([0.0], [1.1e-6])
    assert not dv._close([1e-8], [2e-8])                      # small values stay relative
    assert dv._close([1e-8], [1e-8 * (1 + 9e-7)])
    assert dv._close([1.0, 1e-17], [1.0, 0.0])                # an entry judged by the matrix
    assert not dv._close([float("nan")], [float("nan")])
    assert dv._close(5.0, 5.000004, rtol=1e-6) and not dv._close(5.0, 5.00001, rtol=1e-6)
    assert dv._close(0.0, 1e-9, rtol=0.0, atol=1e-9) and not dv._close(0.0, 2e-9, rtol=0, atol=1e-9)
    assert dv._close([[1, 2]], [1, 2]) and not dv._close([1, 2], [1, 2, 3])
    assert dv._close(1j, 1j) and not dv._close(1j, -1j)


def test_same_without_symbols_is_relative_to_the_new_side():
    assert dv._same(sp.Float(1000.0) + sp.Float(5e-7), sp.Float(1000.0), "simplify")
    assert not dv._same(sp.Float(1000.0) + sp.Float(2e-6), sp.Float(1000.0), "simplify")
    assert not dv._same(sp.Float(1e-3), sp.Float(0.0), "simplify", tol=1e-9)
    assert dv._same(sp.Float(1e-10), sp.Float(0.0), "simplify", tol=1e-9)
    assert not dv._same(sp.Matrix([1, 2]), sp.Matrix([[1, 2]]), "simplify")
    assert not dv._same(sp.Matrix([1, 2]), 1, "simplify")
    assert dv._same(sp.Matrix([x + x, 1]), sp.Matrix([2 * x, 1]), "simplify")
    assert not dv._same(sp.Matrix([x + x, 1]), sp.Matrix([2 * x, 2]), "simplify")


def test_points_mode_refuses_a_tiny_relative_difference():
    # exp(log(1 + x^2)) against 1 + x^2 (1 + 1e-6): the points see the relative gap 1e-6 > 1e-9
    refused(two(Eq(y, sp.exp(sp.log(x ** 2 + 1))), Eq(y, (x ** 2 + 1) * (1 + 1e-6)),
                follows="points"), 2)
    assert two(Eq(y, sp.exp(sp.log(x ** 2 + 1))), Eq(y, x ** 2 + 1),
               follows="points").verify() == 1


def test_solve_mode_every_equation_must_hold_at_the_solution():
    prev = (Eq(a + b, 3), Eq(a - b, 1))
    assert two(prev, (Eq(a, 2), Eq(b, 1)), follows="solve").verify() == 1
    refused(two(prev, (Eq(a, 1), Eq(b, 2)), follows="solve"), 2)      # a + b holds only
    refused(two(prev, (Eq(a, 3), Eq(b, 0)), follows="solve"), 2)      # a + b holds only
    # an expression (no left side) means "= 0"
    assert two(a ** 2 - 4, Eq(a, 2), follows="solve").verify() == 1
    assert two(a ** 2 - 4, Eq(a, -2), follows="solve").verify() == 1
    refused(two(a ** 2 - 4, Eq(a, 4), follows="solve"), 2)
    with pytest.raises(DerivationError, match="symbol = value"):
        two(a ** 2 - 4, a - 2, follows="solve").verify()


def test_series_mode_order_and_small_variables():
    prev = Eq(y, sp.cos(x) * a)
    assert two(prev, Eq(y, a), follows="series", small=[x]).verify() == 1      # order 1
    refused(two(prev, Eq(y, a), follows="series", small=[x], order=2), 2)       # -a x^2 / 2
    assert two(prev, Eq(y, a - a * x ** 2 / 2), follows="series", small=[x],
               order=3).verify() == 1
    refused(two(prev, Eq(y, a - a * x ** 2 / 3), follows="series", small=[x], order=2), 2)
    refused(two(prev, Eq(y, a + x), follows="series", small=[x]), 2)
    refused(two(Eq(y, sp.sin(x)), Eq(y, 0), follows="series", small=[x]), 2)
    # small given by name; a variable not declared small is not expanded
    assert two(Eq(y, sp.sin(x) * b), Eq(y, x * b), follows="series",
               small=["x"]).verify() == 1
    refused(two(Eq(y, sp.sin(x) * sp.sin(b)), Eq(y, x * b), follows="series",
                small=["x"]), 2)
    # matrices entry by entry
    assert two(Eq(y, sp.Matrix([sp.sin(x), sp.cos(x)])), Eq(y, sp.Matrix([x, 1])),
               follows="series", small=[x]).verify() == 1
    refused(two(Eq(y, sp.Matrix([sp.sin(x), sp.cos(x)])), Eq(y, sp.Matrix([x, 0])),
                follows="series", small=[x]), 2)


def test_derivative_mode_sums_every_state():
    prev = Eq(y, x ** 2 + x * z)
    flow = {x: z, z: -x}          # d/dt = 2 x z + z^2 - x^2
    assert two(prev, Eq(y, 2 * x * z + z ** 2 - x ** 2), follows="derivative",
               subs=flow).verify() == 1
    refused(two(prev, Eq(y, 2 * x * z + z ** 2), follows="derivative", subs=flow), 2)
    refused(two(prev, Eq(y, z ** 2 - x ** 2), follows="derivative", subs=flow), 2)
    refused(two(prev, Eq(y, -(2 * x * z + z ** 2 - x ** 2)), follows="derivative",
                subs=flow), 2)
    # three states, and a matrix
    prev = Eq(y, sp.Matrix([x * y * z, x + z]))
    flow = {x: 1, y: 2, z: 3}
    want = sp.Matrix([y * z + 2 * x * z + 3 * x * y, 4])
    assert two(prev, Eq(y, want), follows="derivative", subs=flow).verify() == 1
    refused(two(prev, Eq(y, want + sp.Matrix([0, 1])), follows="derivative", subs=flow), 2)


def test_identity_mode():
    d = Derivation("t")
    d.add("id", (Eq(sp.sin(2 * x), 2 * sp.sin(x) * sp.cos(x)), Eq(a * (b + c), a * b + a * c)),
          follows="identity")
    assert d.verify() == 1
    d = Derivation("t")
    d.add("id", (Eq(sp.sin(2 * x), 2 * sp.sin(x) * sp.cos(x)), Eq(a * (b + c), a * b + c)),
          follows="identity")
    refused(d, 1)
    d = Derivation("t")
    d.add("id", sp.sin(x) - sp.sin(x), follows="identity")
    with pytest.raises(DerivationError, match="two sides"):
        d.verify()


def test_free_symbols_mode_with_and_without_among():
    prev = Eq(y, a * x + b)
    assert two(prev, Eq(z, sp.FiniteSet(a, b, x)), follows="free_symbols").verify() == 1
    refused(two(prev, Eq(z, sp.FiniteSet(a, b)), follows="free_symbols"), 2)
    refused(two(prev, Eq(z, sp.FiniteSet(a, b, x, c)), follows="free_symbols"), 2)
    assert two(prev, Eq(z, sp.FiniteSet(x)), follows="free_symbols",
               among=["x", "c"]).verify() == 1
    assert two(prev, Eq(z, sp.S.EmptySet), follows="free_symbols",
               among=[c]).verify() == 1
    refused(two(prev, Eq(z, sp.S.EmptySet), follows="free_symbols", among=[x]), 2)
    refused(two(prev, Eq(z, x), follows="free_symbols", among=[x]), 2)     # not a set
    # a system: the symbols of every equation
    assert two((Eq(y, a), Eq(z, b)), Eq(z, sp.FiniteSet(a, b)),
               follows="free_symbols").verify() == 1


def test_coefficients_mode_powers_in_order():
    p = sp.Function("p")(s)

    def rec(eqs, among=(s,)):
        d = Derivation("c")
        cl = d.add("closed", Eq(p, s ** 3 + a * s ** 2 + b * s + c))
        d.add("desired", Eq(p, s ** 3 + 3 * s ** 2 + 3 * s + 1))
        d.add("match", eqs, follows="coefficients", ref=cl, among=among)
        return d

    assert rec((Eq(a, 3), Eq(b, 3), Eq(c, 1))).verify() == 1
    assert rec((Eq(a - 3, 0), Eq(b, 3), Eq(c - 1, 0))).verify() == 1
    refused(rec((Eq(a, 3), Eq(b, 3), Eq(c, 3))), 3)
    refused(rec((Eq(a, 1), Eq(b, 3), Eq(c, 3))), 3)
    refused(rec((Eq(c, 1), Eq(b, 3), Eq(a, 3))), 3)
    refused(rec((Eq(a, 3), Eq(b, 3))), 3)
    with pytest.raises(DerivationError, match="needs ref=, the step before and among"):
        rec((Eq(a, 3), Eq(b, 3), Eq(c, 1)), among=()).verify()
    with pytest.raises(DerivationError, match="needs ref="):
        rec((Eq(a, 3), Eq(b, 3), Eq(c, 1)), among=(s, a)).verify()
    d = Derivation("c")
    d.add("match", (Eq(a, 3),), follows="coefficients", ref=Step("x", p), among=(s,))
    with pytest.raises(DerivationError, match="needs ref="):
        d.verify()


def test_model_mode_against_casadi_at_points():
    X, Y = ca.SX.sym("X"), ca.SX.sym("Y")
    Xs, Ys = sp.symbols("X Y")
    ok = two(Eq(y, 0), Eq(y, Xs * Ys ** 2), follows="model", model=X * Y ** 2)
    assert ok.verify() == 1
    refused(two(Eq(y, 0), Eq(y, Xs * Ys ** 2 * (1 + 1e-6)), follows="model",
                model=X * Y ** 2), 2)
    refused(two(Eq(y, 0), Eq(y, Xs * Ys ** 2 + sp.Symbol("Z")), follows="model",
                model=X * Y ** 2), 2)             # a symbol the model does not have
    refused(two(Eq(y, 0), Eq(y, sp.Matrix([Xs, Ys])), follows="model",
                model=ca.vertcat(X, Y, X)), 2)     # sizes differ
    refused(two(Eq(y, 0), Eq(y, Xs), follows="model", model=X + 0 * Y + Y ** 3), 2)
    # the model's symbols not in the expression: must not matter where the model does not
    # depend on them, and a constant term is checked
    assert two(Eq(y, 0), Eq(y, Xs + 2), follows="model", model=X + 2).verify() == 1
    refused(two(Eq(y, 0), Eq(y, Xs + 2), follows="model", model=X - 2), 2)
    # the points are away from zero and of both signs: |X| differs from X at some point
    refused(two(Eq(y, 0), Eq(y, Xs), follows="model", model=ca.fabs(X)), 2)
    refused(two(Eq(y, 0), Eq(y, Xs), follows="model", model=ca.fmax(X, -X)), 2)
    refused(two(Eq(y, 0), Eq(y, sp.Abs(Xs)), follows="model", model=X), 2)
    # a tuple: its first equation
    d = Derivation("t")
    d.add("m", (Eq(y, Xs * 2), Eq(z, 0)), follows="model", model=2 * X)
    assert d.verify() == 1


# ------------------------------------------------------------------------------------------------
# values beside a symbolic equation
# ------------------------------------------------------------------------------------------------

def test_values_are_checked_at_the_values_in_force_when_the_step_was_written():
    d = Derivation("v").set_values({"a": 2.0, "b": 3.0})
    d.add("sum", Eq(y, a + b), value=5.0)
    d.add("difference", Eq(y, a - b), value=-1.0)
    d.add("vector", Eq(y, sp.Matrix([a, a * b])), value=[2.0, 6.0])
    d.add("matrix", Eq(y, sp.Matrix([[a, 0], [0, b]])), value=np.diag([2.0, 3.0]))
    d.set_values({"a": 10.0})
    d.add("later", Eq(y, a + b), value=13.0)
    assert d.verify() == 5 and d.unchecked() == []
    for i, bad in [(0, 5.00001), (1, 1.0), (2, [2.0, 6.1]), (3, np.diag([3.0, 2.0])),
                   (4, 5.0)]:
        good = d.steps[i].value
        d.steps[i].value = bad
        refused(d, i + 1)
        d.steps[i].value = good
    d.steps[2].value = [2.0, 6.0, 0.0]
    with pytest.raises(DerivationError, match="its value has 3 entries, its equation 2"):
        d.verify()


def test_complex_values_as_pairs_and_values_not_checked():
    lam = sp.Symbol("lam")
    d = Derivation("v").set_values({"lam": 1 + 2j})
    d.add("roots", Eq(y, sp.Matrix([lam, sp.conjugate(lam)])), value=[[1.0, 2.0], [1.0, -2.0]])
    assert d.verify() == 1
    d.steps[0].value = [[1.0, 2.0], [1.0, 2.0]]
    refused(d, 1)
    # nothing to check: a number equation, a string, a dict, a tuple equation, a free symbol
    d = Derivation("v").set_values({"a": 1.0})
    d.add("number", Eq(y, 3), value=4.0)
    d.add("text", Eq(y, a), value="one")
    d.add("dict", Eq(y, a), value={"a": 1})
    d.add("bool", Eq(y, a), value=True)
    d.add("system", (Eq(y, a), Eq(z, a)), value=[5.0, 5.0])
    d.add("no value for b", Eq(y, a + b), value=7.0)
    assert d.verify() == 0
    assert len(d.unchecked()) == 6


def test_values_looked_up_by_name_and_extend_merges():
    a_pos = sp.Symbol("a", positive=True)        # another Symbol of the same name
    d = Derivation("v").set_values({sp.Symbol("a"): 4.0})
    d.add("root", Eq(y, sp.sqrt(a_pos)), value=2.0)
    assert d.verify() == 1
    d.steps[0].value = 4.0
    refused(d, 1)
    e = Derivation("w").set_values({"b": 3.0})
    e.add("b squared", Eq(y, b ** 2), value=9.0)
    d.steps[0].value = 2.0
    d.extend(e)
    assert len(d) == 2 and [st.statement for st in d] == ["root", "b squared"]
    assert d.values[sp.Symbol("b")] == 3.0 and d.verify() == 2
    assert d.steps[1].values[sp.Symbol("a")] == 4.0


def test_unchecked_runs_verify_and_prose_is_listed_apart():
    d = Derivation("u")
    d.add("definition", Eq(y, x ** 2))
    d.add("follows", Eq(y, x * x), follows="simplify")
    d.add("words", None, prose=True)
    assert [st.statement for st in d.unchecked()] == ["definition"]
    assert [st.statement for st in d.prose()] == ["words"]
    assert [st.checks for st in d.steps] == [0, 1, 0]


# ------------------------------------------------------------------------------------------------
# small public helpers
# ------------------------------------------------------------------------------------------------

def test_equation_helpers():
    e = eq("y", [1, 2])
    assert lhs(e) == sp.Symbol("y") and rhs(e) == (1, 2)
    assert lhs(x + 1) is None and rhs(x + 1) == x + 1
    m = matrix_eq("M", np.eye(2))
    assert m.lhs.shape == (2, 2) and m.rhs - sp.eye(2) == sp.zeros(2, 2)
    assert record_step(None, "nothing") is None
    d = Derivation("r")
    st = record_step(d, "one", Eq(y, 1))
    assert d.steps == [st] and repr(d) == "Derivation('r', 1 steps)"
    assert Step("s", np.array([[1, 2]])).equation == sp.Matrix([[1, 2]])
    assert Step("s", ca.SX.sym("q") * 2).equation == 2 * sp.Symbol("q")


def test_markdown_values_and_parameters():
    d = Derivation("q", "title", {"a": 1.23456789, "n": 3})
    d.add("v", Eq(y, 1), value=1.23456789)
    d.add("m", Eq(y, 2), value=[[1.23456, 2.0], [3, 4]])
    d.add("long", Eq(y, 3), value=list(range(200)))
    md = d.to_markdown()
    assert "`a` = 1.23457, `n` = 3" in md
    assert "(value: `1.23457`)" in md and "(value: `[[1.235, 2], [3, 4]]`)" in md
    long = next(line for line in md.splitlines() if "value: `[0, 1" in line)
    assert long.endswith(" …`)") and len(long) < 270
    assert "$$ y = 1 $$" in md
    tex = d.to_latex()
    assert r"\textbf{q: title}" in tex and r"(value: \texttt{1.23457})" in tex


# ------------------------------------------------------------------------------------------------
# the Kalman error record, scalar, by hand
# ------------------------------------------------------------------------------------------------

def test_kalman_error_record_scalar_riccati_by_hand():
    """x_{k+1} = φ x_k + w, z = x + v: the a-priori P solves
    P = φ² P R / (P + R) + Q, i.e. P² + (R − φ² R − Q) P − Q R = 0; K = P / (P + R),
    A_e = (1 − K) φ, X = 1 / (1 − A_e²)."""
    phi, Q, R = 0.9, 0.5, 2.0
    bq = R - phi ** 2 * R - Q
    P = (-bq + math.sqrt(bq ** 2 + 4 * Q * R)) / 2
    K = P / (P + R)
    Ae = (1 - K) * phi
    d = Derivation("kf")
    out = record_kalman_error(d, [[phi]], [[1.0]], [[Q]], [[R]], Gam=[[0.3]], seed=2)
    assert out["P"][0, 0] == pytest.approx(P, rel=1e-12)
    assert out["K"][0, 0] == pytest.approx(K, rel=1e-12)
    assert out["A_e"][0, 0] == pytest.approx(Ae, rel=1e-12)
    assert out["spectral_radius"] == pytest.approx(abs(Ae), rel=1e-12)
    assert out["X"][0, 0] == pytest.approx(1 / (1 - Ae ** 2), rel=1e-12)
    assert d.verify() >= 8 and d.unchecked() == []
    # the error after one step at the record's random point, by hand: (1 - K) (phi e + w) - K v
    st = next(st for st in d.steps if st.statement.startswith("The error after the update"))
    rng = np.random.default_rng(2)
    xk, xh, uk, wk, vk = (rng.uniform(-1.0, 1.0, 1) for _ in range(5))
    want = (1 - K) * (phi * (xk - xh) + wk) - K * vk
    assert np.asarray(st.value).ravel() == pytest.approx(want, rel=1e-9)
    # the eigenvalue step: (p(lambda_max), |lambda_max|) = (0, rho)
    ev = next(st for st in d.steps if st.statement.startswith("Its spectral radius"))
    assert ev.value == [0.0, pytest.approx(abs(Ae), rel=1e-12)]
    # a wrong gain in the record is refused
    kst = next(i for i, st in enumerate(d.steps) if st.statement == "The Kalman gain")
    d.steps[kst].value = np.array([[K * 1.001]])
    refused(d, kst + 1)


def test_kalman_error_record_full_R_and_no_input():
    """Two outputs with a full R: the batch update; no input Γ."""
    Phi = np.array([[1.0, 0.1], [0.0, 0.95]])
    H = np.eye(2)
    Qd = np.diag([0.01, 0.02])
    Rd = np.array([[0.5, 0.1], [0.1, 0.4]])
    d = Derivation("kf2")
    out = record_kalman_error(d, Phi, H, Qd, Rd)
    P, K = out["P"], out["K"]
    # the Riccati residual and the gain, by numpy
    res = Phi @ P @ Phi.T - Phi @ P @ H.T @ np.linalg.inv(H @ P @ H.T + Rd) @ H @ P @ Phi.T + Qd - P
    assert np.abs(res).max() < 1e-10
    np.testing.assert_allclose(K, P @ H.T @ np.linalg.inv(H @ P @ H.T + Rd), rtol=1e-12)
    np.testing.assert_allclose(out["A_e"], (np.eye(2) - K @ H) @ Phi, rtol=1e-12)
    assert d.verify() >= 8 and d.unchecked() == []
    assert any("batch update by numpy" in st.justification for st in d.steps)


# ------------------------------------------------------------------------------------------------
# records written by the engine: names, a zero matrix, a stiff step
# ------------------------------------------------------------------------------------------------

def test_a_zero_matrix_does_not_follow_from_a_product_of_matrix_symbols():
    A, B = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("B", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)
    for how in ("simplify", "points"):
        refused(two(Eq(M, A * B), Eq(M, sp.ZeroMatrix(2, 2)), follows=how), 2)
        refused(two(Eq(M, sp.ZeroMatrix(2, 2)), Eq(M, A * B), follows=how), 2)
        assert two(Eq(M, A * B - A * B), Eq(M, sp.ZeroMatrix(2, 2)), follows=how).verify() == 1
        assert two(Eq(M, A * (B + A)), Eq(M, A * B + A * A), follows=how).verify() == 1


def test_sympy_failing_to_simplify_falls_back_to_the_random_points(monkeypatch):
    """SymPy raising inside ``simplify`` is no verdict: equal expressions (matrix expressions
    and scalars) still verify at random points and different ones are still refused."""
    A, B = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("B", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)

    def fails(*args, **kwargs):
        raise RuntimeError("SymPy could not simplify")

    monkeypatch.setattr(sp, "simplify", fails)
    assert two(Eq(M, A * (B + A)), Eq(M, A * B + A * A), follows="simplify").verify() == 1
    refused(two(Eq(M, A * B), Eq(M, B * A), follows="simplify"), 2)      # AB != BA
    assert two(Eq(y, (a + b) ** 2), Eq(y, a ** 2 + 2 * a * b + b ** 2),
               follows="simplify").verify() == 1
    refused(two(Eq(y, (a + b) ** 2), Eq(y, a ** 2 + b ** 2), follows="simplify"), 2)


def test_matrix_points_of_another_size_are_refused_never_accepted(monkeypatch):
    """The random-matrix comparison refuses two sides whose values have different sizes (a
    guard: lambdify gives arrays of the expressions' shapes, so a wrapped ``_lambdify`` that
    drops an entry of one side plays the failure); equal values of one size still verify."""
    A, B = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("B", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)
    right = two(Eq(M, A * (B + A)), Eq(M, A * B + A * A), follows="points")
    assert right.verify() == 1
    real = dv._lambdify

    def short(free, e):
        f = real(free, e)
        if e == A * B + A * A:
            return lambda *args: np.ravel(f(*args))[:3]
        return f

    monkeypatch.setattr(dv, "_lambdify", short)
    refused(two(Eq(M, A * (B + A)), Eq(M, A * B + A * A), follows="points"), 2)


def test_matrix_expressions_are_compared_at_3_to_10_random_draws(monkeypatch):
    """Without simplification (``"points"``) two matrix expressions are compared at
    max(3, min(n_points, 10)) draws of random matrices: 3 for n_points = 1 or 3, 5 for 5, 10
    for the default 30 (each side evaluated once per draw, counted by a spy)."""
    A, B = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("B", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)
    real, calls = dv._lambdify, []

    def counted(free, e):
        f = real(free, e)

        def g(*args):
            calls.append(e)
            return f(*args)
        return g

    monkeypatch.setattr(dv, "_lambdify", counted)
    for n_points, draws in ((1, 3), (3, 3), (4, 4), (5, 5), (30, 10)):
        calls.clear()
        d = two(Eq(M, A * (B + A)), Eq(M, A * B + A * A), follows="points")
        assert d.verify(n_points=n_points) == 1
        assert len(calls) == 2 * draws, n_points


def test_certificate_record_names_each_matrix_of_a_family():
    """P = I certifies rate 1/2 for A_1 = -I and A_2 = [[-1, 1/2], [-1/2, -1]] (by hand:
    A^T + A + I = -I for both, so the largest eigenvalue is -1)."""
    from gnc_sym.derivation import record_certificate

    A1 = -np.eye(2)
    A2 = np.array([[-1.0, 0.5], [-0.5, -1.0]])
    d = Derivation("fam")
    record_certificate(d, [A1, A2], np.eye(2), 0.5)
    lmi = [st for st in d.steps if st.statement.startswith("The decay-rate LMI")]
    assert [st.statement.split(":")[0] for st in lmi] == ["The decay-rate LMI for A_1",
                                                           "The decay-rate LMI for A_2"]
    tops = [st for st in d.steps if st.statement.startswith("Its largest eigenvalue")]
    assert [st.value for st in tops] == [pytest.approx(-1.0), pytest.approx(-1.0)]
    assert [sorted(str(s_) for s_ in st.equation.rhs.free_symbols) for st in tops] == \
        [["N_1", "v_1"], ["N_2", "v_2"]]
    assert d.verify() >= 5 and d.unchecked() == []
    d = Derivation("one")
    record_certificate(d, [A2], np.eye(2), 0.5)
    assert any(st.statement.startswith("The decay-rate LMI for A:") for st in d.steps)
    top = next(st for st in d.steps if st.statement.startswith("Its largest eigenvalue"))
    assert sorted(str(s_) for s_ in top.equation.rhs.free_symbols) == ["N", "v"]
    assert d.verify() >= 3


def test_c2d_record_of_a_stiff_step_verifies():
    """x_dot = -3 x + u over h = 2.5 (a h = 7.5): Phi = e^-7.5, Gamma = (1 - e^-7.5)/3 (by
    hand). A direct series would need about 40 terms: the record scales the step by 2^-2
    (7.5 / 4 = 1.875 < 2) and squares back twice, Phi = Phi(h/4)^4,
    Gamma = (I + Phi(h/2)) (I + Phi(h/4)) Gamma(h/4), so both values are checked (they were
    stated unchecked before), and a wrong one is refused."""
    from gnc_sym.linear import StateSpace, c2d

    d = Derivation("stiff")
    c2d(StateSpace([[-3.0]], [[1.0]]), 2.5, record=d)
    phi, gam = d.steps[0], d.steps[1]
    assert np.asarray(phi.value)[0][0] == pytest.approx(math.exp(-7.5), rel=1e-10)
    assert np.asarray(gam.value)[0][0] == pytest.approx((1 - math.exp(-7.5)) / 3, rel=1e-10)
    assert "squared 2 times" in phi.justification and "2 times" in gam.justification
    assert isinstance(phi.equation.rhs, sp.MatPow) and phi.equation.rhs.exp == 4
    assert d.verify() == 2 and d.unchecked() == []
    for st, good in ((phi, phi.value), (gam, gam.value)):
        st.value = np.asarray(good) * (1 + 1e-4)
        refused(d, d.steps.index(st) + 1)
        st.value = good
    # a step of norm 2 (a = 1, h = 2): scaled once, Phi = Phi(h/2)^2
    d = Derivation("two")
    c2d(StateSpace([[-1.0, 0.0], [0.0, -0.5]], [[1.0], [1.0]]), 2.0, record=d)
    assert d.steps[0].equation.rhs.exp == 2
    np.testing.assert_allclose(np.asarray(d.steps[0].value), np.diag([math.exp(-2), math.exp(-1)]),
                               rtol=1e-12)
    np.testing.assert_allclose(np.ravel(d.steps[1].value),
                               [1 - math.exp(-2), (1 - math.exp(-1)) / 0.5], rtol=1e-12)
    assert d.verify() == 2 and d.unchecked() == []
    # a small step uses the series: x_dot = -0.5 x + u, h = 0.2 (a h = 0.1): 0.1^N / N! <= 1e-16
    # first at N = 11 (0.1^10 / 10! = 2.8e-17 already: N = 10)
    d = Derivation("series")
    c2d(StateSpace([[-0.5]], [[1.0]]), 0.2, record=d)
    n_terms = next(k for k in range(1, 60) if 0.1 ** k / math.factorial(k) <= 1e-16)
    assert f"series to {n_terms} terms" in d.steps[0].justification
    assert d.verify() == 2 and d.unchecked() == []


def _two_state_model():
    from gnc_sym.model import Model

    m = Model("osc")
    p_, q_ = m.state("p"), m.state("q")
    u_ = m.input("u")
    w = m.param("w", 2.0, domain="positive")
    m.set_dynamics(p=q_, q=-w * p_ + 3 * u_)
    m.output("y", p_)
    return m


def test_error_dynamics_record_is_checked_against_the_model():
    """p_dot = q, q_dot = -w p + 3 u, y = p, L = [l1, l2]: e_dot = [[-l1, 1], [-w - l2, 0]] e
    (by hand); the record's e_dot step is checked against f(x) - f(x_hat) - L (h(x) - h(x_hat))."""
    from gnc_sym.estimation import error_dynamics

    m = _two_state_model()
    d = Derivation("obs")
    Ae, dep = error_dynamics(m, [[4.0], [5.0]], record=d)
    assert dep is True
    W = sp.Symbol("w")
    step = next(st for st in d.steps if st.statement == "A_e of the model")
    assert sp.simplify(step.equation.rhs - sp.Matrix([[-4, 1], [-W - 5, 0]])) == sp.zeros(2, 2)
    edot = next(st for st in d.steps if "e_dot = f(x) - f(x_hat)" in st.statement)
    P, Q, Ph, Qh = sp.symbols("p q p_hat q_hat")
    want = sp.Matrix([[-4, 1], [-W - 5, 0]]) * sp.Matrix([P - Ph, Q - Qh])
    assert sp.simplify(edot.equation.rhs - want) == sp.zeros(2, 1)
    free = next(st for st in d.steps if st.follows == "free_symbols")
    assert free.equation.rhs == sp.FiniteSet(W)
    # every step is checked but the definition A_e = A - L C (symbolic here: no value)
    assert d.verify() >= 5
    assert [st.statement for st in d.unchecked()] == ["A_e = A - L C"]
    edot.equation = Eq(edot.equation.lhs, want + sp.Matrix([0, P - Ph]))   # a wrong error law
    refused(d, d.steps.index(edot) + 1)


def test_error_dynamics_record_without_the_model_states_e_dot_as_a_product():
    """Without f, h, x the record states e_dot = (A - L C) e with MatrixSymbols (a 2-state
    A = [[0, 1], [-2, -3]], C = [1, 0], L = [4, 5]: A_e = [[-4, 1], [-7, -3]] by hand)."""
    from gnc_sym.derivation import record_error_dynamics

    A = ca.SX(ca.DM([[0.0, 1.0], [-2.0, -3.0]]))
    C = ca.SX(ca.DM([[1.0, 0.0]]))
    L = np.array([[4.0], [5.0]])
    d = Derivation("obs")
    record_error_dynamics(d, A, C, L, ca.SX(ca.DM([[-4.0, 1.0], [-7.0, -3.0]])), False)
    Am, Cm, Lm = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("C", 1, 2), sp.MatrixSymbol("L", 2, 1)
    edot = d.steps[2]
    assert edot.equation.lhs == sp.MatrixSymbol("e_dot", 2, 1)
    assert edot.equation.rhs == (Am - Lm * Cm) * sp.MatrixSymbol("e", 2, 1)
    ae = next(st for st in d.steps if st.statement == "A_e = A - L C")
    assert np.array(ae.value).tolist() == [[-4.0, 1.0], [-7.0, -3.0]]
    assert d.steps[-1].value is False and d.verify() >= 3


def test_linearisation_record_checks_a_non_square_B_against_the_model():
    """B = [[0], [3]] of p_dot = q, q_dot = -w p + 3 u: each entry step follows the model, so a
    B entry that has the right value but the wrong expression is refused."""
    m = _two_state_model()
    d = Derivation("lin")
    m.linearise({"p": 0.0, "q": 0.0}, record=d)
    b = next(st for st in d.steps if st.statement.startswith("B[q, u]: the derivative"))
    assert b.follows == "model" and b.equation.rhs == 3
    whole = next(st for st in d.steps if st.statement == "The matrix B")
    assert whole.follows == "model"
    c = next(st for st in d.steps if st.statement.startswith("C[y, p]: the derivative"))
    assert c.follows == "model" and c.equation.rhs == 1
    assert d.verify() >= 6 and d.unchecked() == []
    a = next(st for st in d.steps if st.statement.startswith("A[q, p]: the derivative"))
    W = next(s_ for s_ in a.equation.rhs.free_symbols if s_.name == "w")
    assert a.equation.rhs == -W
    a.equation = Eq(a.equation.lhs, -W ** 2 / 2)    # -2 at w = 2 as well, but not the model
    refused(d, d.steps.index(a) + 1)


def test_linearisation_record_of_one_state_one_input_one_output():
    """x_dot = -a x + 2 u, y = x (a = 3): every Jacobian is 1x1, A = -3, B = 2, C = 1, D = 0 (by
    hand). The record was a TypeError for a 1x1 Jacobian (SymPy's view of a 1x1 SX is a
    scalar, which sympy.Matrix does not take)."""
    from gnc_sym.model import Model

    m = Model("first_order")
    xs = m.state("x")
    u = m.input("u")
    a_ = m.param("a", 3.0)
    m.set_dynamics(x=-a_ * xs + 2 * u)
    m.output("y", xs)
    d = Derivation("lin1")
    m.linearise({"x": 0.5}, record=d)
    vals = {st.statement: st.value for st in d.steps if st.statement.endswith("operating point")}
    assert vals == {"A[x, x] at the operating point": -3.0, "B[x, u] at the operating point": 2.0,
                    "C[y, x] at the operating point": 1.0}
    mats = {st.statement: np.asarray(st.value) for st in d.steps
            if st.statement.startswith("The matrix")}
    assert {k: v.tolist() for k, v in mats.items()} == {
        "The matrix A": [[-3.0]], "The matrix B": [[2.0]], "The matrix C": [[1.0]],
        "The matrix D": [[0.0]]}
    assert d.verify() >= 10 and d.unchecked() == []


# ------------------------------------------------------------------------------------------------
# rendering: LaTeX names and escapes, by hand
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, tex", [
    ("x_dot", r"\dot{x}"), ("psi_dot", r"\dot{\psi}"), ("k1_dot", r"\dot{k}_{1}"),
    ("y_e_dot", r"\dot{y}_{e}"), ("y_e_max", r"y_{e}^{\max}"), ("delta_max", r"\delta^{\max}"),
    ("Kp", r"K_{p}"), ("Kd", r"K_{d}"), ("Kpd", r"K_{pd}"), ("Phi", r"\Phi"), ("KP", r"KP"),
    ("Kpdq", r"Kpdq"), ("K1", r"K_{1}"),
])
def test_latex_names_of_symbols(name, tex):
    st = Step("s", Eq(sp.Symbol(name), 1))
    assert st.latex == f"{tex} = 1"


def test_latex_floats_are_shown_with_five_digits_and_text_is_escaped():
    st = Step("s", Eq(y, sp.Float(3.14159265) * x))
    assert st.latex == "y = 3.1416 x"
    assert st.equation.rhs == sp.Float(3.14159265) * x            # the value keeps all digits
    assert Step("s", (Eq(y, 1), Eq(z, 2))).latex == r"y = 1 ,\quad z = 2"
    assert Step("s").latex == "" and Step("s").to_json()["latex"] == ""
    assert dv._tex_text("a_b & 50% $x$ #1 {y} ~ ^ \\") == (
        r"a\_b \& 50\% \$x\$ \#1 \{y\} \textasciitilde{} \^{} \textbackslash{}")
    d = Derivation("1a", "t_x")
    d.add("first & only", Eq(y, 2), "why", value=2.0)
    d.add("no equation", None)
    r = d._repr_latex_()
    assert r == (r"$$\begin{array}{l}\textbf{1a: t\_x} \\ \text{1. first \& only} \\ "
                 r"\quad y = 2 \\ \text{2. no equation}\end{array}$$")
    tex = d.to_latex()
    assert tex.splitlines() == [r"\textbf{1a: t\_x}", r"\begin{enumerate}",
                                r"\item first \& only \[ y = 2 \] \emph{why} (value: \texttt{2})",
                                r"\item no equation", r"\end{enumerate}"]


def test_model_mode_refuses_more_entries_than_the_model_has():
    X = ca.SX.sym("X")
    Xs = sp.Symbol("X")
    refused(two(Eq(y, 0), Eq(y, sp.Matrix([Xs, Xs, Xs])), follows="model", model=X), 2)
    refused(two(Eq(y, 0), Eq(y, Xs), follows="model", model=ca.vertcat(X, X)), 2)


def test_lqr_record_has_only_its_premise_and_the_solver_output_as_prose():
    """Double integrator, Q = I, R = 1: the Riccati solution S = [[sqrt 3, 1], [1, sqrt 3]] and
    K = [1, sqrt 3] (by hand); every step but the cost (the problem posed) and S (scipy's
    numbers, checked by the residual step) is checked."""
    from gnc_sym.design import lqr

    d = Derivation("lqr")
    res = lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), [[1.0]], record=d)
    K = np.asarray(res[0] if isinstance(res, tuple) else getattr(res, "K", res))
    np.testing.assert_allclose(np.ravel(K), [1.0, math.sqrt(3.0)], rtol=1e-9)
    d.verify()
    assert [st.statement for st in d.prose()] == [
        "The cost to minimise along x_dot = A x + B u", "The Riccati solution"]
    assert d.unchecked() == []


def test_value_text_is_cut_after_240_characters():
    d = Derivation("cut")
    assert d._value_text("x" * 240) == "x" * 240
    assert d._value_text("x" * 241) == "x" * 240 + " …"
    assert d._value_text("abc", limit=3) == "abc" and d._value_text("abcd", limit=3) == "abc …"


# ------------------------------------------------------------------------------------------------
# seed-5 survivors: the CasADi comparisons and a value that is no array
# ------------------------------------------------------------------------------------------------

def test_same_as_casadi_tolerance_is_1e_7_of_one_plus_the_model_value():
    """The model 1000 x at x in ±(0.1, 1): |m| >= 100, so the tolerance 1e-7 (1 + |m|) is at
    least 1.01e-5 and at most 1.001e-4: an offset of 1e-6 passes, 2e-4 does not."""
    X = ca.SX.sym("x")
    xs = sp.Symbol("x")
    assert dv.same_as_casadi(1000 * xs, 1000 * X)
    assert dv.same_as_casadi(1000 * xs + sp.Rational(1, 10 ** 6), 1000 * X)
    assert not dv.same_as_casadi(1000 * xs + sp.Rational(2, 10 ** 4), 1000 * X)
    assert not dv.same_as_casadi(1000 * xs + y, 1000 * X)          # y: not a model symbol


def test_agrees_to_first_order_of_a_small_angle():
    """U sin(phi) is U phi to first order in phi (the error U phi^3 / 6 is O(eps^3)); U phi^2
    and 2 U phi are not; cos(phi) is 1 to first order, with v fixed at 0 by ``at``."""
    phi, U_ = ca.SX.sym("phi"), ca.SX.sym("U")
    p, u = sp.Symbol("phi"), sp.Symbol("U")
    assert dv.agrees_to_first_order(u * p, U_ * ca.sin(phi), ["phi"], seed=0)
    assert not dv.agrees_to_first_order(2 * u * p, U_ * ca.sin(phi), ["phi"], seed=0)
    assert not dv.agrees_to_first_order(u, U_ * ca.cos(phi) + phi, ["phi"], seed=0)
    v = ca.SX.sym("v")
    assert dv.agrees_to_first_order(u, U_ * ca.cos(phi) + v, ["phi"], at={"v": 0}, seed=0)
    assert not dv.agrees_to_first_order(u, U_ * ca.cos(phi) + v, ["phi"], seed=0)
    # a vector: both entries, and a SymPy side of another size is refused
    both = ca.vertcat(U_ * ca.sin(phi), ca.cos(phi))
    assert dv.agrees_to_first_order(sp.Matrix([u * p, 1]), both, ["phi"], seed=0)
    assert not dv.agrees_to_first_order(sp.Matrix([u * p]), both, ["phi"], seed=0)


def test_a_ragged_value_is_not_read_as_complex_pairs():
    """[[1, 2], [3]] is no value (not an array, not a list of (re, im) pairs): the step is not
    checked; [[1, 2], [3, 0]] is the pairs 1 + 2j and 3."""
    d = Derivation("t")
    d.set_values({a: 1 + 2j, b: 3.0})
    st = d.add("v", Eq(y, sp.Matrix([a, b])), value=[[1.0, 2.0], [3.0]])
    assert d.verify() == 0 and st.checks == 0 and d.unchecked() == [st]
    d = Derivation("t")
    d.set_values({a: 1 + 2j, b: 3.0})
    st = d.add("v", Eq(y, sp.Matrix([a, b])), value=[[1.0, 2.0], [3.0, 0.0]])
    assert d.verify() == 1 and st.checks == 1


# ------------------------------------------------------------------------------------------------
# seed-8 round (written while the sample ran, from the selection's branch coverage and the
# results checked only loosely): the code no test ran, boundaries tried on one side only
# ------------------------------------------------------------------------------------------------

def test_record_model_writes_each_state_and_output_checked_against_the_model():
    """p_dot = q, q_dot = -w p + 3 u, y = p: one step per state (``<name>_dot``) and per output,
    in the model's order, each ``follows="model"``; ``names`` keeps those named, in the model's
    order; a wrong right-hand side is refused by the model check."""
    from gnc_sym.derivation import record_model

    m = _two_state_model()
    d = Derivation("m")
    steps = record_model(d, m, "The oscillator", "by hand")
    assert [st.statement for st in steps] == ["The oscillator: p_dot", "The oscillator: q_dot",
                                              "The oscillator: y"]
    assert d.steps == steps and all(st.follows == "model" for st in steps)
    assert all(st.justification == "by hand" for st in steps)
    P, Q, U, W = sp.symbols("p q u w")
    free = {s_.name: s_ for st in steps for s_ in st.equation.free_symbols}
    want = [(sp.Symbol("p_dot"), Q), (sp.Symbol("q_dot"), -W * P + 3 * U), (sp.Symbol("y"), P)]
    for st, (left, right) in zip(steps, want):
        assert st.equation.lhs == left
        assert sp.expand(st.equation.rhs.subs({free[k]: sp.Symbol(k) for k in free}) - right) == 0
    assert d.verify() == 3 and d.unchecked() == []
    steps[1].equation = Eq(steps[1].equation.lhs, steps[1].equation.rhs + free["q"])
    refused(d, 2)
    d = Derivation("names")
    steps = record_model(d, m, names=["y", "q"])
    assert [st.statement for st in steps] == ["The model: q_dot", "The model: y"]
    assert steps[0].justification == "SymPy view of the CasADi model"
    assert d.verify() == 2
    # an output's step is checked against the output, a state's against its derivative
    d = Derivation("swap")
    st = record_model(d, m, names=["y"])[0]
    st.equation = Eq(st.equation.lhs, free["q"])     # p_dot's right side, not y = p
    refused(d, 1)


def test_step_repr_and_markdown_by_hand():
    assert repr(Step("s", Eq(y, 1), follows="simplify")) == "Step('s', Eq(y, 1), follows='simplify')"
    d = Derivation("q", "t")
    d.add("first", Eq(y, 2), "why", value=2.0)
    d.add("bare")
    d.add("words only", None, "a reason")
    d.add("a value only", None, value=3.5)
    assert d.to_markdown().split("\n") == [
        "**q: t**", "",
        "1. first", "", "   $$ y = 2 $$", "", "   *why* (value: `2`)", "",
        "2. bare", "",
        "3. words only", "   *a reason*", "",
        "4. a value only", "   (value: `3.5`)", ""]
    d = Derivation("q", "t", {"k": 0.5})
    assert d.to_markdown().split("\n") == ["**q: t**", "", "Parameters: `k` = 0.5", ""]


def test_a_set_on_the_right_is_rendered_by_sympy():
    st = Step("s", Eq(z, sp.FiniteSet(a, b)))
    assert st.latex == r"z = \left\{a, b\right\}"


def test_substitution_by_name_finds_a_symbol_with_assumptions():
    """``subs={"a": 2}`` names the expression's own ``a`` (here positive): a plain Symbol("a")
    would not be substituted and the right step would be refused."""
    ap = sp.Symbol("a", positive=True)
    assert two(Eq(y, ap * x), Eq(y, 2 * x), follows="substitution", subs={"a": 2}).verify() == 1
    refused(two(Eq(y, ap * x), Eq(y, ap * x), follows="substitution", subs={"a": 2}), 2)


def test_same_of_an_unevaluable_constant_is_false():
    """A difference with no free symbols that is no number (an undefined function at 1) is not
    zero: ``complex`` raises TypeError, and the comparison says no."""
    f = sp.Function("f")
    assert not dv._same(f(1), sp.Integer(0), "points")
    assert not dv._same(f(1) + 1, sp.Integer(1), "points")
    refused(two(Eq(y, 0), Eq(y, f(1)), follows="points"), 2)


def test_matrix_expressions_of_two_shapes_are_not_the_same():
    A, C = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("C", 2, 1)
    for how in ("simplify", "points"):
        assert not dv._same_matrix_expr(A, C, how)
        assert not dv._same_matrix_expr(A * C, C.T, how)
        assert dv._same_matrix_expr(A * C + C, (A + sp.Identity(2)) * C, how)


def test_matrix_expressions_scalars_are_drawn_of_both_signs_and_tolerance_is_1e_8():
    """Scalars in an expression of MatrixSymbols are drawn in (-1, 1): c A is not A, nor
    c^2 A, -c A, |c| ... ; the sides agree to 10 tol (1 + max|entry|) = 1e-8 (1 + max)."""
    A, B = sp.MatrixSymbol("A", 2, 2), sp.MatrixSymbol("B", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)
    for how in ("simplify", "points"):
        refused(two(Eq(M, c * A), Eq(M, A), follows=how), 2)
        refused(two(Eq(M, c * A), Eq(M, c ** 2 * A), follows=how), 2)
        refused(two(Eq(M, A * B), Eq(M, B * A), follows=how), 2)
        assert two(Eq(M, c * (A + B)), Eq(M, c * A + c * B), follows=how).verify() == 1
    assert two(Eq(M, A), Eq(M, (1 + 5e-9) * A), follows="points").verify() == 1
    refused(two(Eq(M, A), Eq(M, (1 + 3e-8) * A), follows="points"), 2)
    assert dv._same_matrix_expr(A, (1 + 5e-9) * A, "points")
    assert not dv._same_matrix_expr(A, (1 + 3e-8) * A, "points")
    assert not dv._same_matrix_expr(A, (1 + 3e-9) * A, "points", tol=1e-10)


def test_numeric_mode_with_a_matrix_symbol_without_a_value_is_refused():
    A = sp.MatrixSymbol("A", 2, 2)
    M = sp.MatrixSymbol("M", 2, 2)
    d = Derivation("n").set_values({A: sp.eye(2)})
    d.add("symbolic", Eq(M, 2 * A))
    d.add("numbers", Eq(M, sp.Matrix([[2, 0], [0, 2]])), follows="numeric")
    assert d.verify() == 1
    d = Derivation("n").set_values({A: sp.eye(2)})
    d.add("symbolic", Eq(M, 2 * A * sp.MatrixSymbol("B", 2, 2)))
    d.add("numbers", Eq(M, sp.Matrix([[2, 0], [0, 2]])), follows="numeric")
    with pytest.raises(DerivationError, match=r"step 2 .*not numeric at the parameters "
                                              r"\(no value for \[B\]\)"):
        d.verify()
    with pytest.raises(ValueError, match=r"no value for \[B\]"):
        dv._numeric(A * sp.MatrixSymbol("B", 2, 2), {A: sp.eye(2)})
    # a scalar beside the matrices is read as a number: 2 c A at c = 1.5, A = I
    got = dv._numeric(c * A, {A: sp.eye(2), c: 1.5})
    np.testing.assert_array_equal(got, 1.5 * np.eye(2))


def test_agrees_to_first_order_fixes_a_model_symbol_to_a_sympy_one_and_bounds_second_order():
    """``at={"u": "U"}``: the model's u takes the value drawn for the SymPy U, so u sin(phi) is
    U phi; a SymPy symbol neither in the model nor named in ``at`` is refused. The tolerance is
    1e2 eps^2 (1 + |m|) with eps = 1e-4: a second-order term 50 phi^2 (at most 5e-7) passes,
    1000 phi^2 (up to 1e-5) does not."""
    phi, u = ca.SX.sym("phi"), ca.SX.sym("u")
    p, U, Z = sp.symbols("phi U Z")
    assert dv.agrees_to_first_order(U * p, u * ca.sin(phi), ["phi"], at={"u": "U"}, seed=0)
    assert not dv.agrees_to_first_order(2 * U * p, u * ca.sin(phi), ["phi"], at={"u": "U"},
                                        seed=0)
    assert not dv.agrees_to_first_order(U * p, u * ca.sin(phi), ["phi"], seed=0)   # U unknown
    assert not dv.agrees_to_first_order(p * Z, ca.sin(phi), ["phi"], seed=0)
    sph = sp.Symbol("phi")
    assert dv.agrees_to_first_order(sph + 50 * sph ** 2, ca.sin(phi), ["phi"], seed=0)
    assert not dv.agrees_to_first_order(sph + 1000 * sph ** 2, ca.sin(phi), ["phi"], seed=0)
    # a model symbol fixed at a number: 1 + v at v = 0.5 is 1.5 (not its random draw)
    v = ca.SX.sym("v")
    assert dv.agrees_to_first_order(sp.Float(1.5), 1 + v + 0 * phi, ["phi"], at={"v": 0.5},
                                    seed=0)
    assert not dv.agrees_to_first_order(sp.Float(1.5), 1 + v + 0 * phi, ["phi"], at={"v": 0.4},
                                        seed=0)


def test_linearisation_record_names_and_a_model_without_inputs():
    """The LaTeX of an entry is d(state_dot)/d(state) (underscored names as subscripts), an
    output's d(y)/d(state); the justification of an entry at the operating point names the
    point's values it depends on. A model without inputs writes no matrix B."""
    from gnc_sym.model import Model

    m = Model("track")
    ye, chi = m.state("y_e"), m.state("chi")
    U = m.param("U", 2.0)
    m.set_dynamics(y_e=U * ca.sin(chi), chi=-chi)
    m.output("y", ye)
    d = Derivation("lin")
    m.linearise({"y_e": 0.0, "chi": 0.25}, record=d)
    st = next(st for st in d.steps if st.statement == "A[y_e, chi]: the derivative of y_e_dot by chi")
    assert st.latex == r"\frac{\partial \dot{y}_{e}}{\partial \chi} = U \cos{\left(\chi \right)}"
    at = next(st for st in d.steps if st.statement == "A[y_e, chi] at the operating point")
    assert at.justification == "operating point chi = 0.25"
    assert at.value == pytest.approx(2.0 * math.cos(0.25), rel=1e-12)
    assert at.latex == r"\frac{\partial \dot{y}_{e}}{\partial \chi} = 0.96891 U"
    const = next(st for st in d.steps if st.statement == "A[chi, chi] at the operating point")
    assert const.justification == "the entry does not depend on the states or inputs"
    c = next(st for st in d.steps if st.statement.startswith("C[y, y_e]: the derivative"))
    assert c.statement == "C[y, y_e]: the derivative of y by y_e"
    assert c.latex == r"\frac{\partial y}{\partial y_e} = 1"
    assert [st.statement for st in d.steps if st.statement.startswith("The matrix")] == \
        ["The matrix A", "The matrix C"]
    assert not any(st.statement.startswith("B[") for st in d.steps)
    assert d.verify() >= 8 and d.unchecked() == []


def test_certificate_record_of_three_states_uses_the_extreme_eigenvalues():
    """A = diag(-1, -2, -3), P = diag(1, 2, 3), rate 1/2: N = A P + P A + P = diag(-1, -6, -15)
    (by hand), so the largest eigenvalue is -1 and P's smallest is 1 (with three states the
    first and last eigenvalues are not the second)."""
    from gnc_sym.derivation import record_certificate

    d = Derivation("three")
    record_certificate(d, [np.diag([-1.0, -2.0, -3.0])], np.diag([1.0, 2.0, 3.0]), 0.5)
    top = next(st for st in d.steps if st.statement.startswith("Its largest eigenvalue"))
    assert top.value == pytest.approx(-1.0)
    assert "the rate 0.5 1/s is certified" in top.statement
    lmi = next(st for st in d.steps if st.statement.startswith("The decay-rate LMI"))
    np.testing.assert_allclose(lmi.value, np.diag([-1.0, -6.0, -15.0]), atol=1e-14)
    assert d.steps[-1].value == pytest.approx(1.0)
    assert d.verify() == 3 and d.unchecked() == []


def test_c2d_record_series_has_the_terms_it_claims_and_switches_at_norm_2():
    """x_dot = -0.5 x + u, h = 0.2: Phi's series is I + N terms, Gamma's N + 1 (k = 0 ... N),
    N the first with 0.1^N / N! <= 1e-16; ||A||_inf h below 2 uses the series itself, from 2 on
    the series of the step halved, squared (a = 1, h = 1.99 and h = 2.01)."""
    from gnc_sym.linear import StateSpace, c2d

    d = Derivation("series")
    c2d(StateSpace([[-0.5]], [[1.0]]), 0.2, record=d)
    n_terms = next(k for k in range(1, 60) if 0.1 ** k / math.factorial(k) <= 1e-16)
    phi, gam = d.steps[0].equation.rhs, d.steps[1].equation.rhs
    assert isinstance(phi, sp.MatAdd) and len(phi.args) == n_terms + 1
    hs = sp.Symbol("h")
    powers = sorted(int(sp.degree(sp.Mul(*[f for f in t.args if not isinstance(f, sp.MatrixExpr)]),
                                  hs)) for t in phi.args if t != sp.Identity(1))
    assert powers == list(range(1, n_terms + 1))
    inner = gam.args[0] if isinstance(gam, sp.MatMul) else gam
    assert isinstance(inner, sp.MatAdd) and len(inner.args) == n_terms + 1
    for h, series in ((2.01, False), (1.99, True)):
        d = Derivation("edge")
        c2d(StateSpace([[-1.0]], [[1.0]]), h, record=d)
        assert isinstance(d.steps[0].equation.rhs, sp.MatAdd) is series, h
        assert isinstance(d.steps[0].equation.rhs, sp.MatPow) is not series, h
        assert d.verify() == 2


def test_c2d_record_series_length_is_set_by_the_infinity_norm():
    """A = [[-1, 1/2], [0, -1/5]], h = 0.1: the largest row sum of |A| is 1.5 (the largest column
    sum 1), so ||A||_inf h = 0.15 and the series runs to the first N with 0.15^N / N! <= 1e-16:
    N = 11 (0.1 would give 10). Both values verify."""
    from gnc_sym.linear import StateSpace, c2d

    d = Derivation("inf")
    c2d(StateSpace([[-1.0, 0.5], [0.0, -0.2]], [[0.0], [1.0]]), 0.1, record=d)
    n_terms = next(k for k in range(1, 60) if 0.15 ** k / math.factorial(k) <= 1e-16)
    assert n_terms == 11
    assert f"series to {n_terms} terms" in d.steps[0].justification
    assert len(d.steps[0].equation.rhs.args) == n_terms + 1
    assert d.verify() == 2 and d.unchecked() == []


def test_kalman_error_record_keeps_the_input_matrix_and_lqr_cost_by_hand():
    """Gamma = [[0.3]] is the record's value of the MatrixSymbol Gamma (the input cancels in the
    error, so only the record's values show it); the LQR cost is J = int_0^oo (x'Qx + u'Ru) dt."""
    from gnc_sym.design import lqr

    d = Derivation("kf")
    record_kalman_error(d, [[0.9]], [[1.0]], [[0.5]], [[2.0]], Gam=[[0.3]], seed=2)
    assert d.values[sp.MatrixSymbol("Gamma", 1, 1)] == sp.Matrix([[0.3]])
    d = Derivation("kf0")
    record_kalman_error(d, [[0.9]], [[1.0]], [[0.5]], [[2.0]], Gam=[], seed=2)
    assert d.values[sp.MatrixSymbol("Gamma", 1, 1)] == sp.Matrix([[0.0]])
    d = Derivation("lqr")
    lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), [[1.0]], record=d)
    assert d.steps[0].latex == (r"J = \int\limits_{0}^{\infty} \left(x^{\top} Q x + u^{\top} R u"
                                r"\right)\, dt")


def test_error_dynamics_record_without_the_model_says_which_dependence_and_a_record_unnamed():
    """Without the parameters p the last step states the dependence it is given (in words):
    ``depends=False`` "does not depend", True "depends". A record without a question is named
    "derivation" in its errors."""
    from gnc_sym.derivation import record_error_dynamics

    A = ca.SX(ca.DM([[0.0, 1.0], [-2.0, -3.0]]))
    C = ca.SX(ca.DM([[1.0, 0.0]]))
    Ae = ca.SX(ca.DM([[-4.0, 1.0], [-7.0, -3.0]]))
    for dep, words in ((False, "A_e does not depend on the time-varying parameters"),
                       (True, "A_e depends on the time-varying parameters")):
        d = Derivation("obs")
        record_error_dynamics(d, A, C, np.array([[4.0], [5.0]]), Ae, dep)
        assert d.steps[-1].statement == words and d.steps[-1].value is dep
    d = Derivation()
    d.add("only", Eq(y, 1), follows="simplify")
    with pytest.raises(DerivationError, match=r"^derivation step 1 \('only'\) does not follow: "
                                              "there is no previous equation$"):
        d.verify()


# ------------------------------------------------------------------------------------------------
# seed-8 survivors
# ------------------------------------------------------------------------------------------------

def test_a_column_is_not_its_transpose_though_their_entries_agree():
    """C (2x1) and C^T (1x2) have the same entries: only the shapes tell them apart, whichever
    is given first."""
    C = sp.MatrixSymbol("C", 2, 1)
    for how in ("simplify", "points"):
        assert not dv._same_matrix_expr(C, C.T, how)
        assert not dv._same_matrix_expr(C.T, C, how)
        assert dv._same_matrix_expr(C.T.T, C, how)


def test_a_value_with_fewer_entries_than_its_equation_is_refused_by_its_count():
    d = Derivation("v").set_values({"a": 2.0})
    d.add("vector", Eq(y, sp.Matrix([a, 3 * a])), value=[2.0])
    with pytest.raises(DerivationError, match="its value has 1 entries, its equation 2"):
        d.verify()
    d.steps[0].value = [2.0, 6.0, 0.0]
    with pytest.raises(DerivationError, match="its value has 3 entries, its equation 2"):
        d.verify()


def test_a_name_stands_for_every_symbol_of_that_name():
    """``subs={"a": 2}`` with two symbols named a (one positive, one not) substitutes both:
    picking one would depend on the order of a set (on the hash seed)."""
    a0, a1 = sp.Symbol("a"), sp.Symbol("a", positive=True)
    prev = Eq(y, a0 * x + a1)
    assert two(prev, Eq(y, 2 * x + 2), follows="substitution", subs={"a": 2}).verify() == 1
    refused(two(prev, Eq(y, 2 * x + a1), follows="substitution", subs={"a": 2}), 2)
    refused(two(prev, Eq(y, a0 * x + 2), follows="substitution", subs={"a": 2}), 2)
    # in a series the name declares both small
    assert two(Eq(y, sp.sin(a0) + sp.sin(a1)), Eq(y, a0 + a1), follows="series",
               small=["a"]).verify() == 1


def test_matrix_expressions_of_two_shapes_are_refused_naming_the_step():
    """A step C^T after C (2x1 and 1x2) is refused as not following (it raised SymPy's
    ShapeError from the subtraction before); a matrix expression is not a scalar."""
    C, M = sp.MatrixSymbol("C", 2, 1), sp.MatrixSymbol("M", 2, 1)
    for how in ("simplify", "points"):
        refused(two(Eq(M, C), Eq(M, C.T), follows=how), 2)
        assert not dv._same(C, C.T, how) and not dv._same(C.T, C, how)
        assert not dv._same(C, sp.Integer(0), how) and not dv._same(sp.Integer(0), C, how)
        assert dv._same(C.T.T, C, how)


def test_kalman_error_record_refuses_a_phi_that_is_not_square():
    from gnc_sym.errors import ParameterError

    with pytest.raises(ParameterError, match=r"parameter 'Phi': must be a square matrix "
                                             r"\(got \(2, 3\)\)"):
        record_kalman_error(Derivation("kf"), np.ones((2, 3)), np.ones((1, 3)), np.eye(3),
                            [[1.0]], Gam=[[1.0], [1.0]])


def test_casadi_comparisons_draw_their_points_where_the_docstrings_say():
    """same_as_casadi draws every symbol in ±(0.1, 1): X equals the model clipped to [-1, 1]
    and zeroed inside (-0.1, 0.1), and no longer when the clip is at 0.9 or the zero band at
    0.2. agrees_to_first_order draws a small symbol in ±eps (0.1, 1) and the others in
    ±(0.1, 1)."""
    X = ca.SX.sym("X")
    xs = sp.Symbol("X")

    def band(lo, hi):
        return ca.if_else(ca.fabs(X) < lo, 0, ca.fmin(ca.fmax(X, -hi), hi))

    assert dv.same_as_casadi(xs, band(0.1, 1.0))
    assert not dv.same_as_casadi(xs, band(0.1, 0.9))
    assert not dv.same_as_casadi(xs, band(0.2, 1.0))
    eps = 1e-4
    p = ca.SX.sym("phi")
    ps = sp.Symbol("phi")
    assert dv.agrees_to_first_order(xs + ps, band(0.1, 1.0) + ca.if_else(
        ca.fabs(p) < 0.1 * eps, 1, ca.fmin(ca.fmax(p, -eps), eps)), ["phi"], seed=0)
    assert not dv.agrees_to_first_order(xs + ps, band(0.1, 1.0) + ca.fmin(ca.fmax(p, -0.9 * eps),
                                                                          0.9 * eps),
                                        ["phi"], seed=0)
    assert not dv.agrees_to_first_order(xs + ps, band(0.1, 0.9) + p, ["phi"], seed=0)


def test_kalman_error_record_of_a_diagonal_R_is_checked_against_the_engine_filter():
    d = Derivation("kf")
    record_kalman_error(d, [[0.9]], [[1.0]], [[0.5]], [[2.0]], Gam=[[0.3]], seed=2)
    st = next(st for st in d.steps if st.statement.startswith("The error after the update"))
    assert "one predict and update of the engine's discrete_kalman_filter" in st.justification


def test_points_tolerance_is_relative_to_both_sides():
    """At random points the difference is judged against 1 + |a| + |b|: 1000 x (1 + 1e-10)
    against 1000 x differs by 1e-7 |x|, relative 5e-11 < 1e-9 (accepted), while 1000 x (1 + 1e-8)
    is 5e-9 relative (refused)."""
    big = 1000 * x
    assert dv._same(big * (1 + sp.Float(1e-10)), big, "points")
    assert dv._same(big, big * (1 + sp.Float(1e-10)), "points")
    assert not dv._same(big * (1 + sp.Float(1e-8)), big, "points")
    assert not dv._same(big, big * (1 + sp.Float(1e-8)), "points")


# ------------------------------------------------------------------------------------------------
# seed-9 survivors
# ------------------------------------------------------------------------------------------------

def test_matrix_expressions_agree_to_ten_tol_of_their_size():
    """A + [[1000 + d, 0], [0, 0]] against A + [[1000, 0], [0, 0]]: the difference d in one entry
    is judged against 10 tol (1 + max|entry|), here 1e-8 (1000 ... 1001): d = 9.5e-6 is accepted,
    d = 1.01e-5 refused (9 tol would refuse the first, 11 tol accept the second)."""
    A = sp.MatrixSymbol("A", 2, 2)
    base = sp.Matrix([[1000, 0], [0, 0]])
    for dd, ok in ((9.5e-6, True), (1.01e-5, False)):
        near = sp.Matrix([[1000 + dd, 0], [0, 0]])
        assert dv._same_matrix_expr(A + near, A + base, "points") is ok, dd
        assert dv._same_matrix_expr(A + base, A + near, "points") is ok, dd


def test_agrees_to_first_order_refuses_more_entries_than_the_model():
    """Two SymPy entries against a model of one: refused (not compared each with the one)."""
    phi, U_ = ca.SX.sym("phi"), ca.SX.sym("U")
    p, u = sp.Symbol("phi"), sp.Symbol("U")
    assert not dv.agrees_to_first_order(sp.Matrix([u * p, u * p]), U_ * ca.sin(phi), ["phi"],
                                        seed=0)
    assert not dv.agrees_to_first_order(sp.Matrix([u * p, u * p, 1]),
                                        ca.vertcat(U_ * ca.sin(phi), U_ * phi), ["phi"], seed=0)


def test_a_rounding_level_constant_between_symbolic_sides_is_no_difference():
    """x + 0.1 + 0.2 is x + 0.3 (their difference 5.6e-17 has no symbols, but the sides do: it
    was refused, as the size of a side with symbols is no number); a constant difference of
    1e-8 is still refused, and 1e-10 accepted (relative to 1 + |a| + |b| >= 1)."""
    f1, f2, f3 = sp.Float(0.1), sp.Float(0.2), sp.Float(0.3)
    assert dv._same(x + f1 + f2, x + f3, "simplify")
    assert dv._same(x + f1 + f2, x + f3, "points")
    assert two(Eq(y, x + f1 + f2), Eq(y, x + f3), follows="simplify").verify() == 1
    assert dv._same(x + sp.Float(1e-10), x, "points")
    assert not dv._same(x + sp.Float(1e-8), x, "points")
    assert not dv._same(x + sp.Float(1e-8), x, "simplify")
    # an undefined function has no value at a point: not shown equal, and the step is refused
    # naming it (it raised lambdify's NameError)
    f = sp.Function("f")
    for how in ("simplify", "points"):
        assert not dv._same(x + f(x), x, how) and not dv._same(x + f(1), x, how)
        refused(two(Eq(y, x), Eq(y, x + f(x)), follows=how), 2)


# ------------------------------------------------------------------------------------------------
# seed-10 survivor
# ------------------------------------------------------------------------------------------------

def test_kalman_error_record_of_one_measurement_of_two_states_has_its_shapes():
    """H = [1, 0] (one measurement, two states): H is 1x2, R 1x1, K 2x1 in the record (the
    numbers alone would not tell: numpy multiplies the arrays whatever the symbols' shapes)."""
    Phi = np.array([[1.0, 0.1], [0.0, 0.9]])
    d = Derivation("kf")
    out = record_kalman_error(d, Phi, [[1.0, 0.0]], np.diag([0.01, 0.02]), [[0.5]])
    assert out["K"].shape == (2, 1)
    for name, shape in (("H", (1, 2)), ("R", (1, 1)), ("K", (2, 1)), ("P", (2, 2))):
        assert sp.MatrixSymbol(name, *shape) in d.values, name
    gain = next(st for st in d.steps if st.statement == "The Kalman gain")
    assert gain.equation.lhs.shape == (2, 1)
    assert d.verify() >= 8 and d.unchecked() == []
