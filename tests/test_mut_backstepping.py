"""Mutation-driven tests of gnc_sym/backstepping.py (issue 24): hand results of exam P2 2b-2c,
the records checked by Derivation.verify, and the numeric fallback of check_identity."""
import casadi as ca
import numpy as np
import pytest
import sympy

import gnc_sym.backstepping as bs
from gnc_sym.backstepping import (check_identity, integrator_backstepping_step, lie_derivative,
                                  lyapunov_derivative, time_derivative, vdot_check)
from gnc_sym.derivation import Derivation
from gnc_sym.errors import DesignError

Z1, Z2, K1, K2, U, TH, V, X = sympy.symbols("z1 z2 k1 k2 u theta v x")
AD, F, B, DE = sympy.symbols("alpha1_dot f b delta_e")


def test_lie_derivative_of_mx_and_row_refused():
    x = ca.MX.sym("x", 2)
    d = lie_derivative(x[0] * x[1], x, [x[1], -x[0]])    # a list f, MX symbols
    g = ca.Function("g", [x], [d])
    # by hand: d/dt (x1 x2) = x2·x2 + x1·(−x1)
    assert float(g([2.0, 3.0])) == pytest.approx(9.0 - 4.0, abs=1e-14)
    xr = ca.SX.sym("xr", 1, 2)
    with pytest.raises(ValueError, match="column"):
        lie_derivative(xr[0], xr, xr)
    with pytest.raises(TypeError):
        lie_derivative(x[0], x[0] + 1, [1])


def test_lyapunov_derivative_of_a_quadratic_form_by_hand():
    z1, z2 = ca.SX.sym("z1"), ca.SX.sym("z2")
    z = ca.vertcat(z1, z2)
    V2 = 3 * z1 ** 2 + z1 * z2
    vd_ca, vd = lyapunov_derivative(V2, z, ca.vertcat(z2, -z1))
    # ∇V·f = (6 z1 + z2) z2 + z1 (−z1)
    assert sympy.expand(vd - ((6 * Z1 + Z2) * Z2 - Z1 ** 2)) == 0
    assert float(ca.Function("v", [z], [vd_ca])([1.0, 2.0])) == pytest.approx(8 * 2 - 1)


def test_time_derivative_record_steps_and_checks():
    h, th, u, k1 = (ca.SX.sym(n) for n in ("h", "theta", "u", "k1"))
    x = ca.vertcat(h, th)
    d = Derivation("2c")
    _, ds = time_derivative(-k1 * h - u * th, x, ca.vertcat(u * th, 0.5 * u), record=d,
                            name="alpha1")
    H = sympy.Symbol("h")
    assert sympy.expand(ds - (-K1 * U * TH - U ** 2 / 2)) == 0
    assert len(d.steps) == 3
    assert d.steps[0].statement == "The function alpha1 of the states"
    assert d.steps[0].equation.lhs == sympy.Symbol("alpha1")
    assert sympy.expand(d.steps[0].equation.rhs - (-K1 * H - U * TH)) == 0
    assert list(d.steps[1].equation.lhs) == [sympy.Symbol("h_dot"), sympy.Symbol("theta_dot")]
    assert d.steps[2].equation.lhs == sympy.Symbol("alpha1_dot")
    assert d.verify() == 3 and d.unchecked() == []
    # rational=True: the first two steps are no longer checked against the CasADi model
    d2 = Derivation("2c")
    time_derivative(-k1 * h - u * th, x, ca.vertcat(u * th, 0.5 * u), rational=True, record=d2)
    assert d2.steps[0].statement == "The function alpha of the states"
    assert d2.steps[1].equation.rhs[1] == U / 2          # exactly 1/2, not 0.5
    assert len(d2.unchecked()) == 2


def test_backstepping_step_forms_of_the_law():
    # a number as coefficient: the law is expanded (ż = x + 2v → v = −k z/2 − x/2)
    law = integrator_backstepping_step(X + 2 * V, V, Z1, K1)
    assert law == -K1 * Z1 / 2 - X / 2 and law.is_Add
    # a symbolic coefficient −b: the sign is moved into the numerator, denominator b (eq. (19))
    de = integrator_backstepping_step(-AD - F - B * DE, DE, Z2, K2, coupling=Z1)
    num, den = sympy.fraction(de)
    assert den == B
    assert sympy.expand(num - (Z1 + K2 * Z2 - AD - F)) == 0
    # a symbolic coefficient +b keeps its sign
    de2 = integrator_backstepping_step(B * DE - F, DE, Z2, K2)
    assert sympy.fraction(de2)[1] == B
    assert sympy.expand(sympy.fraction(de2)[0] - (-K2 * Z2 + F)) == 0
    # the control named by a string finds the symbol with assumptions in ż, a CasADi symbol too
    vr = sympy.Symbol("v", real=True)
    assert integrator_backstepping_step(X + vr, "v", Z1, K1) == -K1 * Z1 - X
    assert integrator_backstepping_step(X + V, ca.SX.sym("v"), Z1, K1) == -K1 * Z1 - X
    # a CasADi z_dot is read through to_sympy
    xc, vc = ca.SX.sym("x"), ca.SX.sym("v")
    assert integrator_backstepping_step(3 * xc + vc, "v", Z1, 2) == -2 * Z1 - 3 * X
    with pytest.raises(DesignError, match="does not enter"):
        integrator_backstepping_step(X + V, "w", Z1, K1)


def test_backstepping_step_record_verifies_and_reuses_the_last_step():
    d = Derivation("2b")
    law = integrator_backstepping_step(U * TH + V, "v", Z1, K1, record=d, name="z_1")
    assert law == -K1 * Z1 - U * TH
    st = [s.statement for s in d.steps]
    assert len(st) == 6
    assert st[0] == "z_1_dot with the control v in it"
    assert st[1] == "It is affine in v: z_1_dot = c + a v, a = 1, c = theta*u"
    assert st[2] == "Require z_1_dot = -k1*z1"
    assert d.steps[3].equation == sympy.Eq(V, -K1 * Z1 - U * TH)
    assert d.steps[-1].equation == sympy.Eq(sympy.Symbol("z_1_dot"), -K1 * Z1)
    assert d.verify() >= 5
    # the caller wrote ż with the control just before: that step is referenced, not repeated
    d2 = Derivation("2b")
    d2.add("z2_dot", sympy.Eq(sympy.Symbol("z2_dot"), -AD - F - B * DE), "given")
    integrator_backstepping_step(-AD - F - B * DE, DE, Z2, K2, coupling=Z1, record=d2)
    assert len(d2.steps) == 6
    assert d2.steps[-1].equation == sympy.Eq(sympy.Symbol("z2_dot"), -K2 * Z2 - Z1)
    assert d2.verify() >= 5
    # a last step with another equation is not taken for ż
    d3 = Derivation("2b")
    d3.add("other", sympy.Eq(sympy.Symbol("q"), X), "given")
    integrator_backstepping_step(X + V, V, Z1, K1, record=d3)
    assert len(d3.steps) == 7
    assert d3.steps[1].statement == "z1_dot with the control v in it"


@pytest.fixture
def numeric_only(monkeypatch):
    """Force check_identity's numeric fallback (SymPy not asked to prove anything)."""
    monkeypatch.setattr(bs.sympy, "simplify", lambda e: e)


def test_numeric_fallback_constants_tolerance_and_domains(numeric_only):
    # no free symbols: evaluated once
    assert check_identity(sympy.cos(1) ** 2 + sympy.sin(1) ** 2, 1)
    assert not check_identity(sympy.cos(1) ** 2, 1)
    # the tolerance is relative to 1 + |a| + |b|: 1e-6 sin x off is refused at 1e-9, accepted at 1e-3
    a, b = X + 1e-6 * sympy.sin(X), X
    assert not check_identity(a, b)
    assert check_identity(a, b, tol=1e-3)
    big = 1e6 * (X ** 2 + 1)
    assert check_identity(big + 1e-5, big, tol=1e-9)      # 1e-5 against a scale ≥ 2e6 + 1
    assert not check_identity(big + 1e-5, big, tol=1e-13)
    # points where it is undefined (log of a negative number) are skipped, not refused
    assert check_identity(sympy.log(X ** 2), 2 * sympy.log(X))
    # defined nowhere on the reals: not enough points, so not accepted
    assert not check_identity(sympy.log(-1 - X ** 2) + X, X)
    # a nonnegative symbol is drawn in (0.1, 3) like a positive one
    xn = sympy.Symbol("x", nonnegative=True)
    assert check_identity(sympy.sqrt(xn ** 2), xn)
    assert not check_identity(sympy.sqrt(X ** 2), X)


def test_numeric_fallback_needs_n_points_of_agreement(numeric_only):
    # differs from 0 only for x > 2.9: 50 points in (−3, 3) find it
    bump = sympy.Piecewise((X - 2.9, X > 2.9), (0, True))
    assert not check_identity(X + bump, X, n_points=50)


def test_vdot_check_lengths_and_targets():
    with pytest.raises(ValueError, match="z has 2 entries but z_dot has 1"):
        vdot_check((Z1 ** 2 + Z2 ** 2) / 2, [Z1, Z2], [Z2], 0)
    # V = z1² (no ½): V̇ = 2 z1 ż1
    assert vdot_check(Z1 ** 2, ["z1"], [-K1 * Z1], -2 * K1 * Z1 ** 2)
    assert not vdot_check(Z1 ** 2, ["z1"], [-K1 * Z1], -K1 * Z1 ** 2)


def test_check_identity_proves_symbolically_first():
    # SymPy proves sin² + cos² = 1 exactly, so it holds even at tol = 0; by the numeric
    # fallback alone, round-off (about 1e-16 at some of the points) refuses it at tol = 0
    s = sympy.sin(X) ** 2 + sympy.cos(X) ** 2
    assert check_identity(s, 1, tol=0.0)
    # matrices of transposed shapes are different, whichever comes first
    assert not check_identity(sympy.Matrix([[X, 2 * X]]), sympy.Matrix([X, 2 * X]))


def test_numeric_fallback_at_tol_zero_sees_round_off(numeric_only):
    assert not check_identity(sympy.sin(X) ** 2 + sympy.cos(X) ** 2, 1, tol=0.0)


def test_numeric_fallback_draws_in_the_documented_ranges(numeric_only):
    # positive symbols in (0.1, 3): sign(x − 0.05) is 1 there (it is −1 below 0.05)
    xp = sympy.Symbol("x", positive=True)
    assert check_identity(sympy.sign(xp - 0.05), 1)
    # other symbols in (−3, 3): sign(3.05 − x) is 1 there, and sign(x + 2.9) is not
    assert check_identity(sympy.sign(3.05 - X), 1)
    assert not check_identity(sympy.sign(X + 2.9), 1)


def test_numeric_fallback_scale_has_a_floor_of_one(numeric_only):
    # (a − b)/(1 + |a| + |b|): between small expressions the scale is about 1, so a difference of
    # 1e-6 x is refused at tol 1e-9 (a scale 1/|a| + |b| ≈ 1e6/|x| would let it through)
    assert not check_identity(1e-6 * X, 0)
    assert not check_identity(0, 1e-6 * X)


def test_numeric_fallback_evaluates_exactly_n_points(numeric_only, monkeypatch):
    # the docstring: evaluated at n_points points where it is defined (an identity that SymPy is
    # not asked to prove: sin² + cos² − 1, zero to round-off everywhere)
    calls = []
    real = bs.sympy.lambdify

    def spy(*args, **kwargs):
        fn = real(*args, **kwargs)

        def counted(*p):
            calls.append(p)
            return fn(*p)
        return counted

    monkeypatch.setattr(bs.sympy, "lambdify", spy)
    assert check_identity(sympy.sin(X) ** 2 + sympy.cos(X) ** 2, 1, n_points=7)
    assert len(calls) == 7
    calls.clear()
    assert check_identity(sympy.sin(X) ** 2 + sympy.cos(X) ** 2, 1, n_points=1)
    assert len(calls) == 1


def test_backstepping_record_shows_the_coefficient_times_the_control():
    # the affine step is written c + a·v with a shown even when a = 1 (θu + 1·v), as its
    # statement says, not simplified to θu + v
    d = Derivation("2b")
    integrator_backstepping_step(U * TH + V, "v", Z1, K1, record=d, name="z_1")
    rhs = d.steps[1].equation.rhs
    assert rhs.is_Add
    prods = [t for t in rhs.args if isinstance(t, sympy.Mul) and V in t.args]
    assert len(prods) == 1 and prods[0].args == (1, V)


def test_lie_derivative_refuses_an_f_longer_than_x():
    # ẋ must have the shape of x: one entry too many (or a second column) is refused by name
    x = ca.SX.sym("x", 2)
    for f in ([x[1], -x[0], 1.0], ca.horzcat(x, x)):
        with pytest.raises(ValueError, match=r"f must have the shape of x \(2, 1\)"):
            lie_derivative(x[0] * x[1], x, f)


def test_numeric_fallback_positive_draws_stay_below_3(numeric_only):
    # positive symbols in (0.1, 3), the upper end as for the others: sign(3.05 − x) is 1 there
    xp = sympy.Symbol("x", positive=True)
    assert check_identity(sympy.sign(3.05 - xp), 1)
    assert not check_identity(sympy.sign(2.9 - xp), 1)
