"""Navigation models (exam Problem 3): matrices against the exam's forms rebuilt with numpy."""
import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.estimation import ltv_matrices
from gnc_sym.models import navigation as nav


def R_np(phi, theta, psi):
    """R_b^n = Rz(psi) Ry(theta) Rx(phi) from elementary rotations (independent of gnc_sym)."""
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def S_np(w):
    """S(w) b = w x b, from numpy's cross product."""
    return np.column_stack([np.cross(w, e) for e in np.eye(3)])


def exam_forms(R, S, M, D, bias):
    """Exam 3c / 3d matrices A(t), B, C(t), D(t), E (block forms of the printed solution)."""
    Mi, Z, I = np.linalg.inv(M), np.zeros((3, 3)), np.eye(3)
    if not bias:
        A = np.block([[Z, R], [Z, -Mi @ D]])
        B = np.block([[Z, Z], [Mi, Z]])
        C = np.block([[I, Z], [Z, S - Mi @ D]])
        E = np.vstack([Z, I])
    else:
        A = np.block([[Z, R, Z], [Z, -Mi @ D, Z], [Z, Z, Z]])
        B = np.block([[Z, Z], [Mi, Z], [Z, Z]])
        C = np.block([[I, Z, Z], [Z, S - Mi @ D, I]])
        E = np.block([[Z, Z], [I, Z], [Z, I]])
    Dm = np.block([[Z, Z], [Mi, -R.T]])
    return A, B, C, Dm, E


@pytest.mark.parametrize("bias", [False, True])
def test_ltv_matrices_equal_exam_forms_at_random_attitudes(bias):
    rng = np.random.default_rng(11)
    M = np.diag([40.0, 70.0, 75.0]) + 2.0 * np.ones((3, 3))   # SPD, non-diagonal
    D = np.array([[5.0, 0.5, 0.0], [0.3, 40.0, 1.0], [0.0, 2.0, 45.0]])
    noise = nav.PROCESS_NOISE + (nav.BIAS_NOISE if bias else [])
    ltv = ltv_matrices(nav.vehicle(M, D, bias=bias), nav.TAU + nav.GRAVITY, noise,
                       nav.GNSS_NOISE + nav.ACC_NOISE)
    for _ in range(20):
        Th = rng.uniform(-np.pi, np.pi, 3)
        Th[1] = rng.uniform(-1.4, 1.4)
        w = rng.uniform(-1, 1, 3)
        got = ltv.at(np.concatenate([Th, w]))
        A, B, C, Dm, E = exam_forms(R_np(*Th), S_np(w), M, D, bias)
        for key, ref in zip("ABCDE", (A, B, C, Dm, E)):
            np.testing.assert_allclose(got[key], ref, atol=1e-12, err_msg=key)
        # ERRATA 20: the process noise v1 enters z2 with identity gain
        np.testing.assert_allclose(got["F"][3:6, 0:3], np.eye(3), atol=1e-12)


def test_remus100_matrices():
    M, D = nav.remus100_MD(1.5)
    assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0
    np.testing.assert_allclose(np.diag(M), [299 / 9.81 + 0.93, 299 / 9.81 + 35.5,
                                            299 / 9.81 + 35.5])
    np.testing.assert_allclose(np.diag(D), [1.62 * 1.5, 28.6 * 1.5, 28.6 * 1.5])


def test_specific_force_matches_finite_difference_of_R_v():
    """z2 = R^T (d/dt(R v) - g): check the model's z2 output with a numpy central difference."""
    rng = np.random.default_rng(2)
    m = nav.vehicle()
    M, D = m.M, m.D
    for _ in range(10):
        Th0, w = rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, 3)
        v, tau = rng.uniform(-2, 2, 3), rng.uniform(-20, 20, 3)
        vdot = np.linalg.solve(M, tau - D @ v)
        # Euler-angle rates from omega (inverse of T by a numpy solve of Thetadot = T omega)
        c, s, t = np.cos, np.sin, np.tan
        T = np.array([[1, s(Th0[0]) * t(Th0[1]), c(Th0[0]) * t(Th0[1])],
                      [0, c(Th0[0]), -s(Th0[0])],
                      [0, s(Th0[0]) / c(Th0[1]), c(Th0[0]) / c(Th0[1])]])
        dTh = T @ w
        eps = 1e-6
        vn = lambda e: R_np(*(Th0 + e * dTh)) @ (v + e * vdot)  # noqa: E731
        vndot = (vn(eps) - vn(-eps)) / (2 * eps)
        ref = R_np(*Th0).T @ (vndot - np.array([0, 0, 9.81]))
        u = np.concatenate([tau, [0, 0, 9.81], np.zeros(9)])
        y = np.array(m.h(np.concatenate([np.zeros(3), v]), u, np.concatenate([Th0, w]))).ravel()
        np.testing.assert_allclose(y[3:6], ref, atol=1e-7)


def test_ins_model_is_eq_44():
    m = nav.ins()
    rng = np.random.default_rng(4)
    for _ in range(10):
        Th, z2, w2 = rng.uniform(-1.4, 1.4, 3), rng.normal(size=3), rng.normal(size=3)
        vn = rng.normal(size=3)
        xd = m.xdot(np.concatenate([np.zeros(3), vn]), np.concatenate([z2, w2, np.zeros(3)]),
                    Th)
        R = R_np(*Th)
        np.testing.assert_allclose(xd[:3], vn, atol=1e-12)
        np.testing.assert_allclose(xd[3:], R @ z2 + [0, 0, 9.81] - R @ w2, atol=1e-12)


@pytest.mark.parametrize("M, D, name", [
    (np.diag([1.0, 1.0, 0.0]), np.eye(3), "M"),
    (np.ones((3, 3)), np.eye(3), "M"),
    (np.eye(2), np.eye(3), "M"),
    (np.eye(3), np.eye(4), "D"),
    (np.eye(3), [[1, 2, 3]], "D"),
])
def test_bad_M_D_is_a_parameter_error(M, D, name):
    with pytest.raises(ParameterError) as e:
        nav.vehicle(M, D)
    assert e.value.name == name
