"""Estimation engine: discretisation, Kalman filter (Joseph form), NEES, observers, LTV Gramian."""
import casadi as ca
import numpy as np
import pytest

from gnc_sym import estimation as est
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.linear import StateSpace, c2d
from gnc_sym.model import Model


def test_series_discretisation_equals_van_loan_expm():
    rng = np.random.default_rng(0)
    A, B, E = rng.normal(size=(4, 4)), rng.normal(size=(4, 2)), rng.normal(size=(4, 3))
    Qc = np.diag([0.3, 1.0, 2.0])
    h = 0.01
    Phi, Gam, Qd = (np.array(m) for m in est.discretise(A, B, E, Qc, h, order=8))
    d, Qd_ref = c2d(StateSpace(A, B), h, Qc=Qc, G=E)
    np.testing.assert_allclose(Phi, d.A, atol=1e-14)
    np.testing.assert_allclose(Gam, d.B, atol=1e-14)
    np.testing.assert_allclose(Qd, Qd_ref, rtol=1e-10, atol=1e-18)


def _numpy_joseph(x, P, z, H, r):
    """Reference: batch KF update with the Joseph form in numpy."""
    R = np.diag(r)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    IKH = np.eye(len(x)) - K @ H
    return x + K @ (z - H @ x), IKH @ P @ IKH.T + K @ R @ K.T


def test_discrete_kf_update_and_predict_against_numpy():
    rng = np.random.default_rng(1)
    n = 4
    Phi = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    Gam = rng.normal(size=(n, 1))
    H = rng.normal(size=(2, n))
    Qd = 0.01 * np.eye(n)
    r = np.array([0.5, 0.2])
    kf = est.discrete_kalman_filter(Phi, Gam, H, Qd, r)
    x, P = rng.normal(size=n), np.eye(n) + 0.1 * np.ones((n, n))
    z, u = rng.normal(size=2), np.array([0.3])
    xu, Pu = (np.array(v) for v in kf.update(x, P, z, u, np.zeros(0), np.ones(2)))
    xr, Pr = _numpy_joseph(x, P, z, H, r)   # sequential = batch for a diagonal R
    np.testing.assert_allclose(xu.ravel(), xr, atol=1e-12)
    np.testing.assert_allclose(Pu, Pr, atol=1e-12)
    xp, Pp = (np.array(v) for v in kf.predict(xu, Pu, u, np.zeros(0)))
    np.testing.assert_allclose(xp.ravel(), Phi @ xr + Gam @ u, atol=1e-12)
    np.testing.assert_allclose(Pp, Phi @ Pr @ Phi.T + Qd, atol=1e-12)
    # a masked measurement is skipped exactly
    xm, Pm = (np.array(v) for v in kf.update(x, P, z, u, np.zeros(0), np.array([0.0, 1.0])))
    xr1, Pr1 = _numpy_joseph(x, P, z[1:], H[1:], r[1:])
    np.testing.assert_allclose(xm.ravel(), xr1, atol=1e-12)
    np.testing.assert_allclose(Pm, Pr1, atol=1e-12)


def test_nees_and_ldl_against_numpy():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + np.eye(6)
    e = rng.normal(size=6)
    Ps, es = ca.SX.sym("P", 6, 6), ca.SX.sym("e", 6)
    f = ca.Function("n", [Ps, es], [est.nees(es, Ps), ca.vertcat(*est.ldl_pivots(Ps)[1])])
    val, piv = f(P, e)
    assert float(val) == pytest.approx(e @ np.linalg.solve(P, e), rel=1e-12)
    # product of the pivots is det P; all positive for P > 0
    assert np.prod(np.array(piv)) == pytest.approx(np.linalg.det(P), rel=1e-10)
    assert np.array(piv).min() > 0


def test_gramian_of_double_integrator():
    """W(0, T) of p' = v, v' = 0, z = p is [[T, T^2/2], [T^2/2, T^3/3]] (integrate by hand)."""
    t = ca.SX.sym("t")
    A = ca.Function("A", [t], [ca.DM([[0, 1], [0, 0]]) + 0 * t])
    C = ca.Function("C", [t], [ca.DM([[1, 0]]) + 0 * t])
    T = 3.0
    W = est.observability_gramian(A, C, 0.0, T, steps=300)
    np.testing.assert_allclose(W, [[T, T ** 2 / 2], [T ** 2 / 2, T ** 3 / 3]], rtol=1e-10)


def _ins_like():
    m = Model("di")
    p, v = m.state("p"), m.state("v")
    a, w = m.input("a"), m.input("w")
    m.set_dynamics(p=v, v=a)
    m.output("y", p + w)
    return m


def test_luenberger_error_dynamics_and_sampled_step():
    m = _ins_like()
    L = np.array([[1.2], [0.36]])
    Ae, dep = est.error_dynamics(m, L, noise=["w"])
    np.testing.assert_allclose(np.array(ca.DM(Ae)), [[-1.2, 1], [-0.36, 0]])
    assert dep is False
    obs = est.luenberger(m, L, noise=["w"])
    np.testing.assert_allclose(np.array(obs([1.0, 2.0], [0.5], [3.0], np.zeros(0))).ravel(),
                               [2 + 1.2 * 2, 0.5 + 0.36 * 2])
    st = est.sampled_observer_step(m, L, 0.1, 1.0, noise=["w"])
    xn = np.array(st([1.0, 2.0], [0.0], [3.0], np.zeros(0), 1.0)).ravel()
    xc = np.array([1.0, 2.0]) + 1.0 * L.ravel() * 2.0       # impulse correction, T_fix = 1 s
    np.testing.assert_allclose(xn, [xc[0] + 0.1 * xc[1], xc[1]], atol=1e-12)


def test_ltv_matrices_rejects_a_nonlinear_model():
    m = Model("nl")
    x = m.state("x")
    u = m.input("u")
    m.set_dynamics(x=-x ** 3 + u)
    with pytest.raises(DesignError):
        est.ltv_matrices(m, ["u"], [])


@pytest.mark.parametrize("r, Qd", [([-1.0], np.eye(1)), ([0.0], np.eye(1)),
                                   ([1.0], -np.eye(1)), ([1.0], np.eye(2))])
def test_bad_noise_is_a_parameter_error(r, Qd):
    with pytest.raises(ParameterError):
        est.discrete_kalman_filter(np.eye(1), np.zeros((1, 1)), np.eye(1), Qd, r)
