"""lqe / dlqr / dlqe against python-control and scipy; observers as Models composed by name:
an LQG loop whose poles are the union of the controller's and the observer's (separation
principle) and whose simulation matches an independent scipy integration; the continuous-discrete
Kalman filter Model against the closed form of a random constant and of a scalar Riccati ODE."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from gnc_sym.control import state_feedback
from gnc_sym.design import dlqe, dlqr, lqe, lqr
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.estimation import (kalman_filter_model, kalman_observer, kalman_start,
                                luenberger_model)
from gnc_sym.model import Model, interconnect
from gnc_sym.simulate import simulate

control = pytest.importorskip("control")

RNG = np.random.default_rng(21)
A = RNG.normal(size=(3, 3))
B = RNG.normal(size=(3, 1))
C = RNG.normal(size=(2, 3))
G = RNG.normal(size=(3, 2))
QN, RN = np.diag([1.0, 2.0]), np.diag([0.5, 0.3])


def _same(ours, theirs):
    for i, (a, b) in enumerate(zip(ours, theirs)):
        if i < 2:
            np.testing.assert_allclose(a, np.asarray(b), rtol=1e-9, atol=1e-12)
        else:
            np.testing.assert_allclose(np.sort_complex(a), np.sort_complex(np.asarray(b)),
                                       rtol=1e-9, atol=1e-12)


def test_lqe_dlqr_dlqe_equal_python_control():
    _same(lqe(A, G, C, QN, RN), control.lqe(A, G, C, QN, RN))
    Ad = 0.4 * A
    _same(dlqr(Ad, B, np.eye(3), np.eye(1)), control.dlqr(Ad, B, np.eye(3), np.eye(1)))
    N = 0.1 * RNG.normal(size=(3, 1))
    _same(dlqr(Ad, B, np.eye(3), np.eye(1), N), control.dlqr(Ad, B, np.eye(3), np.eye(1), N))
    _same(dlqe(Ad, G, C, QN, RN), control.dlqe(Ad, G, C, QN, RN))


def test_cross_covariance_forms_satisfy_their_riccati_equations():
    """python-control has no NN: check the equations themselves (numpy residuals)."""
    NN = 0.1 * RNG.normal(size=(2, 2))
    L, P, E = lqe(A, G, C, QN, RN, NN)
    S = P @ C.T + G @ NN
    res = A @ P + P @ A.T - S @ np.linalg.solve(RN, S.T) + G @ QN @ G.T
    assert np.abs(res).max() < 1e-9 and np.allclose(L, S @ np.linalg.inv(RN))
    assert np.all(E.real < 0)
    Ad = 0.4 * A
    L, P, E = dlqe(Ad, G, C, QN, RN, NN)
    S = Ad @ P @ C.T + G @ NN
    res = Ad @ P @ Ad.T - S @ np.linalg.solve(C @ P @ C.T + RN, S.T) + G @ QN @ G.T - P
    assert np.abs(res).max() < 1e-9 and np.all(np.abs(E) < 1)


def test_estimator_refusals():
    with pytest.raises(DesignError, match="QN must be 2x2"):
        lqe(A, G, C, np.eye(3), RN)
    with pytest.raises(DesignError, match="RN must be positive definite"):
        lqe(A, G, C, QN, np.zeros((2, 2)))
    with pytest.raises(DesignError, match=r"\(A, C\) is not detectable"):
        lqe(np.diag([1.0, -1.0]), np.eye(2), [[0.0, 1.0]], np.eye(2), [[1.0]])


# ------------------------------------------------------------------------------ LQG by name
T_, K_ = 20.0, 0.1


def boat():
    """ψ̇ = r, ṙ = (K δ − r)/T + w, ψ_m = ψ: the plant with its process noise w."""
    m = Model("boat")
    psi, r = m.state("psi", "rad"), m.state("r", "rad/s")
    delta, w = m.input("delta", "rad"), m.input("w", "rad/s^2")
    T, K = m.param("T", T_, "s", domain="positive"), m.param("K", K_, "1/s")
    m.set_dynamics(psi=r, r=(K * delta - r) / T + w)
    m.output("psi_m", psi, unit="rad")
    return m


def lqg():
    plant = boat()
    sys = plant.linearise().subsystem(["psi", "r"], inputs=["delta"])
    Kg, _S, Ec = lqr(sys.A, sys.B, np.diag([1.0, 10.0]), np.eye(1))
    ctrl = state_feedback(sys, Kg, inputs={"psi": "psi_hat", "r": "r_hat"}, name="lqr_on_hat")
    obs = kalman_observer(plant, [[1e-4]], [[1e-3]], noise=["w"], outputs=["psi_m"])
    return interconnect([plant, obs, ctrl], name="lqg"), Kg, Ec


def test_lqg_loop_composed_by_name_has_the_union_of_the_poles():
    loop, Kg, Ec = lqg()
    assert loop.state_names == ["psi", "r", "psi_hat", "r_hat"] and loop.input_names == ["w"]
    Ap = np.array([[0, 1], [0, -1 / T_]])                     # by hand
    Bp, Gp, Cp = np.array([[0], [K_ / T_]]), np.array([[0], [1.0]]), np.array([[1.0, 0]])
    L = control.lqe(Ap, Gp, Cp, [[1e-4]], [[1e-3]])[0]          # python-control, independently
    ref = np.r_[np.linalg.eigvals(Ap - Bp @ Kg), np.linalg.eigvals(Ap - L @ Cp)]
    got = np.linalg.eigvals(loop.linearise().A)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(ref), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Ap - Bp @ Kg)),
                               np.sort_complex(Ec), rtol=1e-12)


def test_lqg_simulation_matches_an_independent_scipy_integration():
    loop, Kg, _Ec = lqg()
    Ap = np.array([[0, 1], [0, -1 / T_]])
    Bp, Cp = np.array([[0], [K_ / T_]]), np.array([[1.0, 0]])
    L = control.lqe(Ap, np.array([[0], [1.0]]), Cp, [[1e-4]], [[1e-3]])[0]

    def f(t, s):
        x, xh = s[:2], s[2:]
        u = -Kg @ xh
        return np.r_[Ap @ x + Bp @ u, Ap @ xh + Bp @ u + L @ (Cp @ (x - xh))]

    h, N = 0.05, 1200
    res = simulate(loop.step(h), {"psi": 0.3, "r": 0.0, "psi_hat": 0.0, "r_hat": 0.0}, N,
                   inputs={"w": np.zeros(N)}, backend="vm")
    ref = solve_ivp(f, (0, N * h), [0.3, 0, 0, 0], t_eval=res.t, rtol=1e-11, atol=1e-13)
    for i, n in enumerate(["psi", "r", "psi_hat", "r_hat"]):
        np.testing.assert_allclose(res[n], ref.y[i], atol=1e-8)


def test_luenberger_model_names_and_refusals():
    o = luenberger_model(boat(), [[1.0], [0.5]], noise=["w"], outputs=["psi_m"])
    assert o.state_names == ["psi_hat", "r_hat"] and o.input_names == ["delta", "psi_m"]
    assert o.defaults()["L_r_psi_m"] == 0.5 and o.var("psi_hat").unit == "rad"
    # x̂̇ = A x̂ + B δ + L (ψ_m − ψ̂) at a point, by hand
    xd = o.xdot({"psi_hat": 0.1, "r_hat": 0.02}, {"delta": 0.2, "psi_m": 0.3})
    np.testing.assert_allclose(xd, [0.02 + 0.2, (K_ * 0.2 - 0.02) / T_ + 0.5 * 0.2], rtol=1e-14)
    with pytest.raises(ParameterError, match="'L': must be 2x1"):
        luenberger_model(boat(), [[1.0, 2.0]], noise=["w"], outputs=["psi_m"])
    with pytest.raises(ParameterError, match="'noise'.*'ww' is not an input.*did you mean 'w'"):
        luenberger_model(boat(), [[1.0], [0.5]], noise=["ww"])
    with pytest.raises(ParameterError, match="'outputs'.*'psi' is not an output"):
        luenberger_model(boat(), [[1.0], [0.5]], noise=["w"], outputs=["psi"])


# ------------------------------------------------------------------------------ time-varying KF
def constant():
    m = Model("const")
    x = m.state("x")
    w = m.input("w")
    m.set_dynamics(x=w)
    m.output("y", x)
    return m


def test_kalman_filter_model_of_a_random_constant_is_the_running_mean():
    """ẋ = 0, z_k = x + v_k, R = r: P_k = P0 r/(r + k P0), x̂_k the weighted mean (by hand)."""
    kf = kalman_filter_model(constant(), [[0.0]], [0.5], noise=["w"])
    assert kf.state_names == ["x_hat", "P_x_x"] and kf.input_names == ["y"]
    z = np.array([1.2, 0.7, 1.1, 0.9, 1.3, 0.8])
    P0, r, x0 = 2.0, 0.5, 0.0
    res = simulate(kf.step(0.1), kalman_start(constant(), {"x": x0}, [[P0]]), len(z),
                   inputs={"y": z}, backend="vm")
    k = np.arange(1, len(z) + 1)
    np.testing.assert_allclose(res["P_x_x"][1:], P0 * r / (r + k * P0), rtol=1e-13)
    xhat = (x0 / P0 + np.cumsum(z) / r) / (1 / P0 + k / r)
    np.testing.assert_allclose(res["x_hat"][1:], xhat, rtol=1e-13)


def test_kalman_filter_model_propagates_the_riccati_ode():
    """ẋ = a x + w between fixes: P(h) = e^{2ah} P⁺ + q (e^{2ah} − 1)/(2a) (by hand)."""
    a, q, r, h = -0.3, 0.2, 0.1, 0.05
    m = Model("ou")
    x = m.state("x")
    w = m.input("w")
    m.set_dynamics(x=a * x + w)
    m.output("y", x)
    kf = kalman_filter_model(m, [[q]], [r], noise=["w"])
    res = simulate(kf.step(h), kalman_start(m, {"x": 0.0}, [[1.0]]), 3, inputs={"y": [0.1] * 3},
                   backend="vm")
    P = 1.0
    for k in range(3):
        P = P * r / (P + r)                              # the update at the start of step k
        P = np.exp(2 * a * h) * P + q * (np.exp(2 * a * h) - 1) / (2 * a)
        assert res["P_x_x"][k + 1] == pytest.approx(P, rel=1e-8)   # RK4: O((2ah)^5) per step


def test_kalman_filter_model_refuses_a_nonlinear_measurement():
    m = Model("nl")
    x = m.state("x")
    w = m.input("w")
    m.set_dynamics(x=w)
    m.output("y", x ** 2)
    with pytest.raises(ParameterError, match="must be linear in the states"):
        kalman_filter_model(m, [[1.0]], [1.0], noise=["w"])


def test_an_observer_of_a_subset_of_states_refuses_a_dependence_on_the_rest():
    """ψ̇ = r: an observer of ψ alone would need r (refused); the measurement ψ_m = ψ keeps an
    observer of r alone from being built too (it depends on ψ)."""
    with pytest.raises(ParameterError, match=r"depend on 'r', which is not estimated"):
        luenberger_model(boat(), [[0.5]], noise=["w"], outputs=["psi_m"], states=["psi"])
    with pytest.raises(ParameterError, match=r"depend on 'psi', which is not estimated"):
        luenberger_model(boat(), [[0.5]], noise=["w"], outputs=["psi_m"], states=["r"])
    with pytest.raises(ParameterError, match="'states'.*'q' is not a state"):
        luenberger_model(boat(), [[0.5]], noise=["w"], states=["q"])
