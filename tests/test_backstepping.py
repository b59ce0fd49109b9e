"""Tests of gnc_sym.backstepping against the hand derivation of exam P2 2b-2c (ERRATA 16, 17)."""
import casadi as ca
import numpy as np
import pytest
import sympy

from gnc_sym.backstepping import (check_identity, integrator_backstepping_step, lie_derivative,
                                  lyapunov_derivative, time_derivative, vdot_check)
from gnc_sym.errors import DesignError

S = sympy.symbols("h h_d u w theta q k1 k2 z1 z2 v f b delta_e alpha1_dot")
H, HD, U, W, TH, Q, K1, K2, Z1, Z2, V, F, B, DE, AD = S


def _uav_longitudinal():
    h, hd, u, w, theta, q, k1 = (ca.SX.sym(n) for n in ("h", "h_d", "u", "w", "theta", "q", "k1"))
    w_dot, q_dot = ca.SX.sym("w_dot"), ca.SX.sym("q_dot")
    x = ca.vertcat(h, u, w, theta, q)
    # ḣ = uθ − w (2a), u̇ = 0 (2b), ẇ and q̇ whatever the model says, θ̇ = q (2a)
    f = ca.vertcat(u * theta - w, 0, w_dot, q, q_dot)
    alpha1 = -k1 * (h - hd) - u * theta
    return alpha1, x, f, (h, hd, u, w, theta, q, k1, w_dot, q_dot)


def test_lie_derivative_of_alpha1_is_hand_result():
    alpha1, x, f, (h, hd, u, w, theta, q, k1, w_dot, q_dot) = _uav_longitudinal()
    d = lie_derivative(alpha1, x, f)
    assert isinstance(d, ca.SX) and d.shape == (1, 1)
    # hand result (ERRATA 17): α̇₁ = −k₁(uθ − w) − uq, checked numerically in CasADi
    hand = -k1 * (u * theta - w) - u * q
    g = ca.Function("g", [x, hd, k1, w_dot, q_dot], [d - hand])
    rng = np.random.default_rng(1)
    for _ in range(50):
        assert abs(float(g(rng.normal(size=5), *rng.normal(size=4)))) < 1e-12


def test_time_derivative_returns_casadi_and_sympy():
    alpha1, x, f, _ = _uav_longitudinal()
    d_ca, d_sp = time_derivative(alpha1, x, f)
    assert isinstance(d_ca, ca.SX)
    assert sympy.expand(d_sp - (-K1 * (U * TH - W) - U * Q)) == 0
    # no derivative of h_d or of the unmodelled w_dot, q_dot leaks in
    assert d_sp.free_symbols == {K1, U, TH, W, Q}


def test_lie_derivative_of_vector_and_shape_errors():
    x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
    x = ca.vertcat(x1, x2)
    d = lie_derivative(ca.vertcat(x1 * x2, x1 ** 2), x, [x2, -x1])
    _, ds = time_derivative(ca.vertcat(x1 * x2, x1 ** 2), x, [x2, -x1])
    X1, X2 = sympy.symbols("x1 x2")
    assert d.shape == (2, 1)
    assert sympy.expand(ds - sympy.Matrix([X2 ** 2 - X1 ** 2, 2 * X1 * X2])) == sympy.zeros(2, 1)
    with pytest.raises(ValueError):
        lie_derivative(x1, x, ca.vertcat(x2))
    with pytest.raises(TypeError):
        lie_derivative(x1, x1 * x2, x2)


def test_lyapunov_derivative_rational():
    z1, z2, k1, k2 = (ca.SX.sym(n) for n in ("z1", "z2", "k1", "k2"))
    z = ca.vertcat(z1, z2)
    V = 0.5 * (z1 ** 2 + z2 ** 2)
    _, vdot = lyapunov_derivative(V, z, ca.vertcat(-k1 * z1 + z2, -z1 - k2 * z2), rational=True)
    assert sympy.expand(vdot) == -K1 * Z1 ** 2 - K2 * Z2 ** 2
    with pytest.raises(ValueError):
        lyapunov_derivative(z, z, z)


def test_backstepping_steps_of_exam_2b():
    # step 1: ż₁ = uθ − w = uθ + v with the virtual control v = −w = α₁ + z₂
    alpha1 = integrator_backstepping_step(U * TH + V, "v", Z1, K1)
    assert alpha1 == -K1 * Z1 - U * TH
    # step 2: ż₂ = −α̇₁ − f − b δ_e, coupling z₁ cancels z₁ z₂ in V̇
    delta_e = integrator_backstepping_step(-AD - F - B * DE, DE, Z2, K2, coupling=Z1)
    assert sympy.simplify(delta_e - (Z1 + K2 * Z2 - AD - F) / B) == 0  # eq. (19), ERRATA 17
    # the closed loop is ż₁ = −k₁z₁ + z₂, ż₂ = −z₁ − k₂z₂, so V̇ = −k₁z₁² − k₂z₂²
    z2_dot = sympy.expand((-AD - F - B * DE).subs(DE, delta_e))
    assert sympy.simplify(z2_dot - (-Z1 - K2 * Z2)) == 0
    assert vdot_check((Z1 ** 2 + Z2 ** 2) / 2, [Z1, Z2], [-K1 * Z1 + Z2, z2_dot],
                      -K1 * Z1 ** 2 - K2 * Z2 ** 2)


def test_backstepping_step_refuses_bad_control():
    with pytest.raises(DesignError, match="does not enter"):
        integrator_backstepping_step(U * TH - W, Q, Z1, K1)
    with pytest.raises(DesignError, match="not affine"):
        integrator_backstepping_step(U * TH + V ** 3, V, Z1, K1)


def test_vdot_check_detects_wrong_target():
    assert not vdot_check((Z1 ** 2 + Z2 ** 2) / 2, ["z1", "z2"], [-K1 * Z1 + Z2, -K2 * Z2],
                          -K1 * Z1 ** 2 - K2 * Z2 ** 2)


def test_check_identity():
    x = sympy.Symbol("x")
    xp = sympy.Symbol("x", positive=True)
    assert check_identity(sympy.sin(x) ** 2 + sympy.cos(x) ** 2, 1)
    assert not check_identity(sympy.sqrt(x ** 2), x)    # false for x < 0
    assert check_identity(sympy.sqrt(xp ** 2), xp)
    assert not check_identity(sympy.atan(sympy.tan(x)), x)  # false for |x| > pi/2
    assert check_identity(sympy.Matrix([x, 2 * x]), sympy.Matrix([x, x + x]))
    assert not check_identity(sympy.Matrix([x, 2 * x]), sympy.Matrix([[x, 2 * x]]))
    c = ca.SX.sym("x")
    assert check_identity(ca.cosh(c) ** 2 - ca.sinh(c) ** 2, 1)


def test_check_identity_numeric_fallback(monkeypatch):
    # force the numeric path: an identity SymPy is not asked to prove
    import gnc_sym.backstepping as bs
    monkeypatch.setattr(bs.sympy, "simplify", lambda e: e)
    x, y = sympy.symbols("x y")
    assert check_identity(sympy.exp(x + y), sympy.exp(x) * sympy.exp(y))
    assert not check_identity(sympy.exp(x + y), sympy.exp(x) + sympy.exp(y))
